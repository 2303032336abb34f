"""The station's configuration file (YAML): what a lab sets once for a day of flights.

Every field has a default; the file names only what differs, and command-line flags override the
file. Unknown fields are refused with their path (``extra="forbid"``)::

    team: team1
    bus: {listen: ["tcp/127.0.0.1:7447"]}        # or connect: [...] / config_file: zenoh.json5
    mocap:
      source: natnet:1511                        # natnet[:PORT] | relay | bus | none
      host: 127.0.0.1                            # address to receive on
      multicast: 239.255.42.99                   # optional group to join
      server: 192.168.1.10:1510                  # optional Motive command port (names, version)
      axis: yup                                  # Motive's default; Qualisys: zup
      rate_hz: 120
      max_speed: 5.0                             # m/s: faster jumps are outliers
      bodies: {drone1: 1, drone2: 2, drone3: 3}  # rigid body name or id → drone id
      payload: payload1                          # rigid body of the payload, or null
    handover: 0.5                                # m, flight controllers' own take-off height
    preflight: {start_tolerance: 0.3, battery_min_pct: 30}
    safety:                                      # team triggers: station/safety.py's table
      member_stale: 1.0                          # s of silence: a member is lost
      member_response: descend                   # descend | hold | land | none
      battery_low: {threshold: 30, response: land}  # any trigger: response, threshold, after
    record: flights                              # flight recordings' folder; null: none
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from groundstation.bus.session import DEFAULT_ENDPOINT, BusConfig
from groundstation.station.model import StationConfig
from groundstation.station.preflight import PreflightConfig
from groundstation.station.service import MocapMap, ServiceConfig

Pos = Annotated[float, Field(gt=0)]


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names the file and field."""


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


class BusSpec(_M):
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    config_file: str | None = None


class MocapSpec(_M):
    source: str = "bus"
    host: str = "127.0.0.1"
    multicast: str | None = None
    server: str | None = None
    axis: Literal["yup", "zup"] = "yup"
    rate_hz: Pos = 120.0
    max_speed: Pos = 5.0
    bodies: dict[int | str, int] = Field(default_factory=dict)
    payload: int | str | None = 101

    @field_validator("source")
    @classmethod
    def _source(cls, v: str) -> str:
        kind, _, port = v.partition(":")
        if kind not in ("natnet", "relay", "bus", "none") or (port and kind != "natnet"):
            raise ValueError("expected natnet[:PORT], relay, bus or none")
        if port and not (port.isdigit() and 0 < int(port) < 65536):
            raise ValueError(f"bad NatNet port {port!r}")
        return v

    @field_validator("server")
    @classmethod
    def _server(cls, v: str | None) -> str | None:
        if v is not None:
            host, sep, port = v.rpartition(":")
            if not sep or not host or not port.isdigit():
                raise ValueError("expected HOST:PORT, e.g. 127.0.0.1:1510")
        return v


class PreflightSpec(_M):
    start_tolerance: Pos = PreflightConfig.start_tolerance
    on_ground_z: Pos = PreflightConfig.on_ground_z
    ext_nav_tolerance: Pos = PreflightConfig.ext_nav_tolerance
    ext_nav_settle: Annotated[float, Field(ge=0)] = PreflightConfig.ext_nav_settle
    battery_min_pct: Annotated[int, Field(ge=0, le=100)] = PreflightConfig.battery_min_pct
    battery_min_v: Annotated[float, Field(ge=0)] = PreflightConfig.battery_min_v
    mocap_required: bool = True


Response = Literal["descend", "hold", "land", "none"]


class TriggerSpec(_M):
    """One team trigger's settings over its default (groundstation/station/safety.py's table)."""

    response: Response | None = None
    threshold: float | None = None
    after: Annotated[float, Field(ge=0)] | None = None


class SafetySpec(_M):
    member_stale: Pos = StationConfig.member_stale
    member_response: Response = "descend"
    fc_link_lost: TriggerSpec | None = None
    fc_failsafe: TriggerSpec | None = None
    mocap_lost: TriggerSpec | None = None
    battery_low: TriggerSpec | None = None
    battery_critical: TriggerSpec | None = None
    tracking_error: TriggerSpec | None = None
    cable_pull: TriggerSpec | None = None
    geofence: TriggerSpec | None = None
    companion_starved: TriggerSpec | None = None

    def triggers(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name in type(self).model_fields:
            v = getattr(self, name)
            if isinstance(v, TriggerSpec):
                out[name] = v.model_dump(exclude_none=True)
        return out


class StationFile(_M):
    team: str = "team1"
    bus: BusSpec = Field(default_factory=BusSpec)
    mocap: MocapSpec = Field(default_factory=MocapSpec)
    handover: Pos = 0.5
    preflight: PreflightSpec = Field(default_factory=PreflightSpec)
    safety: SafetySpec = Field(default_factory=SafetySpec)
    lockstep: bool = False
    """Simulation only: the clock from the lockstep SITL (``groundstation sitl --lockstep``)."""
    record: str | None = "flights"
    """Folder of the flight recordings (MCAP, one file per mission flown; relative to the
    working directory); null records nothing."""

    def service_config(self) -> ServiceConfig:
        b = self.bus
        listen = b.listen or ([] if (b.connect or b.config_file) else [DEFAULT_ENDPOINT])
        m = self.mocap
        server = None
        if m.server is not None:
            host, _, port = m.server.rpartition(":")
            server = (host, int(port))
        pf = self.preflight.model_dump()
        required = pf.pop("mocap_required")
        return ServiceConfig(
            station=StationConfig(
                team=self.team,
                handover=self.handover,
                mocap_required=required,
                preflight=PreflightConfig(**pf),
                member_stale=self.safety.member_stale,
                member_response=self.safety.member_response,
                triggers=self.safety.triggers(),
            ),
            bus=BusConfig(listen=listen, connect=b.connect, config_file=b.config_file),
            mocap=m.source,
            mocap_host=m.host,
            mocap_multicast=m.multicast,
            mocap_axis=m.axis,
            mocap_server=server,
            mocap_map=MocapMap(dict(m.bodies), m.payload),
            mocap_rate_hz=m.rate_hz,
            max_speed=m.max_speed,
            lockstep=self.lockstep,
            record_dir=self.record,
        )


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> StationFile:
    """The file (if any) with ``overrides`` (nested dicts, e.g. from flags) on top."""
    data: dict[str, Any] = {}
    where = "command line"
    if path is not None:
        where = str(path)
        try:
            raw = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except OSError as e:
            raise ConfigError(f"cannot read {path}: {e.strerror or e}") from e
        except yaml.YAMLError as e:
            raise ConfigError(f"{path}: not YAML: {e}") from e
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ConfigError(f"{path}: expected a mapping at the top, got {type(raw).__name__}")
        data = raw
    try:
        return StationFile.model_validate(_merge(data, overrides or {}))
    except ValidationError as e:
        lines = [f"  {'.'.join(map(str, er['loc'])) or '(top)'}: {er['msg']}" for er in e.errors()]
        raise ConfigError(f"{where}: invalid station configuration:\n" + "\n".join(lines)) from e
