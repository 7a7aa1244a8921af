import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridgelang.policies.scripted import motion as m

angles = st.floats(-3.1, 3.1)


@settings(max_examples=200, deadline=None)
@given(angles, angles, angles)
def test_axis_angle_inverts_rotations(a, b, c):
    r = m.rot_z(a) @ m.rot_x(b) @ m.rot_y(c)
    vec = m.axis_angle(r)
    angle = np.linalg.norm(vec)
    assert angle <= np.pi + 1e-9
    if angle > 1e-6:
        k = vec / angle
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rebuilt = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
        assert np.allclose(rebuilt, r, atol=1e-5)


@settings(max_examples=200, deadline=None)
@given(st.floats(-20, 20))
def test_grasp_yaw_is_an_equivalent_near_the_start_pose(target):
    yaw = m.grasp_yaw(target)
    assert -np.pi / 2 - 1e-9 <= yaw <= np.pi / 2 + 1e-9
    assert np.isclose(np.sin(2 * (yaw - target)), 0, atol=1e-6)  # same grasp up to a half turn


def test_down_closes_the_fingers_along_world_y():
    assert np.allclose(m.down(0)[:, 0], [0, 1, 0]) and np.allclose(m.down(0)[:, 2], [0, 0, -1])
    assert np.allclose(m.down(np.pi / 2)[:, 0], [-1, 0, 0])


class Still:
    def __init__(self, pos):
        self.p = np.array(pos, float)

    def eef_pos(self):
        return self.p

    def eef_rotation(self):
        return m.DOWN


def test_actions_are_clipped_to_the_controller_range():
    a = m.action(Still([0, 0, 1]), [1, -1, 0], m.DOWN, m.CLOSE)
    assert a.shape == (7,) and np.all(np.abs(a) <= 1) and a[0] == 1 and a[1] == -1 and a[6] == 1
    assert np.allclose(a[3:6], 0)


def test_move_stops_when_within_tolerance():
    gen = m.move(Still([0, 0, 1]), [0, 0, 1.005], m.DOWN, m.OPEN, tol=0.01)
    with pytest.raises(StopIteration) as done:
        next(gen)
    assert done.value.value is True
