"""The API handler: every failure is a Reply with a code and reasons, never an exception."""

from __future__ import annotations

import json

from groundstation.bus import api
from groundstation.station.handler import StationApi


def _call(h: StationApi, verb: str, body: bytes | dict = b"") -> api.Reply:
    raw = json.dumps(body).encode() if isinstance(body, dict) else body
    return api.Reply.model_validate_json(h.handle(verb, raw))


def test_status_round_trip(rig) -> None:
    h = StationApi(rig.model, lambda: rig.now)
    rep = _call(h, "status")
    assert rep.ok and rep.v == api.API_VERSION
    st = api.TeamStatus.model_validate(rep.result)
    assert st.state is api.TeamState.IDLE and st.epoch == 7 and st.mission.name == "exp1_short"


def test_error_codes(rig) -> None:
    h = StationApi(rig.model, lambda: rig.now)
    assert _call(h, "fly_to_the_moon").error.code == "unknown_verb"
    assert _call(h, "status", b"{not json").error.code == "bad_request"
    assert _call(h, "status", b"[1]").error.code == "bad_request"
    e = _call(h, "status", {"v": 99}).error
    assert e.code == "version" and "version 99" in e.message
    e = _call(h, "request_formation", {"gammas": {"2": [1, 2]}, "blend": -1}).error
    assert e.code == "bad_request" and len(e.reasons) >= 2
    assert any(r.startswith("blend") for r in e.reasons), e.reasons
    e = _call(h, "arm", {"unexpected": 1}).error
    assert e.code == "bad_request" and "unexpected" in e.reasons[0]
    e = _call(h, "arm").error
    assert e.code == "refused" and "run preflight" in e.message
    assert h.errors == {"unknown_verb": 1, "bad_request": 4, "version": 1, "refused": 1}


def test_internal_errors_answer(rig, monkeypatch) -> None:
    h = StationApi(rig.model, lambda: rig.now)

    def boom(*a):
        raise ZeroDivisionError("x")

    monkeypatch.setattr(rig.model, "_api_status", boom)
    e = _call(h, "status").error
    assert e.code == "internal" and "ZeroDivisionError" in e.message


def test_every_verb_has_a_request_and_result_model() -> None:
    for v in api.Verb:
        assert issubclass(api.request_model(v), api.Request)
        assert v in api.RESULT
        assert api.api_key("t", v) == f"gs/t/station/api/{v.value}"
