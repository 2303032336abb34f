"""The dependency rule of ARCHITECTURE.md, checked on the source: the core is pure."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "groundstation"
SHELLS = (
    "mission",
    "evaluate",
    "sitl",
    "bus",
    "companion",
    "commands",
    "cli",
    "station",
    "console",
    "recorder",
    "secure",
)
IMPURE = {"time", "socket", "asyncio", "threading", "subprocess", "zenoh", "pymavlink", "viser"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


CORE_FILES = sorted((PKG / "core").rglob("*.py"))


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: str(p.relative_to(PKG)))
def test_core_imports_no_shell_and_no_io(path: Path) -> None:
    for name in _imports(path):
        parts = name.split(".")
        assert not (parts[0] == "groundstation" and len(parts) > 1 and parts[1] in SHELLS), (
            f"{path.relative_to(PKG)} imports the shell module {name}"
        )
        assert parts[0] not in IMPURE, f"{path.relative_to(PKG)} imports {name} (I/O or a clock)"


def test_core_never_opens_files() -> None:
    for path in CORE_FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("open", "print", "input"), (
                    f"{path.relative_to(PKG)}:{node.lineno} calls {node.func.id}()"
                )


def test_mission_depends_on_core_only() -> None:
    for path in sorted((PKG / "mission").rglob("*.py")):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] == "groundstation" and len(parts) > 1:
                assert parts[1] in ("core", "mission"), f"{path.name} imports {name}"


def _groundstation_imports(folder: str) -> list[tuple[str, str]]:
    out = []
    for path in sorted((PKG / folder).rglob("*.py")):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] == "groundstation" and len(parts) > 1:
                out.append((path.name, parts[1]))
    return out


@pytest.mark.parametrize(
    ("shell", "allowed"),
    [
        ("station", {"core", "mission", "bus", "mocap", "station", "recorder"}),
        ("client", {"bus", "client"}),
        ("mocap", {"mocap", "bus"}),
        # secure: the companion loads its MAVLink signing key (secure/signing.py, stdlib only)
        ("companion", {"core", "bus", "companion", "secure"}),
        ("secure", {"bus", "secure"}),
        # the flight recorder takes the station's values duck-typed: it imports no shell
        ("recorder", {"core", "recorder"}),
    ],
)
def test_shells_do_not_reach_into_each_other(shell: str, allowed: set[str]) -> None:
    """The station never imports the companion, SITL or console; the client and console reach the
    station only through the API contract (bus/api.py); the recorder imports no shell."""
    for name, pkg in _groundstation_imports(shell):
        assert pkg in allowed, f"{shell}/{name} imports groundstation.{pkg}"
