"""The physics kernel's islands: a batched world steps its teams independently, serially or on
numba's threads, with the same result bit for bit and the same events in the same order."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.core.frames import GRAVITY
from groundstation.core.geometry import Box, Environment
from groundstation.core.physics.wind import BlowerZone, WindConfig
from groundstation.core.physics.world import World, _islands, _team_pairs
from groundstation.core.vehicle import paper_team

G = GRAVITY
ENV = Environment(ceiling_z=2.2, boxes=(Box("wall", [-0.4, 0.9, 0], [0.4, 1.1, 1.4]),))
BASE = np.array([[-0.3, 0.5, 1.6], [0.3, 0.5, 1.6], [0.0, 0.1, 1.6]])


def _world(
    teams: int, parallel: bool, gusts: bool = True, ranges: int | None = None, blower: bool = True
) -> World:
    wind = WindConfig(
        constant=(0.5, 0.0, 0.0),
        gust_intensity=1.0 if gusts else 0.0,
        blowers=(BlowerZone((-1, -1, 0), (1, 1, 3), (0, 1, 0)),) if blower else (),
    )
    w = World(paper_team(3).tiled(teams), ENV, wind, seed=5, parallel=parallel)
    # every team starts the same: climbing into the ceiling and into each other, the payload
    # swinging into the wall, so the teams make events at the same steps
    w.reset(
        np.tile(BASE, (teams, 1)),
        payload_pos=np.tile([[0.0, 0.6, 0.75]], (teams, 1)),
        drone_vel=np.tile([[0.8, 0, 1.0], [-0.8, 0, 1.0], [0, 0.5, 1.0]], (teams, 1)),
    )
    if ranges is not None:
        w._nstate[3] = ranges
    return w


def _fly(w: World, calls: int = 120) -> tuple[np.ndarray, list, list]:
    rng = np.random.default_rng(1)
    n = w.n
    coll, slack = [], []
    for k in range(calls):
        w.step(rng.uniform(7, 11, n), rng.normal(0, 0.01, (n, 3)), 1 + k % 7)
        c, s = w.pop_events()
        coll += c
        slack += s
    state = np.concatenate([w._X.ravel(), w._Y.ravel(), w.tension, w._wind_out.ravel()])
    return state, coll, slack


def test_islands_of_a_batched_world_and_fallback():
    pof = paper_team(3).tiled(4).payload_of
    isl = _islands(pof, 4, _team_pairs(pof))
    np.testing.assert_array_equal(isl[:, :2], [[0, 3], [3, 6], [6, 9], [9, 12]])
    np.testing.assert_array_equal(isl[:, 2:4], [[0, 1], [1, 2], [2, 3], [3, 4]])
    np.testing.assert_array_equal(isl[:, 4:], [[0, 3], [3, 6], [6, 9], [9, 12]])
    # drones not grouped by payload: one island holding everything
    pof2 = np.array([0, 1, 0, 1])
    np.testing.assert_array_equal(_islands(pof2, 2, _team_pairs(pof2)), [[0, 4, 0, 2, 0, 2]])


@pytest.mark.parametrize("ranges", [1, 2, 3, 7])
def test_parallel_equals_serial_bit_for_bit_with_events(ranges: int):
    s_state, s_coll, s_slack = _fly(_world(5, parallel=False))
    p_state, p_coll, p_slack = _fly(_world(5, parallel=True, ranges=ranges))
    np.testing.assert_array_equal(p_state, s_state)
    assert p_coll == s_coll
    assert p_slack == s_slack
    assert len(s_coll) >= 5 * 4  # every team hit the ceiling, the wall and itself


def test_events_ordered_by_time_then_team():
    _, coll, _ = _fly(_world(4, parallel=True, gusts=False))
    keys = [(c.t, c.index // 3 if c.body != "payload" else c.index) for c in coll]
    assert keys == sorted(keys, key=lambda k: k[0])  # time order
    # without gusts the teams are identical: each event happens in every team at the same step,
    # listed team by team
    first = [c for c in coll if c.t == coll[0].t]
    teams = [c.index // 3 if c.body != "payload" else c.index for c in first]
    assert teams == sorted(teams) and set(teams) == {0, 1, 2, 3}


def test_teams_never_interact_bit_for_bit():
    # no gusts and no blower: the wind's random stream (drawn for all bodies) plays no part
    one, coll1, _ = _fly(_world(1, parallel=False, gusts=False, blower=False))
    w = _world(3, parallel=True, gusts=False, blower=False)
    rng = np.random.default_rng(1)
    for k in range(120):  # team 0 gets the single team's commands
        f = np.tile(rng.uniform(7, 11, 3), 3)
        tau = np.tile(rng.normal(0, 0.01, (3, 3)), (3, 1))
        w.step(f, tau, 1 + k % 7)
    np.testing.assert_array_equal(w._X[:3].ravel(), one[: 3 * w._X.shape[1]])
    assert w.payload_pos[0] == pytest.approx(w.payload_pos[2], abs=0)
    assert len(coll1) > 0


def test_thrust_hover_sanity_in_parallel():
    w = World(paper_team(3).tiled(12), parallel=True)
    w.reset(np.tile(BASE[:, :2], (12, 1)))
    w.step(np.full(w.n, (0.8 + 0.1) * G * 1.3), np.zeros((w.n, 3)), 1500)
    assert np.all(w.payload_pos[:, 2] > 0.2)  # every team lifted its own payload


def test_parallel_kernels_run_on_tbb_when_installed():
    """The tbb wheel's library is not on the loader's path; core.physics._threads loads it so
    numba's TBB layer is the one that runs (OpenMP's sleeping threads cost ~40% here)."""
    if not Path(sys.prefix, "lib", "libtbb.so.12").exists():
        pytest.skip("tbb is not installed (it is a Linux x86-64 dependency)")
    code = (
        "import numpy as np, numba\n"
        "from groundstation.core.physics.world import World\n"
        "from groundstation.core.vehicle import paper_team\n"
        "w = World(paper_team(3).tiled(2), parallel=True)\n"
        "w.step(np.zeros(6), np.zeros((6, 3)), 2)\n"
        "print(numba.threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "tbb"
