"""Acceptance tests of the mission validator and the ``groundstation validate`` command."""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.cli import main
from groundstation.mission.validate import validate_file, validate_text

ROOT = Path(__file__).resolve().parents[2]
EXP3A = ROOT / "mission_files" / "paper_exp3a_vertical_slit.yaml"
EXP3B = ROOT / "mission_files" / "paper_exp3b_ceiling_wall.yaml"


def load(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def check(doc: dict, tmp_path: Path, name: str = "m.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return validate_file(p)


def errors(rep, kind: str | None = None) -> list:
    return [e for e in rep.errors if kind is None or (e.finding and e.finding.kind == kind)]


# --- the paper's experiment 3 ---------------------------------------------------------------------


def test_exp3b_formation2_over_wall_accepted() -> None:
    rep = validate_file(EXP3B)
    assert rep.ok, [str(p) for p in rep.errors]
    f = rep.summary["formations"]
    assert f[0]["depth_below_leader"] == pytest.approx(0.99, abs=0.01)
    assert f[1]["depth_below_leader"] == pytest.approx(0.48, abs=0.01)
    assert rep.summary["min_clearance"]["payload / wall"]["value"] == pytest.approx(0.467, abs=0.01)


def test_exp3b_formation1_over_wall_rejected(tmp_path: Path) -> None:
    doc = load(EXP3B)
    doc["plan"] = [s for s in doc["plan"] if s["type"] != "formation"]
    rep = check(doc, tmp_path)
    assert not rep.ok
    hits = [e for e in rep.errors if e.finding.obstacle == "wall" and "payload" in e.message]
    assert len(hits) == 1
    e = hits[0]
    assert "cross_wall" in e.message and "payload passes 0.04 m into obstacle 'wall'" in e.message
    assert e.path == "plan[3]" and e.line is not None
    # the cables graze it too; nothing else is wrong
    assert {x.finding.obstacle for x in rep.errors} == {"wall"}


def test_exp3a_slit_accepted_and_tall_tripods_rejected(tmp_path: Path) -> None:
    assert validate_file(EXP3A).ok
    doc = load(EXP3A)
    for b in doc["environment"]["boxes"]:
        b["hi"][2] = 2.5  # tripods reaching above the flight altitude
    rep = check(doc, tmp_path)
    bad = {(e.finding.obstacle, e.finding.drones) for e in errors(rep, "clearance")}
    assert ("tripod_left", (1,)) in bad and ("tripod_right", (2,)) in bad
    assert any("drone 2 passes 0.10 m into obstacle 'tripod_left'" in e.message for e in rep.errors)
    assert not any("payload" in e.message for e in rep.errors)  # the payload still fits


# --- each check ---------------------------------------------------------------------------------


def test_swap_blend_rejected_though_both_ends_legal(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["environment"]["boxes"] = []
    swap = {
        "type": "formation",
        "name": "swap",
        "gammas": {2: [1.0, -0.6, 0.0], 3: [1.0, 0.6, 0.0]},
    }
    doc["plan"].insert(2, dict(swap, blend=4))
    # back to the original sides before landing, so the only difference is the blends
    doc["plan"].insert(
        3, {"type": "formation", "gammas": {2: [1.0, 0.6, 0.0], 3: [1.0, -0.6, 0.0]}}
    )
    rep = check(doc, tmp_path)
    sep = errors(rep, "separation")
    assert len(sep) == 2 and all(e.finding.drones == (1, 2) for e in sep)
    assert sep[0].message.startswith("formation change 'swap' (plan[2]) at t=")
    assert "drones 2 and 3 come 0.00 m apart (limit 0.80 m)" in sep[0].message
    assert sep[0].path == "plan[2]" and sep[0].line is not None
    # both ends alone are legal: start in the swapped formation, never blend
    doc2 = load(EXP3A)
    doc2["environment"]["boxes"] = []
    doc2["team"]["formation"] = {2: [1.0, -0.6, 0.0], 3: [1.0, 0.6, 0.0]}
    assert check(doc2, tmp_path, "ends.yaml").ok


def test_separation_from_leader(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["team"]["formation"][2] = [0.5, 0.3, 0.0]
    sep = errors(check(doc, tmp_path), "separation")
    assert sep and all(e.finding.drones == (0, 1) for e in sep)
    assert "drones 1 and 2 come 0.58 m apart (limit 0.80 m)" in sep[0].message


def test_reach(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["plan"].insert(2, {"type": "formation", "gammas": {2: [2.6, 0.6, 0.0]}})
    rep = check(doc, tmp_path)
    assert not rep.ok
    text = (tmp_path / "m.yaml").read_text().splitlines()
    msgs = [str(e) for e in rep.errors]
    assert any("cannot reach a common point" in m and "plan[2].gammas" in m for m in msgs), msgs
    # the line of the formation step's gammas in the dumped file
    assert "gammas" in text[rep.errors[0].line - 1]
    assert [e.line for e in rep.errors] == [
        next(k for k, x in enumerate(text) if "gammas" in x) + 1
    ]


def test_thrust_margin(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["team"]["drones"][2]["f_max"] = 10.5
    thr = errors(check(doc, tmp_path), "thrust")
    assert thr and {e.finding.drones for e in thr} == {(2,)}
    assert "drone 3 needs" in thr[0].message and "f_max 10.5 N (limit 80%)" in thr[0].message


def test_geofence(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["safety"]["geofence"]["hi"][0] = 2.5  # followers fly to x = 3.0
    geo = errors(check(doc, tmp_path), "geofence")
    assert {e.finding.drones for e in geo} == {(1,), (2,), ()}  # () is the payload (x = 2.73)
    assert "drone 2 leaves the geofence by 0.70 m" in geo[0].message
    assert geo[0].path in ("plan[2]", "plan[3]")  # the goto and the hold after it


def test_ceiling(tmp_path: Path) -> None:
    doc = load(EXP3B)
    doc["safety"]["drone_clearance"] = 0.15  # the default: 0.14 m of headroom is not enough
    ceil = errors(check(doc, tmp_path), "ceiling")
    assert len({e.finding.drones for e in ceil}) == 3
    assert "drone 1 clears the ceiling by only 0.14 m (needs 0.15 m)" in ceil[0].message


def test_speed_and_acceleration_limits(tmp_path: Path) -> None:
    doc = load(EXP3A)
    doc["plan"].insert(2, {"type": "formation", "gammas": {2: [1.6, 0.9, 0.0]}, "blend": 0.4})
    rep = check(doc, tmp_path)
    kinds = {e.finding.kind for e in rep.errors}
    assert {"speed", "acceleration"} <= kinds
    spd = errors(rep, "speed")[0]
    assert spd.finding.drones == (1,) and "drone 2's reference speed" in spd.message


def test_schema_errors_have_paths_and_lines() -> None:
    text = EXP3B.read_text()
    lines = text.splitlines()
    rep = validate_text(text.replace("blend: 6\n", "blend: 6\n    colour: red\n", 1), "bad.yaml")
    assert [(e.path, e.source) for e in rep.errors] == [("plan[2].colour", "schema")]
    assert rep.errors[0].line == next(k for k, x in enumerate(lines) if "blend: 6" in x) + 2
    rep = validate_text(text.replace("altitude: 1.8", "altitude: 2.5"), "bad.yaml")
    assert [e.path for e in rep.errors] == ["plan[0].altitude"]
    assert "not below ceiling_z" in rep.errors[0].message
    assert rep.errors[0].line == next(k for k, x in enumerate(lines) if "altitude: 1.8" in x) + 1


# --- the command -------------------------------------------------------------------------------


def test_command_exit_codes_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(EXP3B)]) == 0
    out = capsys.readouterr().out
    assert "valid (0 errors" in out and "payload 0.48 m below the leader" in out
    doc = load(EXP3B)
    doc["plan"] = [s for s in doc["plan"] if s["type"] != "formation"]
    bad = tmp_path / "f1.yaml"
    bad.write_text(yaml.safe_dump(doc, sort_keys=False))
    assert main(["validate", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "INVALID" in out and "line " in out and "obstacle 'wall'" in out
    assert main(["validate", str(bad), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["valid"] is False
    e = next(x for x in rep["errors"] if x["obstacle"] == "wall" and "payload" in x["message"])
    assert e["path"] == "plan[3]" and isinstance(e["line"], int) and e["kind"] == "clearance"
    assert rep["summary"]["formations"][0]["depth_below_leader"] == pytest.approx(0.99, abs=0.01)
    assert main(["validate", str(tmp_path / "missing.yaml")]) == 1


def long_mission(minutes: float = 10.0) -> dict:
    doc = copy.deepcopy(load(EXP3A))
    doc["environment"]["boxes"] = []
    plan = doc["plan"][:2]
    t, k = 0.0, 0
    while t < minutes * 60:
        y = 1.5 if k % 2 == 0 else -1.5
        plan.append({"type": "goto", "target": [0.0, y, 1.8], "max_speed": 0.5})
        g = (
            [[1.65, 0.95, 0.0], [1.65, -0.95, 0.0]]
            if k % 2 == 0
            else [[1.0, 0.6, 0.0], [1.0, -0.6, 0.0]]
        )
        plan.append({"type": "formation", "gammas": {2: g[0], 3: g[1]}, "blend": 5})
        plan.append({"type": "hold", "duration": 3})
        t += 20.0
        k += 1
    plan.append(doc["plan"][-1])
    doc["plan"] = plan
    return doc


def test_ten_minute_mission_is_fast(tmp_path: Path) -> None:
    p = tmp_path / "long.yaml"
    p.write_text(yaml.safe_dump(long_mission(), sort_keys=False))
    validate_file(p)
    t0 = time.perf_counter()
    rep = validate_file(p)
    elapsed = time.perf_counter() - t0
    assert rep.summary["duration_s"] >= 600
    assert elapsed < 3.0  # loose on shared CI cores; bench/bench_planning.py asserts nothing


# --- where findings point -----------------------------------------------------------------------

EXP2 = ROOT / "mission_files" / "paper_exp2_wind.yaml"


def test_blend_during_goto_points_at_the_formation_step() -> None:
    text = EXP2.read_text()
    lines = text.splitlines()
    # the with_next blend back to formation 1 swaps the followers' sides during the goto 'return'
    bad = text.replace(
        "gammas: {2: [1.0, 0.6, 0.0], 3: [1.0, -0.6, 0.0]}\n    with_next: true",
        "gammas: {2: [1.65, -0.95, 0.0], 3: [1.65, 0.95, 0.0]}\n    with_next: true",
    )
    assert bad != text
    rep = validate_text(bad, "swap.yaml")
    sep = errors(rep, "separation")
    assert len(sep) == 1
    k = next(i for i, s in enumerate(yaml.safe_load(text)["plan"]) if s.get("with_next"))
    step_line = next(i for i, x in enumerate(lines) if "name: to_formation1" in x)  # 0-based
    assert sep[0].path == f"plan[{k}]" and sep[0].line == step_line  # the "- type:" line above
    assert sep[0].message.startswith(
        f"formation change 'to_formation1' (plan[{k}]) during goto 'return' (plan[{k + 1}]) at t="
    )


def test_reach_error_from_compile_plan_has_step_and_line() -> None:
    from groundstation.core.planning.reference import compile_plan
    from groundstation.core.planning.trajectory import PlanError
    from groundstation.mission.loader import parse_mission_with_positions

    text = EXP3B.read_text().replace("{2: [1.65, 0.95, 0.0], 3:", "{2: [2.65, 0.95, 0.0], 3:", 1)
    mission, pos = parse_mission_with_positions(text, "far.yaml")
    with pytest.raises(PlanError) as e:
        compile_plan(mission)
    assert (e.value.step, e.value.field) == (2, "gammas")
    line = pos.get(("plan", e.value.step, e.value.field))[0]
    assert text.splitlines()[line - 1].strip().startswith("gammas:")
    rep = validate_text(text, "far.yaml")
    assert [(p.path, p.line) for p in rep.errors] == [("plan[2].gammas", line)]


# --- fuzzing the validator: anything in, a report with messages out ------------------------------

_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 5),
    st.floats(-1e3, 1e3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.lists(st.floats(-4, 4), min_size=2, max_size=4),
    st.dictionaries(st.sampled_from([2, 3, "2", "x"]), st.lists(st.floats(-3, 3), max_size=4)),
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            yield from _paths(v, (*prefix, k))


_EXP3B_DOC = load(EXP3B)
_EXP3B_PATHS = [p for p in _paths(_EXP3B_DOC) if p]


def _check_report(rep) -> None:
    assert isinstance(rep.ok, bool)
    for p in rep.problems:
        assert p.severity in ("error", "warning") and isinstance(p.message, str) and p.message
        assert p.line is None or p.line >= 1
    if rep.ok:
        assert rep.summary["duration_s"] > 0
    rep.format_text()
    json.dumps(rep.to_dict(), default=str)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_EXP3B_PATHS), _values, st.booleans())
def test_fuzz_validator_mutated_mission(path, value, as_json) -> None:
    data = copy.deepcopy(_EXP3B_DOC)
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    if as_json:
        text = json.dumps(data, allow_nan=True, default=str)
        _check_report(validate_text(text, "fuzz.json", dt=0.2))
    else:
        _check_report(validate_text(yaml.safe_dump(data), "fuzz.yaml", dt=0.2))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.one_of(
            st.fixed_dictionaries(
                {
                    "type": st.just("goto"),
                    "target": st.lists(st.floats(-5, 5), min_size=3, max_size=3),
                },
                optional={"duration": st.floats(0.1, 30), "max_speed": st.floats(0.05, 3)},
            ),
            st.fixed_dictionaries({"type": st.just("hold"), "duration": st.floats(0.1, 10)}),
            st.fixed_dictionaries(
                {
                    "type": st.just("formation"),
                    "gammas": st.dictionaries(
                        st.sampled_from([2, 3]),
                        st.lists(st.floats(-3, 3), min_size=3, max_size=3),
                        min_size=1,
                    ),
                },
                optional={"blend": st.floats(0.1, 10), "with_next": st.booleans()},
            ),
        ),
        max_size=5,
    )
)
def test_fuzz_validator_random_plans(steps) -> None:
    data = copy.deepcopy(_EXP3B_DOC)
    data["plan"] = [data["plan"][0], *steps, data["plan"][-1]]
    _check_report(validate_text(yaml.safe_dump(data), "fuzz.yaml", dt=0.2))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 3000), st.integers(1, 30))
def test_fuzz_validator_truncated_text(cut, width) -> None:
    text = EXP3B.read_text()
    cut = min(cut, len(text) - 1)
    _check_report(validate_text(text[:cut] + text[cut + width :], "fuzz.yaml", dt=0.2))


@pytest.mark.parametrize("duration", [4.476546622757236e61, 1e6])
def test_absurd_durations_are_plan_errors(duration: float) -> None:
    doc = load(EXP3B)
    doc["plan"][3]["duration"] = duration  # found by the fuzzer: overflowed / would sample forever
    rep = validate_text(yaml.safe_dump(doc), "long.yaml")
    assert not rep.ok and [p.source for p in rep.errors] == ["plan"]
