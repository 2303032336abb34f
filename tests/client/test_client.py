"""The async client against a fake station behind LocalTransport: no socket, no station."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from groundstation.bus import api
from groundstation.bus.api import (
    MAX_MISSION_BYTES,
    Decision,
    DroneStates,
    MissionInfo,
    PreflightReport,
    Reply,
    StationEvent,
    Stream,
    TeamState,
    TeamStatus,
    Transition,
    ValidationResult,
    Verb,
    stream_key,
)
from groundstation.client import (
    ApiError,
    ApiVersionError,
    BadReplyError,
    ClientClosedError,
    LocalTransport,
    StationClient,
    StationTimeout,
    Transport,
    UnexpectedStateError,
    WaitTimeoutError,
    connect,
)
from tests.client import (
    TEAM,
    FakeStation,
    decision,
    drone_states,
    event,
    pose_frame,
    run,
    status,
)

pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not

Call = Callable[[StationClient], Awaitable[Any]]


async def _with(fake: FakeStation, fn: Call, timeout: float = 2.0) -> Any:
    async with connect(transport=LocalTransport(fake.handle), timeout=timeout) as gs:
        return await fn(gs)


def _call(fn: Call, fake: FakeStation | None = None, timeout: float = 2.0) -> Any:
    return run(_with(fake or FakeStation(), fn, timeout))


# (call, verb, the request JSON it must send, result type)
CASES: list[tuple[str, Call, Verb, dict[str, Any], type]] = [
    ("status", lambda gs: gs.status(), Verb.STATUS, {}, TeamStatus),
    ("drones", lambda gs: gs.drones(), Verb.DRONES, {}, DroneStates),
    ("events", lambda gs: gs.events(after=5), Verb.EVENTS, {"after": 5, "limit": 500}, list),
    ("mission", lambda gs: gs.mission(), Verb.MISSION, {}, api.MissionText),
    (
        "upload",
        lambda gs: gs.upload_mission("name: x\nplan: []\n"),
        Verb.UPLOAD_MISSION,
        {"text": "name: x\nplan: []\n", "filename": "mission.yaml"},
        MissionInfo,
    ),
    (
        "load",
        lambda gs: gs.load_mission(Path("/srv/missions/exp1.yaml")),
        Verb.LOAD_MISSION,
        {"path": "/srv/missions/exp1.yaml"},
        MissionInfo,
    ),
    (
        "validate-loaded",
        lambda gs: gs.validate(),
        Verb.VALIDATE,
        {"text": None, "filename": "mission.yaml"},
        ValidationResult,
    ),
    (
        "validate-text",
        lambda gs: gs.validate("{}", filename="m.json"),
        Verb.VALIDATE,
        {"text": "{}", "filename": "m.json"},
        ValidationResult,
    ),
    ("preflight", lambda gs: gs.preflight(), Verb.PREFLIGHT, {}, PreflightReport),
    ("arm", lambda gs: gs.arm(), Verb.ARM, {"reason": ""}, Transition),
    ("takeoff", lambda gs: gs.takeoff("go"), Verb.TAKEOFF, {"reason": "go"}, Transition),
    ("start", lambda gs: gs.start(), Verb.START, {"reason": ""}, Transition),
    ("pause", lambda gs: gs.pause(), Verb.PAUSE, {"reason": ""}, Transition),
    ("resume", lambda gs: gs.resume(), Verb.RESUME, {"reason": ""}, Transition),
    ("land", lambda gs: gs.land(), Verb.LAND, {"reason": ""}, Transition),
    ("abort", lambda gs: gs.abort(reason="wind"), Verb.ABORT, {"reason": "wind"}, Transition),
    (
        "estop",
        lambda gs: gs.emergency_stop(confirm=True),
        Verb.EMERGENCY_STOP,
        {"confirm": True, "reason": ""},
        Transition,
    ),
    ("reset", lambda gs: gs.reset(), Verb.RESET, {"reason": ""}, Transition),
    (
        "formation",
        lambda gs: gs.request_formation({2: [1, 0, 0], 3: (0.0, -1.0, 0.5)}, blend=2.5),
        Verb.REQUEST_FORMATION,
        {"gammas": {"2": [1.0, 0.0, 0.0], "3": [0.0, -1.0, 0.5]}, "blend": 2.5, "apply": False},
        Decision,
    ),
    (
        "apply-id",
        lambda gs: gs.apply_formation(3, at=12.5),
        Verb.APPLY_FORMATION,
        {"decision": 3, "at": 12.5},
        Decision,
    ),
    (
        "apply-decision",
        lambda gs: gs.apply_formation(decision(id=9)),
        Verb.APPLY_FORMATION,
        {"decision": 9, "at": None},
        Decision,
    ),
    (
        "goto",
        lambda gs: gs.goto((1, 2, 3), duration=5),
        Verb.GOTO,
        {"target": [1.0, 2.0, 3.0], "duration": 5.0, "apply": True},
        Decision,
    ),
]


def test_every_verb_is_covered() -> None:
    assert {c[2] for c in CASES} == set(Verb)


@pytest.mark.parametrize(("name", "fn", "verb", "sent", "result"), CASES, ids=[c[0] for c in CASES])
def test_verb_sends_its_request_and_returns_its_result(
    name: str, fn: Call, verb: Verb, sent: dict[str, Any], result: type
) -> None:
    fake = FakeStation()
    got = _call(fn, fake)
    assert [v for v, _ in fake.requests] == [verb.value]
    assert fake.last(verb) == {"v": api.API_VERSION, **sent}
    api.request_model(verb).model_validate(fake.last(verb))  # what the station will parse
    assert isinstance(got, result)
    if result is list:
        assert got == [event(1)] and isinstance(got[0], StationEvent)
    else:
        expected = fake.replies[verb].result  # type: ignore[union-attr]
        assert got.model_dump(mode="json") == expected


def test_upload_reads_a_path_or_an_existing_file_path(tmp_path: Path) -> None:
    f = tmp_path / "exp2.yml"
    f.write_text("name: exp2\n")
    one_line = '{"name": "' + "x" * 400 + '"}'  # longer than a file name may be
    fake = FakeStation()

    async def calls(gs: StationClient) -> None:
        await gs.upload_mission(f)
        await gs.upload_mission(str(f), filename="renamed.yaml")
        await gs.validate(f)
        await gs.upload_mission(one_line, filename="m.json")

    _call(calls, fake)
    sent = [r for _, r in fake.requests]
    assert sent[0]["text"] == "name: exp2\n" and sent[0]["filename"] == "exp2.yml"
    assert sent[1]["text"] == "name: exp2\n" and sent[1]["filename"] == "renamed.yaml"
    assert sent[2]["text"] == "name: exp2\n" and sent[2]["filename"] == "exp2.yml"
    assert sent[3]["text"] == one_line


def test_a_too_big_file_is_refused_before_it_is_read(tmp_path: Path) -> None:
    f = tmp_path / "huge.yaml"
    with f.open("wb") as fh:
        fh.truncate(MAX_MISSION_BYTES + 10)
    fake = FakeStation()
    with pytest.raises(ValueError, match=f"huge.yaml is {MAX_MISSION_BYTES + 10} bytes"):
        _call(lambda gs: gs.upload_mission(f), fake)
    assert fake.requests == []


# (call, exception, words its message must hold)
LOCAL_ERRORS: list[tuple[str, Call, type[BaseException], tuple[str, ...]]] = [
    (
        "estop-unconfirmed",
        lambda gs: gs.emergency_stop(),
        ValueError,
        ("cuts every motor", "payload", "confirm=True"),
    ),
    ("estop-truthy", lambda gs: gs.emergency_stop(confirm=1), ValueError, ("confirm=True",)),
    (
        "too-big",
        lambda gs: gs.upload_mission("x" * (MAX_MISSION_BYTES + 1)),
        ValueError,
        (f"mission.yaml is {MAX_MISSION_BYTES + 1} bytes", "up to 262144 bytes (256 KiB"),
    ),
    (
        "too-big-validate",
        lambda gs: gs.validate("é" * (MAX_MISSION_BYTES // 2 + 1), filename="big.yaml"),
        ValueError,
        (f"big.yaml is {MAX_MISSION_BYTES + 2} bytes", "MAX_MISSION_BYTES"),
    ),
    (
        "missing-file",
        lambda gs: gs.upload_mission("missions/nope.yaml"),
        FileNotFoundError,
        ("mission file not found: missions/nope.yaml",),
    ),
    (
        "missing-path",
        lambda gs: gs.upload_mission(Path("/nonexistent/m.yaml")),
        FileNotFoundError,
        ("m.yaml",),
    ),
    (
        "gamma-2d",
        lambda gs: gs.request_formation({2: (1.0, 0.0)}),
        ValueError,
        ("gammas[2] must have 3 components",),
    ),
    (
        "gamma-nan",
        lambda gs: gs.request_formation({2: (float("nan"), 0.0, 0.0)}),
        ValueError,
        ("gammas[2] must be finite",),
    ),
    ("gamma-key", lambda gs: gs.request_formation({2.5: (1, 0, 0)}), TypeError, ("float",)),
    ("blend-0", lambda gs: gs.request_formation({2: (1, 0, 0)}, blend=0), ValueError, ("blend",)),
    ("goto-inf", lambda gs: gs.goto((0, 0, float("inf"))), ValueError, ("target must be finite",)),
    ("goto-duration", lambda gs: gs.goto((0, 0, 1), duration=-1), ValueError, ("duration",)),
    ("events-limit", lambda gs: gs.events(limit=0), ValueError, ("limit",)),
    ("reason-long", lambda gs: gs.arm(reason="x" * 201), ValueError, ("reason", "200")),
    (
        "apply-rejected",
        lambda gs: gs.apply_formation(decision(id=4, accepted=False)),
        ValueError,
        ("decision 4 was rejected", "min separation 0.4 m"),
    ),
    (
        "apply-goto",
        lambda gs: gs.apply_formation(decision(id=5, kind="goto")),
        ValueError,
        ("decision 5 is a goto",),
    ),
    ("wait-nothing", lambda gs: gs.wait_for_state(), ValueError, ("at least one state",)),
    ("wait-bad-state", lambda gs: gs.wait_for_state("FLYNG"), ValueError, ("FLYNG",)),
]


@pytest.mark.parametrize(
    ("name", "fn", "exc", "words"), LOCAL_ERRORS, ids=[c[0] for c in LOCAL_ERRORS]
)
def test_bad_arguments_fail_locally_before_anything_is_sent(
    name: str, fn: Call, exc: type[BaseException], words: tuple[str, ...]
) -> None:
    fake = FakeStation()
    with pytest.raises(exc) as info:
        _call(fn, fake)
    for w in words:
        assert w in str(info.value)
    assert fake.requests == []


def test_refusal_raises_api_error_with_the_station_reasons() -> None:
    reasons = ["state is IDLE, arm needs READY", "preflight has not passed"]
    fake = FakeStation({Verb.ARM: api.error("refused", "cannot arm", reasons, state="IDLE")})
    with pytest.raises(ApiError) as info:
        _call(lambda gs: gs.arm(), fake)
    e = info.value
    assert not isinstance(e, ApiVersionError | BadReplyError)
    assert e.code == "refused" and e.reasons == reasons
    assert e.info.details == {"state": "IDLE"}
    assert str(e) == "cannot arm\n  - state is IDLE, arm needs READY\n  - preflight has not passed"


def test_invalid_mission_carries_line_numbered_reasons() -> None:
    problems = ["line 12: plan[3].target: outside the geofence"]
    fake = FakeStation({Verb.UPLOAD_MISSION: api.error("invalid_mission", "exp1.yaml", problems)})
    with pytest.raises(ApiError) as info:
        _call(lambda gs: gs.upload_mission("name: x\n"), fake)
    assert info.value.code == "invalid_mission" and info.value.reasons == problems


@pytest.mark.parametrize(
    "answer",
    [
        Reply(v=2, ok=True, result={}),
        b'{"v": 2, "ok": true, "result": {}, "newfield": 1}',
        api.error("version", "station speaks v2, request was v1"),
    ],
    ids=["reply-v2", "reply-v2-extra-fields", "refused-version"],
)
def test_another_api_version_raises_api_version_error(answer: Reply | bytes) -> None:
    with pytest.raises(ApiVersionError) as info:
        _call(lambda gs: gs.status(), FakeStation({Verb.STATUS: answer}))
    assert info.value.code == "version"
    assert isinstance(info.value, ApiError)


@pytest.mark.parametrize(
    ("answer", "words"),
    [
        (b"<html>", "not JSON"),
        (b"[1, 2]", "not a JSON object"),
        (b'{"v": 1, "ok": "maybe"}', "ok"),
        (api.ok({"team": "team1"}), "result is not a TeamStatus"),
        (b'{"v": 1, "ok": false}', "failed, no error"),
    ],
    ids=["html", "list", "bad-ok", "wrong-result", "no-error"],
)
def test_malformed_reply_raises_bad_reply(answer: Reply | bytes, words: str) -> None:
    with pytest.raises(BadReplyError) as info:
        _call(lambda gs: gs.status(), FakeStation({Verb.STATUS: answer}))
    assert words in str(info.value) and info.value.code == "bad_reply"


def test_events_result_must_be_a_list_of_events() -> None:
    with pytest.raises(BadReplyError, match="not a list of StationEvent"):
        _call(lambda gs: gs.events(), FakeStation({Verb.EVENTS: api.ok({"evts": []})}))


def test_no_answer_raises_station_timeout_naming_the_verb_and_endpoint() -> None:
    async def never(verb: str, payload: bytes) -> bytes:
        await asyncio.sleep(60)
        return b""

    async def main() -> None:
        transport = LocalTransport(never, endpoint="tcp/127.0.0.1:7447")
        async with connect(transport=transport, timeout=0.2) as gs:
            t0 = time.monotonic()
            with pytest.raises(StationTimeout) as info:
                await gs.arm()
            assert time.monotonic() - t0 < 1.0
            assert str(info.value) == (
                "no station answered gs/team1/station/api/arm at tcp/127.0.0.1:7447 within "
                "0.2 s: is `groundstation station` running?"
            )
            assert isinstance(info.value, TimeoutError)
            assert info.value.verb == "arm" and info.value.timeout == 0.2

    run(main())


def test_handler_raising_timeout_error_stands_for_no_answer() -> None:
    def silent(verb: str, payload: bytes) -> bytes:
        raise TimeoutError

    async def main() -> None:
        async with connect(transport=LocalTransport(silent), timeout=5.0) as gs:
            with pytest.raises(StationTimeout, match="api/status at local"):
                await gs.status()

    run(main())


def test_connect_context_and_await_and_close() -> None:
    hooked: list[Any] = []

    async def main() -> None:
        fake = FakeStation()
        transport = LocalTransport(fake.handle, publish_hook=hooked.append)
        assert isinstance(transport, Transport)
        assert hooked == [transport.push]
        gs = await connect(transport=transport)
        assert gs.endpoint == "local" and gs.team == TEAM and gs.timeout == 5.0
        assert (await gs.status()).state == TeamState.IDLE
        await gs.aclose()
        assert gs.closed
        with pytest.raises(ClientClosedError):
            await gs.status()
        with pytest.raises(ClientClosedError):
            gs.telemetry()
        with pytest.raises(ClientClosedError):
            await transport.request("status", b"{}", 1.0)

    run(main())


def test_client_checks_its_team_and_timeout() -> None:
    async def main() -> None:
        transport = LocalTransport(FakeStation().handle, team="t2")
        with pytest.raises(ValueError, match="addresses team 't2', not 'team1'"):
            StationClient(transport, "team1")
        with pytest.raises(ValueError, match="team name"):
            StationClient(LocalTransport(FakeStation().handle), "bad/team")
        with pytest.raises(ValueError, match="timeout"):
            StationClient(LocalTransport(FakeStation().handle), timeout=0)

    run(main())


def test_local_transport_runs_the_handler_on_the_stations_loop() -> None:
    station_loop = asyncio.new_event_loop()
    thread = threading.Thread(target=station_loop.run_forever, daemon=True)
    thread.start()
    seen: list[int] = []
    fake = FakeStation()

    def handle(verb: str, payload: bytes) -> bytes:
        seen.append(threading.get_ident())
        return fake.handle(verb, payload)

    try:
        st = _call_with(LocalTransport(handle, loop=station_loop), lambda gs: gs.status())
        assert st.state == TeamState.IDLE and seen == [thread.ident]
    finally:
        station_loop.call_soon_threadsafe(station_loop.stop)
        thread.join(5)
        station_loop.close()


def _call_with(transport: LocalTransport, fn: Call) -> Any:
    async def main() -> Any:
        async with connect(transport=transport) as gs:
            return await fn(gs)

    return run(main())


# --- streams ---------------------------------------------------------------------------------

STREAMS: list[tuple[str, Stream, BaseModel]] = [
    ("telemetry", Stream.DRONES, drone_states()),
    ("poses", Stream.POSES, pose_frame()),
    ("events_stream", Stream.EVENTS, event(4)),
    ("decisions", Stream.DECISIONS, decision()),
    ("status_stream", Stream.STATUS, status()),
]


@pytest.mark.parametrize(("method", "stream", "msg"), STREAMS, ids=[s[0] for s in STREAMS])
def test_stream_iterator_yields_typed_messages_and_ends_on_close(
    method: str, stream: Stream, msg: BaseModel
) -> None:
    async def main() -> list[Any]:
        transport = LocalTransport(FakeStation().handle)
        key = stream_key(TEAM, stream)
        async with connect(transport=transport) as gs:
            sub = getattr(gs, method)()
            assert transport.subscribers(key) == 1
            transport.push(key, msg.model_dump_json().encode())
            transport.push(key, b"{not json")
            transport.push(stream_key("team2", stream), msg.model_dump_json().encode())
            got = [await sub.get(1.0)]
            await asyncio.sleep(0.01)
            assert sub.malformed == 1
        # closing the client ends the iteration cleanly
        got += [m async for m in sub]
        assert transport.subscribers(key) == 0
        return got

    assert run(main()) == [msg]


def test_full_queue_drops_the_oldest_and_counts() -> None:
    async def main() -> None:
        transport = LocalTransport(FakeStation().handle)
        key = stream_key(TEAM, Stream.STATUS)
        async with connect(transport=transport) as gs:
            sub = gs.status_stream(maxsize=3)
            other = gs.status_stream(maxsize=10)
            for i in range(5):
                transport.push(key, status(t=float(i)).model_dump_json().encode())
            await asyncio.sleep(0.01)
            assert [(await sub.get(1.0)).t for _ in range(3)] == [2.0, 3.0, 4.0]
            assert sub.dropped == 2 and other.dropped == 0
            assert gs.dropped["status"] == 2
            assert [(await other.get(1.0)).t for _ in range(5)] == [0.0, 1.0, 2.0, 3.0, 4.0]
            await sub.aclose()
            assert transport.subscribers(key) == 1
            with pytest.raises(StopAsyncIteration):
                await sub.get(1.0)
            with pytest.raises(ValueError, match="maxsize"):
                gs.status_stream(maxsize=0)

    run(main())


def test_stream_callbacks_from_other_threads_reach_the_loop() -> None:
    async def main() -> list[float]:
        transport = LocalTransport(FakeStation().handle)
        key = stream_key(TEAM, Stream.POSES)
        async with connect(transport=transport) as gs, gs.poses(maxsize=100) as sub:

            def pusher() -> None:
                for i in range(20):
                    transport.push(key, pose_frame(t=float(i)).model_dump_json().encode())

            threads = [threading.Thread(target=pusher) for _ in range(2)]
            for t in threads:
                t.start()
            got = [(await sub.get(2.0)).t for _ in range(40)]
            for t in threads:
                t.join()
            return got

    got = run(main())
    assert sorted(got) == sorted([float(i) for i in range(20)] * 2)


# --- waiting ---------------------------------------------------------------------------------


def test_wait_for_state_follows_the_status_stream() -> None:
    async def main() -> TeamStatus:
        transport = LocalTransport(FakeStation().handle)
        key = stream_key(TEAM, Stream.STATUS)
        async with connect(transport=transport) as gs:

            async def later() -> None:
                await asyncio.sleep(0.05)
                for i, s in enumerate([TeamState.ARMED, TeamState.TAKING_OFF, TeamState.FLYING]):
                    transport.push(key, status(s, t=2.0 + i).model_dump_json().encode())

            task = asyncio.create_task(later())
            st = await gs.wait_for_state(TeamState.FLYING, "LANDED", timeout=5.0, poll=2.0)
            await task
            return st

    st = run(main())
    assert st.state == TeamState.FLYING and st.t == 4.0


def test_wait_for_state_polls_status_when_the_stream_is_silent() -> None:
    polls: list[float] = []

    def answer(req: dict[str, Any]) -> Reply:
        polls.append(time.monotonic())
        return api.ok(status(TeamState.READY if len(polls) >= 3 else TeamState.PREFLIGHT))

    t0 = time.monotonic()
    st = _call(
        lambda gs: gs.wait_for_state(TeamState.READY, timeout=5.0, poll=0.05),
        FakeStation({Verb.STATUS: answer}),
    )
    assert st.state == TeamState.READY and len(polls) == 3
    assert time.monotonic() - t0 < 2.0


def test_wait_ignores_a_stream_status_older_than_a_polled_one() -> None:
    async def main() -> TeamStatus:
        transport = LocalTransport(
            FakeStation({Verb.STATUS: api.ok(status(TeamState.ARMED, t=10.0))}).handle
        )
        key = stream_key(TEAM, Stream.STATUS)
        async with connect(transport=transport) as gs:

            async def later() -> None:
                await asyncio.sleep(0.05)
                transport.push(key, status(TeamState.FLYING, t=9.0).model_dump_json().encode())
                await asyncio.sleep(0.05)
                transport.push(key, status(TeamState.FLYING, t=11.0).model_dump_json().encode())

            task = asyncio.create_task(later())
            st = await gs.wait_for_state(TeamState.FLYING, timeout=5.0, poll=2.0)
            await task
            return st

    assert run(main()).t == 11.0


def test_wait_times_out_with_the_last_state() -> None:
    t0 = time.monotonic()
    with pytest.raises(WaitTimeoutError) as info:
        _call(lambda gs: gs.wait_for_state(TeamState.FLYING, timeout=0.3, poll=0.1))
    assert 0.25 < time.monotonic() - t0 < 2.0
    assert "still IDLE (test) after 0.3 s waiting for FLYING" in str(info.value)
    assert info.value.last is not None and info.value.last.state == TeamState.IDLE


def test_wait_fails_on_aborted_unless_told_otherwise() -> None:
    fake = FakeStation({Verb.STATUS: api.ok(status(TeamState.ABORTED, cause="geofence"))})
    with pytest.raises(UnexpectedStateError, match=r"is ABORTED \(geofence\) while waiting for"):
        _call(lambda gs: gs.wait_for_state(TeamState.LANDED, timeout=2.0), fake)
    st = _call(lambda gs: gs.wait_for_state(TeamState.ABORTED, timeout=2.0), fake)
    assert st.state == TeamState.ABORTED
    with pytest.raises(WaitTimeoutError):
        _call(lambda gs: gs.wait_for_state("LANDED", timeout=0.2, poll=0.05, fail_on=()), fake)


def test_wait_until_a_predicate() -> None:
    n = 0

    def answer(req: dict[str, Any]) -> Reply:
        nonlocal n
        n += 1
        return api.ok(status(TeamState.FLYING, plan_time=0.5 * n))

    st = _call(
        lambda gs: gs.wait_until(lambda s: s.plan_time >= 2.0, timeout=5.0, poll=0.02),
        FakeStation({Verb.STATUS: answer}),
    )
    assert st.plan_time == 2.0


def test_wait_propagates_station_timeout() -> None:
    def silent(verb: str, payload: bytes) -> bytes:
        raise TimeoutError

    async def main() -> None:
        async with connect(transport=LocalTransport(silent), timeout=0.1) as gs:
            with pytest.raises(StationTimeout):
                await gs.wait_for_state(TeamState.READY, timeout=1.0)

    run(main())


# --- the contract, against the station's own handler -------------------------------------------


def test_the_real_station_handler_parses_into_the_typed_results() -> None:
    from groundstation.station.handler import StationApi
    from groundstation.station.model import accept_mission
    from tests.station.conftest import MISSION, make_rig

    rig = make_rig(accept_mission(MISSION.read_text(), str(MISSION)))
    handler = StationApi(rig.model, lambda: rig.now)

    async def main() -> None:
        async with connect(team="t", transport=LocalTransport(handler.handle, team="t")) as gs:
            st = await gs.status()
            assert st.state == TeamState.IDLE and st.mission is not None
            assert len((await gs.drones()).drones) == len(st.mission.drones)
            assert isinstance(await gs.events(), list)
            assert (await gs.validate()).valid
            assert (await gs.mission()).info.sha256 == st.mission.sha256
            with pytest.raises(ApiError) as info:
                await gs.arm()
            assert info.value.code == "refused" and "preflight" in str(info.value)
            rep = await gs.preflight()
            assert isinstance(rep, PreflightReport) and rep.ok, rep.failures()
            follower = st.mission.drones[-1]
            with pytest.raises(ApiError, match="FLYING or PAUSED") as info:
                await gs.request_formation({follower: (1.0, 0.0, 0.0)})
            assert info.value.code == "refused"
            t = await gs.arm(reason="contract test")
            assert isinstance(t, Transition) and t.previous == TeamState.READY
            assert t.cause == "contract test"  # ARMED once the acks arrive (the rig is not run)

    run(main())
    assert handler.errors == {"refused": 2}
