"""The API's request handling: bytes in, a :class:`~groundstation.bus.api.Reply` as bytes out.

Transport-free (the Zenoh queryable in :mod:`groundstation.station.service` and the client's
in-memory transport both call :meth:`StationApi.handle`), so the whole API is testable in fast
time. Every failure becomes a Reply with an error code; nothing raises to the transport.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable

from pydantic import ValidationError

from groundstation.bus import api
from groundstation.station.model import StationModel

log = logging.getLogger("groundstation.station")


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

    def handle(self, verb: str, payload: bytes) -> bytes:
        """One request (the verb's request model as JSON; empty means defaults)."""
        return self.reply(verb, payload).model_dump_json().encode()

    def reply(self, verb: str, payload: bytes) -> api.Reply:
        self.calls += 1
        rep = self._reply(verb, payload)
        if not rep.ok and rep.error is not None:
            self.errors[rep.error.code] = self.errors.get(rep.error.code, 0) + 1
        return rep

    def _reply(self, verb: str, payload: bytes) -> api.Reply:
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
        try:
            result = self.model.request(v, req, self.clock())
        except api.ApiError as e:
            return api.Reply(ok=False, error=e.info)
        except Exception as e:  # a bug must answer, not hang the caller until its timeout
            log.exception("%s failed", verb)
            return api.error("internal", f"{verb}: internal error: {type(e).__name__}: {e}")
        return api.ok(result)
