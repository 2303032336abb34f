"""Signed distances against hand-computed values."""

import numpy as np
import pytest

from groundstation.core.geometry import (
    Box,
    Environment,
    clearances,
    cylinder_box_distance,
    cylinder_cylinder_distance,
    point_box_distance,
    segment_box_distance,
    segment_intersects_box,
)

LO = np.array([0.0, 0.0, 0.0])
HI = np.array([1.0, 2.0, 0.8])


def test_point_box_outside_inside_corner():
    p = np.array([[2.0, 1.0, 0.4], [0.5, 1.0, 0.4], [2.0, 3.0, 1.8], [0.5, 0.1, 0.4]])
    d = point_box_distance(p, LO, HI)
    np.testing.assert_allclose(d, [1.0, -0.4, np.sqrt(1 + 1 + 1), -0.1], atol=1e-12)


def test_segment_through_box_is_negative_and_past_box_exact():
    a = np.array([[-1.0, 1.0, 0.4], [-1.0, 1.0, 1.3], [-1.0, -1.0, 0.4]])
    b = np.array([[2.0, 1.0, 0.4], [2.0, 1.0, 1.1], [-1.0, 3.0, 0.4]])
    d = segment_box_distance(a, b, LO, HI)
    assert d[0] == pytest.approx(-0.4, abs=1e-9)  # deepest point: the box's centre line
    # nearest the box's top edge (x=1, z=0.8): perpendicular distance to the line in the x-z plane
    dx, dz = 3.0, -0.2
    gap = (1.3 + dz * 2.0 / 3.0) - 0.8  # the line's height over the edge
    assert d[1] == pytest.approx(abs(dx * gap) / np.hypot(dx, dz), abs=1e-9)
    assert d[2] == pytest.approx(1.0, abs=1e-9)
    assert list(segment_intersects_box(a, b, LO, HI)) == [True, False, False]


def test_segment_endpoint_minimum_and_broadcast_over_boxes():
    lo = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    hi = np.array([[1.0, 1.0, 1.0], [6.0, 1.0, 1.0]])
    a = np.array([[2.0, 0.5, 0.5]])
    b = np.array([[3.0, 0.5, 0.5]])
    d = segment_box_distance(a[:, None], b[:, None], lo[None], hi[None])
    np.testing.assert_allclose(d, [[1.0, 2.0]], atol=1e-9)


def test_cylinder_under_ceiling_and_near_box():
    # the paper: drones at 1.8 m under a 2 m ceiling; a 0.2 m sphere would touch, a disc is clear
    env = Environment(ceiling_z=2.0, boxes=(Box("wall", LO, HI),))
    c = clearances(env, [[0.5, -1.0, 1.8]], 0.2, 0.12, [[0.5, -1.0, 0.81]], 0.05)
    assert c.drone_ceiling[0] == pytest.approx(0.14)
    # drone: centre 1.0 m from the box face in y, 1.0 m above its top: corner gap
    assert c.drone_box[0, 0] == pytest.approx(np.hypot(1.0 - 0.2, 1.8 - 0.06 - 0.8))
    assert c.minima[("drone", "ceiling")] == pytest.approx(0.14)
    assert c.payload_floor[0] == pytest.approx(0.76)


def test_cylinder_penetration_and_tilt():
    d = cylinder_box_distance([0.5, 1.0, 0.85], 0.2, 0.12, LO, HI)  # sitting 1 cm into the top
    assert d == pytest.approx(-0.01)
    d = cylinder_box_distance([0.5, 1.0, 0.9], 0.2, 0.12, LO, HI, tilt=np.deg2rad(30))
    half = 0.06 * np.cos(np.deg2rad(30)) + 0.2 * np.sin(np.deg2rad(30))
    assert d == pytest.approx(0.9 - half - 0.8)


def test_cylinder_cylinder():
    d = cylinder_cylinder_distance([0, 0, 1], 0.2, 0.1, [[1.0, 0, 1], [0, 0, 1.5]], 0.2, 0.1)
    np.testing.assert_allclose(d, [0.6, 0.4])


def test_clearances_cable_hits_wall_and_names():
    env = Environment(boxes=(Box("wall", LO, HI), Box("post", [5, 5, 0], [5.1, 5.1, 3])))
    drones = np.array([[0.5, -0.5, 1.8], [0.5, 2.5, 1.8]])
    payload = np.array([[0.5, 1.0, 0.75]])  # hangs 5 cm into the wall's top
    c = clearances(env, drones, 0.2, 0.12, payload, 0.05, cables=payload[[0, 0]])
    assert c.box_names == ("wall", "post")
    assert c.cable_box[0, 0] < 0 and c.cable_box[1, 0] < 0
    assert c.payload_box[0, 0] == pytest.approx(-0.1)
    body, obs, v = c.worst()
    assert body in ("payload", "cable")
    assert obs == "wall" and v < 0
    assert c.drone_drone[0] == pytest.approx(3.0 - 0.4)
    assert list(c.nearest_drone) == [1, 0]
    # separate teams never meet
    c2 = clearances(env, drones, 0.2, 0.12, payload, 0.05, team=[0, 1])
    assert np.all(np.isinf(c2.drone_drone))


def test_box_validation():
    with pytest.raises(ValueError):
        Box("bad", [1, 0, 0], [0, 1, 1])
    with pytest.raises(ValueError):
        Environment(boxes=(Box("a", LO, HI), Box("a", LO, HI)))
