"""Flight-controller parameters: ArduPilot ``.parm`` files over a table of known parameters.

A ``.parm`` file holds ``NAME VALUE`` lines (a comma or tab also separates them); ``#`` starts a
comment. The flight controller knows a fixed table of parameters (:data:`DEFINITIONS`: name, MAVLink
type, default); files override defaults. Names a file sets that the table does not know are not
added (ArduPilot ignores them too) but collected in :attr:`ParamStore.unknown`, so a test can catch
a typo. Indices follow table order, which is stable for the life of the process.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from groundstation.core.control.gains import CascadeGains, PaperGains

# MAV_PARAM_TYPE values
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware_params"
"""The repository's ``firmware_params/`` directory."""


def _paper_defs() -> list[tuple[str, int, float]]:
    g = PaperGains()
    out: list[tuple[str, int, float]] = []
    for axes, key, vals in (
        ("XYZ", "K1", g.k1),
        ("XYZ", "K2", g.k2),
        ("RPY", "K3", g.k3),
        ("RPY", "K4", g.k4),
        ("RPY", "K5", g.k5),
    ):
        out += [(f"CSP_{key}_{a}", REAL32, float(v)) for a, v in zip(axes, vals, strict=True)]
    out += [
        ("CSP_W3", REAL32, g.W3),
        ("CSP_W0", REAL32, g.W0),
        ("CSP_DFILT_HZ", REAL32, g.derivative_cutoff_hz),
        ("CSP_TILT_MAX", REAL32, g.tilt_max_deg),
    ]
    return out


DEFINITIONS: list[tuple[str, int, float]] = [
    ("FORMAT_VERSION", INT16, 120),
    ("SYSID_THISMAV", INT16, 1),
    ("MAV_SYSID", INT16, 1),
    ("SYSID_MYGCS", INT16, 255),
    ("FRAME_CLASS", INT8, 1),
    ("FRAME_TYPE", INT8, 1),
    ("AHRS_EKF_TYPE", INT8, 3),
    ("EK3_ENABLE", INT8, 1),
    ("EK2_ENABLE", INT8, 0),
    ("EK3_SRC1_POSXY", INT8, 3),
    ("EK3_SRC1_VELXY", INT8, 3),
    ("EK3_SRC1_POSZ", INT8, 1),
    ("EK3_SRC1_VELZ", INT8, 3),
    ("EK3_SRC1_YAW", INT8, 1),
    ("VISO_TYPE", INT8, 0),
    ("VISO_DELAY_MS", INT16, 10),
    ("GPS_TYPE", INT8, 1),
    ("COMPASS_USE", INT8, 1),
    ("ARMING_CHECK", INT32, 1),
    ("DISARM_DELAY", INT8, 10),
    ("GUID_OPTIONS", INT32, 0),
    ("GUID_TIMEOUT", REAL32, 3.0),
    ("FS_GCS_ENABLE", INT8, 0),
    ("FS_GCS_TIMEOUT", REAL32, 5.0),
    ("FS_EKF_ACTION", INT8, 1),
    ("FS_EKF_THRESH", REAL32, 0.8),
    ("FS_THR_ENABLE", INT8, 1),
    ("LAND_SPEED", INT16, 50),
    ("PILOT_SPEED_UP", INT16, 250),
    ("PILOT_SPEED_DN", INT16, 0),
    ("PILOT_TKOFF_ALT", REAL32, 0.0),
    ("WPNAV_SPEED_UP", REAL32, 250.0),
    ("WPNAV_SPEED_DN", REAL32, 150.0),
    ("ANGLE_MAX", INT16, 3000),
    ("MOT_THST_HOVER", REAL32, 0.35),
    ("BATT_MONITOR", INT8, 4),
    ("BATT_CAPACITY", INT32, 5000),
    ("BATT_LOW_VOLT", REAL32, 10.5),
    # fault injection, as ArduPilot's SITL has SIM_* parameters (set them over MAVLink mid-flight)
    ("SIM_VICON_FAIL", INT8, 0),
    ("SIM_MOCAP_FAIL", INT8, 0),
    *[
        (f"SR{k}_{g}", INT16, 0)
        for k in (0, 1)
        for g in ("RAW_SENS", "EXT_STAT", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3")
    ],
    *_paper_defs(),
    ("CSP_CTRL_HZ", REAL32, PaperGains().attitude_rate_hz),
    ("CSP_CASCADE", INT8, 1),
]
"""(name, MAV_PARAM_TYPE, default) of every parameter the emulated flight controller has."""

_INT_TYPES = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}
_SPLIT = re.compile(r"[\s,]+")


@dataclass
class Param:
    name: str
    ptype: int
    value: float


class ParamStore:
    """An ordered name → value table with ArduPilot's casting rules."""

    def __init__(self, definitions: Iterable[tuple[str, int, float]] = DEFINITIONS) -> None:
        self._list: list[Param] = [Param(n, t, float(v)) for n, t, v in definitions]
        self._index = {p.name: i for i, p in enumerate(self._list)}
        self.unknown: list[str] = []
        self.version = 0
        """Incremented on every change, so users can cache derived values."""

    def __len__(self) -> int:
        return len(self._list)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._list[self._index[name]].value

    def get(self, name: str, default: float = 0.0) -> float:
        i = self._index.get(name)
        return default if i is None else self._list[i].value

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def by_index(self, i: int) -> Param | None:
        return self._list[i] if 0 <= i < len(self._list) else None

    def by_name(self, name: str) -> Param | None:
        i = self._index.get(name)
        return None if i is None else self._list[i]

    def set(self, name: str, value: float) -> Param | None:
        """Set a known parameter (cast to its type, clamped to the integer range); None if unknown
        or the value is not finite."""
        p = self.by_name(name)
        if p is None or not math.isfinite(value):
            return None
        if p.ptype in _INT_TYPES:
            lo, hi = _INT_TYPES[p.ptype]
            value = float(min(max(round(value), lo), hi))
        else:
            value = float(value)
        if value != p.value:
            p.value = value
            self.version += 1
        return p

    def load(self, path: str | Path) -> None:
        """Apply a ``.parm`` file."""
        for raw in Path(path).read_text().splitlines():
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = _SPLIT.split(line)
            if len(parts) < 2:
                raise ValueError(f"{path}: bad line {raw!r}")
            name, value = parts[0], float(parts[1])
            if self.set(name, value) is None:
                self.unknown.append(name)

    def items(self) -> list[tuple[str, float]]:
        return [(p.name, p.value) for p in self._list]


def vehicle_files(index: int, directory: str | Path = FIRMWARE_DIR) -> list[Path]:
    """The files vehicle ``index`` (1-based) loads: ``common.parm`` then ``vehicle<index>.parm``
    if it exists."""
    d = Path(directory)
    files = [d / "common.parm"]
    own = d / f"vehicle{index}.parm"
    if own.exists():
        files.append(own)
    return [f for f in files if f.exists()]


def load_vehicle_params(
    index: int, directory: str | Path = FIRMWARE_DIR, sysid: int | None = None
) -> ParamStore:
    """Parameters of vehicle ``index`` (1-based). ``sysid`` (default: ``index``) is applied when no
    per-vehicle file sets it, so SITL teams larger than the real one still get distinct ids."""
    store = ParamStore()
    files = vehicle_files(index, directory)
    for f in files:
        store.load(f)
    if len(files) < 2 or sysid is not None:
        sid = index if sysid is None else sysid
        store.set("SYSID_THISMAV", sid)
        store.set("MAV_SYSID", sid)
    return store


def paper_gains(store: ParamStore) -> PaperGains:
    """The paper controller's gains from the ``CSP_*`` parameters."""

    def tri(key: str, axes: str) -> tuple[float, float, float]:
        a, b, c = (store[f"CSP_{key}_{x}"] for x in axes)
        return (a, b, c)

    base = PaperGains()
    return PaperGains(
        k1=tri("K1", "XYZ"),
        k2=tri("K2", "XYZ"),
        W3=store["CSP_W3"],
        k3=tri("K3", "RPY"),
        k4=tri("K4", "RPY"),
        k5=tri("K5", "RPY"),
        W0=store["CSP_W0"],
        derivative_cutoff_hz=store["CSP_DFILT_HZ"],
        tilt_max_deg=store["CSP_TILT_MAX"],
        force_rate_hz=base.force_rate_hz,
        attitude_rate_hz=store["CSP_CTRL_HZ"],
    )


def cascade_gains(store: ParamStore) -> CascadeGains:
    """Cascade gains (the stock controller's defaults; tilt limit from ANGLE_MAX)."""
    from dataclasses import replace

    return replace(CascadeGains(), tilt_max_deg=store["ANGLE_MAX"] / 100.0)
