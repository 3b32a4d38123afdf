"""SE(2) helpers: property tests that the conversions are exact inverses of each other."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lcvn_bench import geometry as g

finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)
angles = st.floats(-20, 20, allow_nan=False, allow_infinity=False)


@st.composite
def poses(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(2, 40))
    xy = draw(arrays(np.float64, (n, 2), elements=finite))
    yaw = draw(arrays(np.float64, (n,), elements=angles))
    return xy, yaw


@given(angles)
def test_wrap_range_and_equivalence(a: float) -> None:
    w = float(g.wrap(a))
    assert -math.pi <= w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@settings(max_examples=200)
@given(poses())
def test_agent_actions_and_integration_are_inverses(p: tuple[np.ndarray, np.ndarray]) -> None:
    xy, yaw = p
    actions = g.agent_actions(xy, yaw)
    xy2, yaw2 = g.integrate_actions(actions, xy[0], float(yaw[0]))
    np.testing.assert_allclose(xy2, xy, atol=1e-9)
    np.testing.assert_allclose(np.cos(yaw2 - yaw), 1.0, atol=1e-12)


@settings(max_examples=200)
@given(poses())
def test_world_deltas_and_integration_are_inverses(p: tuple[np.ndarray, np.ndarray]) -> None:
    xy, yaw = p
    d = g.world_deltas(xy, yaw)
    assert d.shape == (len(xy) - 1, 3)
    assert np.all(np.abs(d[:, 2]) <= math.pi)
    xy2, yaw2 = g.integrate_world_deltas(d, xy[0], float(yaw[0]))
    np.testing.assert_allclose(xy2, xy, atol=1e-9)
    np.testing.assert_allclose(np.cos(yaw2 - yaw), 1.0, atol=1e-12)


@settings(max_examples=100)
@given(poses())
def test_start_frame_is_invariant_to_a_rigid_motion(p: tuple[np.ndarray, np.ndarray]) -> None:
    xy, yaw = p
    rel, rel_yaw = g.to_start_frame(xy, yaw)
    np.testing.assert_allclose(rel[0], 0.0, atol=1e-12)
    assert rel_yaw[0] == 0.0
    moved_xy = g.rotate(xy, 0.7) + np.array([3.0, -2.0])
    rel2, rel_yaw2 = g.to_start_frame(moved_xy, yaw + 0.7)
    np.testing.assert_allclose(rel2, rel, atol=1e-8)
    np.testing.assert_allclose(np.cos(rel_yaw2 - rel_yaw), 1.0, atol=1e-12)
    # Agent-frame actions do not depend on where the trajectory is in the world.
    np.testing.assert_allclose(g.agent_actions(moved_xy, yaw + 0.7), g.agent_actions(xy, yaw), atol=1e-8)


def test_integrate_moves_then_turns() -> None:
    # One metre forward then a left quarter turn, then one metre forward: ends at (1, 1) facing +y.
    xy, yaw = g.integrate_actions([[1.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(xy, [[0, 0], [1, 0], [1, 1]], atol=1e-12)
    np.testing.assert_allclose(yaw, [0, math.pi / 2, math.pi / 2], atol=1e-12)


def test_yaw_from_quaternion_matches_axis_angle() -> None:
    for a in np.linspace(-3.1, 3.1, 13):
        q = (0.0, 0.0, math.sin(a / 2), math.cos(a / 2))
        assert math.isclose(float(g.yaw_from_quaternion(*q)), a, abs_tol=1e-12)


def test_forward_progress_sign_and_path_length() -> None:
    xy = np.array([[0, 0], [1, 0], [0.5, 0]], dtype=float)
    yaw = np.zeros(3)
    np.testing.assert_allclose(g.forward_progress(xy, yaw), [1.0, -0.5])
    assert g.path_length(xy) == 1.5
    assert g.path_length(xy[:1]) == 0.0


def test_headings_of_minus_180_degrees_are_written_as_pi() -> None:
    """(-pi, pi]: atan2 gives -pi itself for a heading of -180 degrees (y = -0.0, or a y too small to
    move -pi), which the interval excludes."""
    import math

    from lcvn_bench.geometry import wrap, yaw_from_quaternion

    # the quaternion of a -180 degree heading: z = sin(-pi/2) = -1, w = cos(-pi/2) = 6e-17
    assert float(np.arctan2(2 * math.cos(-math.pi / 2) * -1.0, -1.0)) == -math.pi  # the raw atan2
    assert float(yaw_from_quaternion(0.0, 0.0, -1.0, math.cos(-math.pi / 2))) == math.pi
    assert float(wrap(-math.pi)) == math.pi
    out = wrap(np.array([-math.pi, -3 * math.pi, math.pi, 0.0, -0.5]))
    assert np.all((out > -math.pi) & (out <= math.pi))
    assert out[-1] == -0.5 and out[-2] == 0.0
