"""The asyncio client of the ground-station service.

::

    async with connect("tcp/127.0.0.1:7447", team="team1") as gs:
        await gs.upload_mission(Path("missions/exp1.yaml"))
        report = await gs.preflight()
        await gs.arm()
        await gs.takeoff()
        await gs.wait_for_state(TeamState.FLYING, timeout=60)
        async for frame in gs.telemetry():
            ...

Every verb validates its arguments with the verb's request model before anything is sent (a bad
argument raises a :class:`ValueError`, pydantic's ``ValidationError`` included), sends it,
and returns the verb's typed result or raises :class:`~groundstation.bus.api.ApiError` with the
station's code, message and reasons. No answer in time raises :class:`StationTimeout`; a reply of
another API version :class:`ApiVersionError`; an unparseable reply :class:`BadReplyError`.

The stream iterators (:meth:`StationClient.telemetry` and the others) are :class:`Subscription`
objects: each subscribes at once, keeps the newest ``maxsize`` messages (the oldest dropped and
counted) and ends when it or the client is closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import operator
from collections.abc import Callable, Generator, Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path, PurePath
from types import TracebackType
from typing import Any, Generic, Self, TypeVar

from pydantic import BaseModel, ValidationError

from groundstation.bus.api import (
    API_VERSION,
    MAX_MISSION_BYTES,
    ApiError,
    ApplyFormation,
    CommandRequest,
    Decision,
    DroneStates,
    EmergencyStop,
    Empty,
    ErrorInfo,
    EventsRequest,
    FormationRequest,
    Goto,
    LoadMission,
    MissionInfo,
    MissionText,
    PoseFrame,
    PreflightReport,
    Reply,
    Request,
    StationEvent,
    Stream,
    TeamState,
    TeamStatus,
    Transition,
    UploadMission,
    ValidateRequest,
    ValidationResult,
    Verb,
    stream_key,
)
from groundstation.bus.session import DEFAULT_ENDPOINT
from groundstation.client.transport import (
    ClientClosedError,
    Transport,
    ZenohTransport,
)

M = TypeVar("M", bound=BaseModel)

DEFAULT_TIMEOUT = 5.0
DEFAULT_QUEUE = 64
_MISSION_SUFFIXES = (".yaml", ".yml", ".json")


class ApiVersionError(ApiError):
    """The station speaks another API version (its reply's ``v``, or its ``version`` refusal)."""


class BadReplyError(ApiError):
    """A reply that is not a valid :class:`~groundstation.bus.api.Reply` of the verb."""


class WaitTimeoutError(TimeoutError):
    """A wait ran out of time; ``last`` is the newest TeamStatus seen."""

    def __init__(self, message: str, last: TeamStatus | None) -> None:
        super().__init__(message)
        self.last = last


class UnexpectedStateError(RuntimeError):
    """A wait saw a state it was told to fail on (ABORTED by default)."""

    def __init__(self, status: TeamStatus, waiting_for: str) -> None:
        super().__init__(
            f"team {status.team} is {status.state.value} ({status.cause}) "
            f"while waiting for {waiting_for}"
        )
        self.status = status


def _bad(message: str) -> BadReplyError:
    return BadReplyError(ErrorInfo(code="bad_reply", message=message))


_STOP = object()


class Subscription(Generic[M]):
    """An async iterator over one station stream, backed by a bounded drop-oldest queue."""

    def __init__(
        self,
        client: StationClient,
        stream: Stream,
        model: type[M],
        maxsize: int = DEFAULT_QUEUE,
    ) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self.key = stream_key(client.team, stream)
        self.stream = stream
        self.model = model
        self.dropped = 0
        """Messages dropped because the queue was full (the oldest go first)."""
        self.malformed = 0
        """Messages that did not parse as ``model`` (skipped)."""
        self._client = client
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize)
        self._closed = False
        loop = client.loop
        deliver = self._deliver

        def on_message(payload: bytes) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed while the transport delivers
                loop.call_soon_threadsafe(deliver, payload)

        self._unsubscribe = client.transport.subscribe(self.key, on_message)
        client._subscriptions.add(self)

    def _deliver(self, payload: bytes) -> None:
        if self._closed:
            return
        try:
            msg = self.model.model_validate_json(payload)
        except ValidationError:
            self.malformed += 1
            return
        self._put(msg)

    def _put(self, item: Any) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            if item is not _STOP:
                self.dropped += 1
                self._client.dropped[self.stream.value] += 1
        self._queue.put_nowait(item)

    def __aiter__(self) -> Self:
        return self

    async def __anext__(self) -> M:
        if self._closed and self._queue.empty():
            raise StopAsyncIteration
        item = await self._queue.get()
        if item is _STOP:
            self._queue.put_nowait(_STOP)  # later calls end too
            raise StopAsyncIteration
        return item

    async def get(self, timeout: float | None = None) -> M:
        """The next message; :class:`TimeoutError` after ``timeout`` s, StopAsyncIteration."""
        return await asyncio.wait_for(self.__anext__(), timeout)

    def close(self) -> None:
        """Unsubscribe; the iteration ends after the messages already queued."""
        if self._closed:
            return
        self._closed = True
        self._unsubscribe()
        self._client._subscriptions.discard(self)
        self._put(_STOP)

    async def aclose(self) -> None:
        self.close()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


def _stream(fn: Callable[..., Subscription[Any]]) -> Callable[..., Subscription[Any]]:
    """Mark a method returning a :class:`Subscription` (the sync wrapper forwards these too)."""
    fn._stream = True  # type: ignore[attr-defined]
    return fn


def _vec3(name: str, v: Sequence[float]) -> tuple[float, float, float]:
    t = tuple(float(x) for x in v)
    if len(t) != 3:
        raise ValueError(f"{name} must have 3 components (x, y, z in m), got {len(t)}")
    if not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name} must be finite, got {t}")
    return t  # type: ignore[return-value]


def _read_mission(text_or_path: str | PathLike[str], filename: str | None) -> tuple[str, str]:
    """(text, filename): a Path or an existing file's path is read, other strings are the text."""
    path: Path | None = None
    if isinstance(text_or_path, PathLike):
        path = Path(text_or_path)
    elif isinstance(text_or_path, str):
        s = text_or_path
        if "\n" not in s and len(s) < 4096:
            candidate = Path(s).expanduser()
            try:
                is_file = candidate.is_file()
            except (OSError, ValueError):  # a name too long, a NUL: text, not a path
                is_file = False
            if is_file:
                path = candidate
            elif candidate.suffix.lower() in _MISSION_SUFFIXES and ":" not in s:
                # one line naming a mission file that is not there (``a: b.yaml`` is YAML text)
                raise FileNotFoundError(f"mission file not found: {s}")
    else:
        raise TypeError(f"mission must be text or a path, got {type(text_or_path).__name__}")
    if path is not None:
        name = filename or path.name
        _check_size(path.stat().st_size, name)
        data = path.read_bytes()
        _check_size(len(data), name)
        return data.decode("utf-8"), name
    text = str(text_or_path)
    name = filename or "mission.yaml"
    _check_size(len(text.encode("utf-8")), name)
    return text, name


def _check_size(n: int, name: str) -> None:
    if n > MAX_MISSION_BYTES:
        raise ValueError(
            f"{name} is {n} bytes; the station accepts missions up to {MAX_MISSION_BYTES} bytes "
            f"({MAX_MISSION_BYTES // 1024} KiB, MAX_MISSION_BYTES)"
        )


class StationClient:
    """One station's API and streams over a :class:`Transport` (module docstring)."""

    def __init__(
        self,
        transport: Transport,
        team: str = "team1",
        timeout: float = DEFAULT_TIMEOUT,
        *,
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        """Use :func:`connect` instead; ``loop`` defaults to the running one."""
        stream_key(team, Stream.STATUS)  # validates the team name
        if getattr(transport, "team", team) != team:
            raise ValueError(
                f"the transport addresses team {transport.team!r}, not {team!r}"  # type: ignore[attr-defined]
            )
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        self.transport = transport
        self.team = team
        self.timeout = float(timeout)
        """s, how long each request waits for the station's answer."""
        self.loop = loop or asyncio.get_running_loop()
        self.dropped: dict[str, int] = {s.value: 0 for s in Stream}
        """Stream messages dropped by full queues, by stream."""
        self._subscriptions: set[Subscription[Any]] = set()
        self._closed = False

    @property
    def endpoint(self) -> str:
        return self.transport.endpoint

    @property
    def closed(self) -> bool:
        return self._closed

    # --- plumbing ---------------------------------------------------------------------------

    async def _call(
        self, verb: Verb, request: Request, model: type[M], timeout: float | None = None
    ) -> M:
        """Send ``request``, parse the reply as ``model`` or raise the station's error."""
        result = await self._call_raw(verb, request, timeout)
        try:
            return model.model_validate(result)
        except ValidationError as e:
            raise _bad(f"{verb.value}: result is not a {model.__name__}: {e}") from None

    async def _call_raw(
        self, verb: Verb, request: Request, timeout: float | None = None
    ) -> dict[str, Any]:
        if self._closed:
            raise ClientClosedError(f"client of {self.endpoint} is closed")
        wait = self.timeout if timeout is None else timeout
        raw = await self.transport.request(verb.value, request.model_dump_json().encode(), wait)
        return self._parse(verb, raw)

    def _parse(self, verb: Verb, raw: bytes) -> dict[str, Any]:
        where = f"{verb.value} at {self.endpoint}"
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as e:
            raise _bad(f"{where}: not JSON: {e}") from None
        if not isinstance(data, dict):
            raise _bad(f"{where}: not a JSON object")
        v = data.get("v")
        if v != API_VERSION:
            raise ApiVersionError(
                ErrorInfo(
                    code="version",
                    message=f"{where}: the station speaks API v{v}, this client v{API_VERSION}",
                    details={"station": v, "client": API_VERSION},
                )
            )
        try:
            reply = Reply.model_validate(data)
        except ValidationError as e:
            raise _bad(f"{where}: {e}") from None
        if not reply.ok:
            info = reply.error
            if info is None:
                raise _bad(f"{where}: failed, no error")
            if info.code == "version":
                raise ApiVersionError(info)
            raise ApiError(info)
        return reply.result or {}

    async def _command(self, verb: Verb, reason: str) -> Transition:
        return await self._call(verb, CommandRequest(reason=reason), Transition)

    # --- queries ----------------------------------------------------------------------------

    async def status(self) -> TeamStatus:
        """The team's state, mission, formation and clocks."""
        return await self._call(Verb.STATUS, Empty(), TeamStatus)

    async def mission(self) -> MissionText:
        """The loaded mission: its info and the accepted text (raises if none is loaded)."""
        return await self._call(Verb.MISSION, Empty(), MissionText)

    async def drones(self) -> DroneStates:
        """Every drone's status (link, pose, observer, battery, ...)."""
        return await self._call(Verb.DRONES, Empty(), DroneStates)

    async def events(self, after: int = -1, limit: int = 500) -> list[StationEvent]:
        """The events with ``seq > after`` the station still keeps (at most ``limit``)."""
        result = await self._call_raw(Verb.EVENTS, EventsRequest(after=after, limit=limit))
        try:
            return [StationEvent.model_validate(e) for e in result["events"]]
        except (KeyError, TypeError, ValidationError) as e:
            raise _bad(f"events: not a list of StationEvent: {e}") from None

    # --- missions ---------------------------------------------------------------------------

    async def upload_mission(
        self, text_or_path: str | PathLike[str], filename: str | None = None
    ) -> MissionInfo:
        """Load a mission from text, a :class:`~pathlib.Path`, or the path of an existing file.

        ``filename`` (default: the file's name, else ``mission.yaml``) picks the format by its
        suffix and names the mission in reports. Missions over MAX_MISSION_BYTES are refused here.
        """
        text, name = _read_mission(text_or_path, filename)
        return await self._call(
            Verb.UPLOAD_MISSION, UploadMission(text=text, filename=name), MissionInfo
        )

    async def load_mission(self, path: str | PurePath) -> MissionInfo:
        """Load a mission file that is on the station's host (nothing is read here)."""
        return await self._call(Verb.LOAD_MISSION, LoadMission(path=str(path)), MissionInfo)

    async def validate(
        self, text: str | PathLike[str] | None = None, filename: str | None = None
    ) -> ValidationResult:
        """Check mission text or a local file without loading it; None checks the loaded one."""
        if text is None:
            req = ValidateRequest(text=None, filename=filename or "mission.yaml")
        else:
            body, name = _read_mission(text, filename)
            req = ValidateRequest(text=body, filename=name)
        return await self._call(Verb.VALIDATE, req, ValidationResult)

    async def preflight(self) -> PreflightReport:
        """Run the preflight checks (companions, links, mocap, parameters, battery, mission...)."""
        return await self._call(Verb.PREFLIGHT, Empty(), PreflightReport)

    # --- the flight -------------------------------------------------------------------------

    async def arm(self, reason: str = "") -> Transition:
        """Arm every drone (READY → ARMED)."""
        return await self._command(Verb.ARM, reason)

    async def takeoff(self, reason: str = "") -> Transition:
        """Take off to the mission's start formation (ARMED → TAKING_OFF)."""
        return await self._command(Verb.TAKEOFF, reason)

    async def start(self, reason: str = "") -> Transition:
        """Start the mission's plan."""
        return await self._command(Verb.START, reason)

    async def pause(self, reason: str = "") -> Transition:
        """Slow the plan to a hover (FLYING → PAUSED)."""
        return await self._command(Verb.PAUSE, reason)

    async def resume(self, reason: str = "") -> Transition:
        """Continue the plan (PAUSED → FLYING)."""
        return await self._command(Verb.RESUME, reason)

    async def land(self, reason: str = "") -> Transition:
        """Land the team where it is."""
        return await self._command(Verb.LAND, reason)

    async def abort(self, reason: str = "") -> Transition:
        """Abort the mission: the station's safe landing."""
        return await self._command(Verb.ABORT, reason)

    async def emergency_stop(self, confirm: bool = False, reason: str = "") -> Transition:
        """Cut every motor at once: the drones fall and drop the payload. Needs ``confirm=True``."""
        if confirm is not True:
            raise ValueError(
                "emergency_stop cuts every motor at once: the drones fall and drop the payload. "
                "Call emergency_stop(confirm=True) to do it; land() or abort() bring them down."
            )
        return await self._call(
            Verb.EMERGENCY_STOP, EmergencyStop(confirm=True, reason=reason), Transition
        )

    async def reset(self, reason: str = "") -> Transition:
        """Back to IDLE after a landing or an abort."""
        return await self._command(Verb.RESET, reason)

    # --- formation and goto -----------------------------------------------------------------

    async def request_formation(
        self,
        gammas: Mapping[int, Sequence[float]],
        blend: float = 4.0,
        apply: bool = False,
    ) -> Decision:
        """Ask the planner to check new γ_i (m, world) by follower id; ``apply`` commits it.

        Returns the decision, accepted or not (``.accepted``, ``.reasons``): nothing flies unless
        ``apply`` or a later :meth:`apply_formation`.
        """
        if not isinstance(gammas, Mapping):
            raise TypeError(f"gammas must map drone id to (x, y, z), got {type(gammas).__name__}")
        g = {operator.index(k): _vec3(f"gammas[{k}]", v) for k, v in gammas.items()}
        req = FormationRequest(gammas=g, blend=blend, apply=apply)
        return await self._call(Verb.REQUEST_FORMATION, req, Decision)

    async def apply_formation(self, decision: Decision | int, at: float | None = None) -> Decision:
        """Commit an accepted formation decision (or its id) at mission time ``at`` (None: now)."""
        if isinstance(decision, Decision):
            if decision.kind != "formation":
                raise ValueError(f"decision {decision.id} is a {decision.kind}, not a formation")
            if not decision.accepted:
                why = "; ".join(decision.reasons) or "no reason given"
                raise ValueError(f"decision {decision.id} was rejected: {why}")
            ident = decision.id
        else:
            ident = operator.index(decision)
        if at is not None and not math.isfinite(at):
            raise ValueError(f"at must be a finite mission time, got {at}")
        return await self._call(
            Verb.APPLY_FORMATION, ApplyFormation(decision=ident, at=at), Decision
        )

    async def goto(
        self, target: Sequence[float], duration: float | None = None, apply: bool = True
    ) -> Decision:
        """Move the leader's reference to ``target`` (m, world); ``apply=False`` only checks."""
        req = Goto(target=_vec3("target", target), duration=duration, apply=apply)
        return await self._call(Verb.GOTO, req, Decision)

    # --- waiting ----------------------------------------------------------------------------

    async def wait_until(
        self,
        predicate: Callable[[TeamStatus], bool],
        timeout: float = 30.0,
        *,
        poll: float = 0.5,
        fail_on: Iterable[TeamState | str] = (TeamState.ABORTED,),
        what: str = "the condition",
    ) -> TeamStatus:
        """The first TeamStatus for which ``predicate`` holds.

        Reads the status stream and polls :meth:`status` whenever the stream is silent for
        ``poll`` s. Raises :class:`WaitTimeoutError` after ``timeout`` s and
        :class:`UnexpectedStateError` on a state in ``fail_on`` that ``predicate`` rejects.
        """
        bad = {TeamState(s) for s in fail_on}
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        last: TeamStatus | None = None
        async with self.status_stream(maxsize=8) as sub:
            st: TeamStatus | None = await self._call(
                Verb.STATUS, Empty(), TeamStatus, min(self.timeout, max(timeout, 0.05))
            )
            while True:
                if st is not None and not (
                    last is not None and st.epoch == last.epoch and st.t < last.t
                ):  # a stream message older than a polled status is stale
                    last = st
                    if predicate(st):
                        return st
                    if st.state in bad:
                        raise UnexpectedStateError(st, what)
                remaining = deadline - loop.time()
                if remaining <= 0:
                    now = f"{last.state.value} ({last.cause})" if last else "unknown"
                    raise WaitTimeoutError(
                        f"team {self.team} at {self.endpoint}: still {now} after {timeout:g} s "
                        f"waiting for {what}",
                        last,
                    )
                try:
                    st = await sub.get(min(poll, remaining))
                except TimeoutError:
                    if deadline - loop.time() <= 0:
                        st = None
                        continue
                    st = await self._call(
                        Verb.STATUS,
                        Empty(),
                        TeamStatus,
                        min(self.timeout, max(deadline - loop.time(), 0.05)),
                    )
                except StopAsyncIteration:
                    raise ClientClosedError(f"{self.endpoint}: closed while waiting") from None

    async def wait_for_state(
        self,
        *states: TeamState | str,
        timeout: float = 30.0,
        poll: float = 0.5,
        fail_on: Iterable[TeamState | str] = (TeamState.ABORTED,),
    ) -> TeamStatus:
        """The first TeamStatus in one of ``states`` (see :meth:`wait_until`)."""
        if not states:
            raise ValueError("wait_for_state needs at least one state")
        want = {TeamState(s) for s in states}
        return await self.wait_until(
            lambda s: s.state in want,
            timeout,
            poll=poll,
            fail_on=fail_on,
            what=" or ".join(sorted(s.value for s in want)),
        )

    # --- streams ----------------------------------------------------------------------------

    @_stream
    def telemetry(self, maxsize: int = DEFAULT_QUEUE) -> Subscription[DroneStates]:
        """Every drone's status, ~10 Hz (``gs/<team>/station/drones``)."""
        return self._subscribe(Stream.DRONES, DroneStates, maxsize)

    @_stream
    def poses(self, maxsize: int = DEFAULT_QUEUE) -> Subscription[PoseFrame]:
        """Tracked bodies, ~30 Hz."""
        return self._subscribe(Stream.POSES, PoseFrame, maxsize)

    @_stream
    def events_stream(self, maxsize: int = 1024) -> Subscription[StationEvent]:
        """Station events as they happen (use :meth:`events` for the past ones)."""
        return self._subscribe(Stream.EVENTS, StationEvent, maxsize)

    @_stream
    def decisions(self, maxsize: int = 256) -> Subscription[Decision]:
        """Every formation and goto decision, whoever asked for it."""
        return self._subscribe(Stream.DECISIONS, Decision, maxsize)

    @_stream
    def status_stream(self, maxsize: int = DEFAULT_QUEUE) -> Subscription[TeamStatus]:
        """TeamStatus, a few Hz and on every change."""
        return self._subscribe(Stream.STATUS, TeamStatus, maxsize)

    def _subscribe(self, stream: Stream, model: type[M], maxsize: int) -> Subscription[M]:
        if self._closed:
            raise ClientClosedError(f"client of {self.endpoint} is closed")
        return Subscription(self, stream, model, maxsize)

    # --- life cycle -------------------------------------------------------------------------

    async def aclose(self) -> None:
        """End every stream iterator and close the transport."""
        if self._closed:
            return
        self._closed = True
        for sub in list(self._subscriptions):
            sub.close()
        await asyncio.to_thread(self.transport.close)

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()


class Connection:
    """What :func:`connect` returns: ``async with`` it, or await it (then ``aclose`` yourself)."""

    def __init__(self, make: Callable[[], Transport], team: str, timeout: float) -> None:
        self._make = make
        self._team = team
        self._timeout = timeout
        self._client: StationClient | None = None

    async def _open(self) -> StationClient:
        transport = await asyncio.to_thread(self._make)  # opening a session may block briefly
        try:
            return StationClient(transport, self._team, self._timeout)
        except BaseException:
            transport.close()
            raise

    def __await__(self) -> Generator[Any, None, StationClient]:
        return self._open().__await__()

    async def __aenter__(self) -> StationClient:
        self._client = await self._open()
        return self._client

    async def __aexit__(self, *exc: object) -> None:
        if self._client is not None:
            await self._client.aclose()


def connect(
    endpoint: str | Sequence[str] | None = DEFAULT_ENDPOINT,
    team: str = "team1",
    timeout: float = DEFAULT_TIMEOUT,
    transport: Transport | None = None,
    *,
    config_file: str | Path | None = None,
    mode: str = "peer",
) -> Connection:
    """``async with connect(endpoint, team) as gs:`` a :class:`StationClient`.

    Without ``transport``, a :class:`ZenohTransport` to ``endpoint`` (``mode`` and
    ``config_file`` as there). The same script runs against the SITL or the lab: only the
    endpoint changes.
    """
    if transport is not None:
        given = transport
        return Connection(lambda: given, team, timeout)
    return Connection(
        lambda: ZenohTransport(endpoint, config_file, team=team, mode=mode), team, timeout
    )
