"""The API's request handling: bytes in, a :class:`~groundstation.bus.api.Reply` as bytes out.

Transport-free (the Zenoh queryable in :mod:`groundstation.station.service` and the client's
in-memory transport both call :meth:`StationApi.handle`), so the whole API is testable in fast
time. Every failure becomes a Reply with an error code; nothing raises to the transport.

Two kinds of verbs do their heavy work off the caller's loop: missions (:attr:`StationApi.SLOW`,
parsed and validated ahead by :meth:`StationApi.prepare` on a worker thread) and decisions
(:attr:`StationApi.DECISIONS`: :meth:`StationApi.begin` on the loop returns a
:class:`PendingDecision` whose ``job.run()`` goes to a worker, then :meth:`StationApi.finish` on
the loop). :meth:`StationApi.handle` does any verb in one call.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import ValidationError

from groundstation.bus import api
from groundstation.station.model import DECISION_VERBS, DecisionJob, StationModel

log = logging.getLogger("groundstation.station")


@dataclass
class PendingDecision:
    """A decision request between :meth:`StationApi.begin` and :meth:`StationApi.finish`."""

    verb: api.Verb
    job: DecisionJob


class StationApi:
    def __init__(self, model: StationModel, clock: Callable[[], float]) -> None:
        self.model = model
        self.clock = clock
        self.calls = 0
        self.errors: dict[str, int] = {}

    SLOW = frozenset({api.Verb.UPLOAD_MISSION, api.Verb.LOAD_MISSION, api.Verb.VALIDATE})
    """Verbs whose work (parsing and checking a mission: ~0.1–1 s) :meth:`prepare` can do
    ahead on a worker thread, so the loop that relays poses and streams setpoints never waits."""

    def prepare(self, verb: str, payload: bytes) -> None:
        """Thread-safe: accept or check the request's mission ahead (the result is memoised in
        ``model.prepared``; :meth:`handle` then finds it). Errors are left for :meth:`handle`."""
        try:
            v = api.Verb(verb)
            if v not in self.SLOW:
                return
            req = api.request_model(v).model_validate_json(payload or b"{}")
            prepared = self.model.prepared
            if isinstance(req, api.UploadMission):
                prepared.mission(req.text, req.filename)
            elif isinstance(req, api.LoadMission):
                from pathlib import Path

                prepared.mission(Path(req.path).read_text(encoding="utf-8"), req.path)
            elif isinstance(req, api.ValidateRequest) and req.text is not None:
                prepared.report(req.text, req.filename)
        except Exception:  # handle() reports every problem with its code
            return

    DECISIONS = DECISION_VERBS
    """Verbs that run the formation planner (1 ms for 3 drones, tens of ms for 30): the shell
    calls :meth:`begin` on its loop, ``job.run()`` on a worker, then :meth:`finish`."""

    def handle(self, verb: str, payload: bytes) -> bytes:
        """One request (the verb's request model as JSON; empty means defaults)."""
        return self.reply(verb, payload).model_dump_json().encode()

    def reply(self, verb: str, payload: bytes) -> api.Reply:
        self.calls += 1
        return self._count(self._reply(verb, payload))

    def _count(self, rep: api.Reply) -> api.Reply:
        if not rep.ok and rep.error is not None:
            self.errors[rep.error.code] = self.errors.get(rep.error.code, 0) + 1
        return rep

    def begin(self, verb: str, payload: bytes) -> bytes | PendingDecision:
        """A decision verb's first step, on the loop: the reply at once (a malformed request, a
        refusal by the state), or the job to compute off the loop and pass to :meth:`finish`."""
        self.calls += 1
        got = self._parse(verb, payload)
        if isinstance(got, api.Reply):
            return self._count(got).model_dump_json().encode()
        v, req = got
        if v not in self.DECISIONS:
            return self._count(self._run(v, req)).model_dump_json().encode()
        try:
            return PendingDecision(v, self.model.begin(v, req, self.clock()))
        except api.ApiError as e:
            rep = api.Reply(ok=False, error=e.info)
        except Exception as e:
            rep = self._internal(v.value, e)
        return self._count(rep).model_dump_json().encode()

    def finish(self, pending: PendingDecision) -> bytes:
        """A decision verb's last step, on the loop, once ``pending.job.run()`` has returned."""
        try:
            rep = api.ok(self.model.finish(pending.job, self.clock()))
        except api.ApiError as e:
            rep = api.Reply(ok=False, error=e.info)
        except Exception as e:
            rep = self._internal(pending.verb.value, e)
        return self._count(rep).model_dump_json().encode()

    @staticmethod
    def _internal(verb: str, e: Exception) -> api.Reply:
        """A bug must answer, not hang the caller until its timeout."""
        log.error("%s failed", verb, exc_info=e)
        return api.error("internal", f"{verb}: internal error: {type(e).__name__}: {e}")

    def _reply(self, verb: str, payload: bytes) -> api.Reply:
        got = self._parse(verb, payload)
        if isinstance(got, api.Reply):
            return got
        return self._run(*got)

    def _parse(self, verb: str, payload: bytes) -> api.Reply | tuple[api.Verb, api.Request]:
        """The verb and its request model, or the error reply."""
        try:
            v = api.Verb(verb)
        except ValueError:
            return api.error(
                "unknown_verb",
                f"unknown verb {verb!r}; the station serves: "
                + ", ".join(x.value for x in api.Verb),
            )
        model = api.request_model(v)
        try:
            raw = json.loads(payload) if payload else {}
        except (ValueError, UnicodeDecodeError) as e:
            return api.error("bad_request", f"{verb}: the request is not JSON: {e}")
        if not isinstance(raw, dict):
            return api.error("bad_request", f"{verb}: the request must be a JSON object")
        version = raw.get("v", api.API_VERSION)
        if version != api.API_VERSION:
            return api.error(
                "version",
                f"{verb}: API version {version!r} is not served; this "
                f"station speaks version {api.API_VERSION}",
            )
        try:
            req = model.model_validate(raw)
        except ValidationError as e:
            reasons = [
                f"{'.'.join(map(str, er['loc'])) or '(request)'}: {er['msg']}" for er in e.errors()
            ]
            return api.error("bad_request", f"{verb}: invalid request", reasons)
        return v, req

    def _run(self, v: api.Verb, req: api.Request) -> api.Reply:
        try:
            result = self.model.request(v, req, self.clock())
        except api.ApiError as e:
            return api.Reply(ok=False, error=e.info)
        except Exception as e:
            return self._internal(v.value, e)
        return api.ok(result)
