"""Station API requests: every request is answered with a valid Reply, never an exception.

:meth:`StationApi.handle` (bytes in, bytes out, as the Zenoh queryable calls it) on the pure
model with a fake team (tests/station's rig), in one of a few flight states. A request is
arbitrary bytes, random JSON, or structured but wrong JSON for a verb (its fields with random
values, NaN and infinities included, an unknown field, another version), or a valid one. The reply
must parse as :class:`api.Reply`: ``ok`` with a result of the verb's result model, or an error with
a documented code; ``internal`` (the handler's last resort for an exception) is a bug. Half the
requests go through :meth:`StationApi.prepare` first, as the service's worker thread does. The
model then ticks on without raising. Bugs found in the station's files are listed in ``KNOWN``
(filed as ``known_bug:<name>``, each pinned by its minimal example).
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import strategies as st

from groundstation.bus import api
from groundstation.station.handler import StationApi
from groundstation.station.model import accept_mission
from tests.fuzz.harness import Budget, Tally, budgets, fuzz
from tests.fuzz.missions import mission_texts, values
from tests.station.conftest import MISSION, Rig, make_rig

CODES = {"bad_request", "version", "refused", "invalid_mission", "unknown_verb", "conflict", "busy"}
"""Documented refusals; ``internal`` is not among them."""
STATES = ("idle", "ready", "paused", "flying")


@functools.cache
def base_rig(state: str) -> Rig:
    """A rig driven by valid calls to ``state`` (built once; each input gets a deep copy)."""
    rig = make_rig(accept_mission(MISSION.read_text(), str(MISSION)))
    if state == "idle":
        return rig
    assert rig.call(api.Verb.PREFLIGHT).ok
    if state == "paused":
        rig.call(api.Verb.TAKEOFF)
        assert rig.until(lambda: rig.state() is api.TeamState.PAUSED, 60)
    elif state == "flying":
        rig.call(api.Verb.START)
        assert rig.until(lambda: rig.state() is api.TeamState.FLYING, 60)
        rig.run(2.0)
    return rig


@functools.cache
def files() -> list[str]:
    """Paths for load_mission: a mission, too big, not UTF-8, a directory, missing."""
    import atexit
    import shutil
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="fuzz-api-"))
    atexit.register(shutil.rmtree, d, True)
    (d / "big.yaml").write_text(MISSION.read_text() + "#" * (api.MAX_MISSION_BYTES + 1))
    (d / "latin1.yaml").write_bytes("name: é\n".encode("latin-1"))
    return [str(MISSION), str(d / "big.yaml"), str(d / "latin1.yaml"), str(d), str(d / "none")]


extreme = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e308, -1e308, 5e-324])
small = st.floats(-3, 3)
coord = small | small | extreme
vec3 = st.lists(coord, min_size=3, max_size=3)
wrong_vec = st.lists(extreme | st.integers(-(2**64), 2**64), max_size=4)
ids = st.sampled_from(["2", "3", "2", "3", "1", "4", "0", "-1", "x", "1e3", "99999999999999999999"])
FIELDS: dict[str, tuple[st.SearchStrategy[Any], st.SearchStrategy[Any]]] = {
    "v": (st.just(1), st.sampled_from([2, 0, -1, 1.0, True, "1", None])),
    "reason": (st.text(max_size=50), st.text(min_size=190, max_size=300)),
    "text": (mission_texts.map(lambda tf: tf[0]), values),
    "filename": (
        st.sampled_from(["m.yaml", "m.json", "m.yml", "m", "", "../../etc/x.json"]),
        st.text(max_size=250),
    ),
    "after": (st.integers(-1, 50), st.integers(-(2**70), 2**70) | extreme),
    "limit": (st.integers(1, 5000), st.integers(-10, 10_000)),
    "confirm": (st.booleans(), st.integers(0, 2)),
    "gammas": (st.dictionaries(ids, vec3, max_size=3), st.dictionaries(ids, wrong_vec, max_size=5)),
    "blend": (st.floats(0.1, 30) | extreme, st.integers(-5, 1000)),
    "apply": (st.booleans(), st.sampled_from([0, 1, "true"])),
    "decision": (st.integers(0, 8), st.integers(-3, 2**64) | extreme),
    "at": (st.none() | st.floats(990, 1020) | extreme, st.text(max_size=3)),
    "target": (vec3, wrong_vec),
    "duration": (st.none() | st.floats(0.1, 30) | extreme, st.integers(-5, 1000)),
}
"""Per request field: (the right shape, some values extreme; the wrong shape)."""


@st.composite
def structured(draw: st.DrawFn, verb: api.Verb) -> bytes:
    """The verb's request fields, mostly of the right shape (values extreme at times), some of the
    wrong one, fields left out, now and then an unknown field."""
    model = api.request_model(verb)
    body: dict[str, Any] = {}
    for name in model.model_fields:
        if draw(st.integers(0, 3)) == 0:
            continue  # left out: its default, or missing
        right, wrong = FIELDS.get(name, (values, values))
        if name == "path":
            right = st.sampled_from(files())
            wrong = st.text(max_size=20)
        body[name] = draw(wrong if draw(st.integers(0, 5)) == 0 else right)
    if draw(st.integers(0, 9)) == 0:
        body[draw(st.text(max_size=8))] = draw(values)
    return json.dumps(body, allow_nan=True).encode()


@st.composite
def requests(draw: st.DrawFn) -> tuple[str, str, bytes, bool]:
    """(state, verb, payload, whether the service's prepare runs first) for one request."""
    state = draw(st.sampled_from(STATES))
    verbs = st.sampled_from([v.value for v in api.Verb])
    verb = draw(st.text(max_size=20) if draw(st.integers(0, 9)) == 0 else verbs)
    kind = draw(st.integers(0, 9))
    if kind == 0:
        payload = draw(st.binary(max_size=200))
    elif kind == 1:
        payload = json.dumps(draw(values), allow_nan=True).encode()
    elif kind == 2 or verb not in api.Verb.__members__.values():
        payload = draw(st.sampled_from([b"", b"{}", b"null", b"[]", b'{"v": 1}']))
    else:
        payload = draw(structured(api.Verb(verb)))
    return state, verb, payload, draw(st.booleans())


def call(state: str, verb: str, payload: bytes, prepare: bool = False) -> tuple[Rig, api.Reply]:
    """One request on a copy of the ``state`` rig (``prepare`` first, as the service does)."""
    rig = copy.deepcopy(base_rig(state))
    h = StationApi(rig.model, lambda: rig.now)
    if prepare:
        h.prepare(verb, payload)  # the worker thread's half: never raises
    rep = api.Reply.model_validate_json(h.handle(verb, payload))
    assert h.calls == 1 and sum(h.errors.values()) == (not rep.ok)
    assert rep.ok or h.errors == {rep.error.code: 1}  # type: ignore[union-attr]
    return rig, rep


def problem(verb: str, rep: api.Reply) -> str | None:
    """What is wrong with a reply (None: ok with a valid result, or a documented refusal)."""
    if not rep.ok:
        e = rep.error
        if e is None or e.code not in CODES or not e.message:
            return f"undocumented error {e}"
        return None
    model = api.RESULT[api.Verb(verb)]
    try:
        if model is not None:
            model.model_validate(rep.result)
        _finite(rep.result)
    except (ValueError, AssertionError) as exc:  # pydantic's ValidationError is a ValueError
        return f"{verb}: the result is not a valid {getattr(model, '__name__', 'result')}: {exc}"
    return None


def check_request(x: tuple[str, str, bytes, bool], tally: Tally) -> None:
    state, verb, payload, prepare = x
    rig, rep = call(state, verb, payload, prepare)
    what = problem(verb, rep)
    if what is not None:
        bug = next((k for k in KNOWN if k.matches(verb, payload, rep)), None)
        assert bug is not None, f"{state} {verb} {payload!r}: {what}"
        tally.outcomes[f"known_bug:{bug.name}"] += 1
    elif rep.ok:
        tally.accepted(verb)
    else:
        tally.refused(rep.error.code)  # type: ignore[union-attr]
    for _ in range(5):  # whatever the request did, the model ticks on
        rig.step()
    rig.model.status(rig.now)


def _finite(x: Any) -> None:
    """Results never carry NaN or an infinity (JSON has neither)."""
    if isinstance(x, float):
        assert math.isfinite(x), x
    elif isinstance(x, dict):
        for v in x.values():
            _finite(v)
    elif isinstance(x, list):
        for v in x:
            _finite(v)


# --- bugs the fuzzer found outside this task's files (station, bus/api.py) -----------------------


@dataclass(frozen=True)
class Known:
    """A bug found by this fuzzer in a file this suite does not own: filed as ``known_bug:<name>``
    instead of failing, and pinned by a test of its minimal example that fails as soon as the bug
    is fixed (then the entry goes)."""

    name: str
    state: str
    verb: str
    example: Callable[[], bytes]
    match: Callable[[bytes, api.Reply], bool]

    def matches(self, verb: str, payload: bytes, rep: api.Reply) -> bool:
        return verb == self.verb and self.match(payload, rep)


def _internal(rep: api.Reply, text: str) -> bool:
    return (
        not rep.ok
        and rep.error is not None
        and rep.error.code == "internal"
        and text in (rep.error.message)
    )


KNOWN: list[Known] = []
"""None open: the two ``load_mission`` bugs found here are regression tests below."""


@pytest.mark.parametrize(
    ("path", "why"),
    [
        (lambda: files()[1], "the limit is 262144 bytes"),  # was: ValidationError → internal
        (lambda: "m\u0000.yaml", "not a mission file path"),  # was: ValueError → internal
        (lambda: "/etc/passwd", "not a mission file path"),  # any file of the station's host
        (lambda: "/nonexistent/m.yaml", "no mission file"),
    ],
)
def test_load_mission_refuses_what_it_cannot_load_with_its_reason(path, why) -> None:
    _, rep = call("idle", "load_mission", json.dumps({"path": path()}).encode())
    assert not rep.ok and rep.error is not None and rep.error.code == "invalid_mission", rep
    assert why in rep.error.message, rep.error.message
    assert problem("load_mission", rep) is None


@pytest.mark.parametrize(
    "payload", [b'{"target": [NaN, 0, 1.8]}', b'{"target": [0, Infinity, 1.8]}']
)
def test_a_non_finite_goto_target_is_a_bad_request(payload: bytes) -> None:
    """Was a known bug (the Decision carried a null target the client could not parse)."""
    _, rep = call("paused", "goto", payload)
    assert not rep.ok and rep.error is not None and rep.error.code == "bad_request", rep
    assert problem("goto", rep) is None


@pytest.mark.parametrize("bug", KNOWN, ids=lambda k: k.name)
def test_known_bug_is_still_there(bug: Known) -> None:
    """Passes while the bug is there as described; fails once it is fixed (remove its entry)."""
    payload = bug.example()
    _, rep = call(bug.state, bug.verb, payload)
    assert problem(bug.verb, rep) is not None, f"{bug.name} is fixed: remove it from KNOWN"
    assert bug.matches(bug.verb, payload, rep), rep


@budgets(subset=200)
def test_station_api(budget: Budget) -> None:
    for s in STATES:
        base_rig(s)  # built once, outside the per-input deadline
    fuzz("station API", budget, requests(), check_request, deadline_ms=10_000)
