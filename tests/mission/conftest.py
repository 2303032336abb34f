"""Shared mission documents for the mission tests."""

from __future__ import annotations

import copy

import pytest

BASE: dict = {
    "version": 1,
    "name": "test",
    "team": {
        "leader": 1,
        "drones": [{"id": 1}, {"id": 2, "mass": 0.85}, {"id": 3}],
        "formation": {2: [1.0, 0.6, 0.0], 3: [1.0, -0.6, 0.0]},
        "start": [-0.75, 0.0],
    },
    "plan": [
        {"type": "takeoff", "altitude": 1.8},
        {"type": "hold", "duration": 4},
        {"type": "goto", "target": [-0.75, 2.0, 1.8]},
        {"type": "formation", "gammas": {2: [1.65, 0.95, 0.0]}, "with_next": True},
        {"type": "goto", "target": [-0.75, -1.0, 1.8], "duration": 12},
        {"type": "formation", "gammas": {2: [1.0, 0.6, 0.0]}, "blend": 3},
        {"type": "hold", "duration": 4},
        {"type": "land"},
    ],
}


@pytest.fixture
def doc() -> dict:
    return copy.deepcopy(BASE)
