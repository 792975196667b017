"""Ball physics: drag constants, RK4 against closed forms, aiming, bounces."""

import math

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.sim import physics
from eva_ros.sim.geometry import Camera, quaternion_from_matrix, rotation_rpy

NO_DRAG = physics.Ball(drag_coefficient=0.0, buoyancy=False)
FAR = physics.Barrier(x=-100.0)  # out of the way


def test_drag_constant_and_terminal_speed():
    ball = physics.Ball()
    # k = rho Cd pi r^2 / (2 m) = 1.2 * 0.47 * pi * 0.075^2 / 0.13 ~ 0.0767 1/m.
    assert ball.drag_k == pytest.approx(1.2 * 0.47 * math.pi * 0.075**2 / 0.13)
    assert ball.drag_k == pytest.approx(0.077, abs=0.001)
    assert math.sqrt(physics.G / ball.drag_k) == pytest.approx(11.3, abs=0.1)
    # At 7.7 m/s, drag decelerates ~4.6 m/s^2; buoyancy ~0.3 m/s^2.
    assert ball.drag_k * 7.7**2 == pytest.approx(4.6, abs=0.1)
    assert physics.G - ball.gravity == pytest.approx(0.32, abs=0.02)


def test_rk4_matches_the_drag_free_parabola():
    p0, v0 = np.array([2.0, 0.3, 0.5]), np.array([-4.0, -0.5, 3.0])
    p, v = physics.integrate(p0, v0, 0.731, NO_DRAG)
    t = 0.731
    assert p == pytest.approx(p0 + v0 * t + np.array([0, 0, -physics.G / 2]) * t * t, abs=1e-12)
    assert v == pytest.approx(v0 + np.array([0, 0, -physics.G]) * t, abs=1e-12)


def test_rk4_matches_the_vertical_drag_closed_form():
    # Falling from rest with quadratic drag: v(t) = vt tanh(g t / vt), vt = sqrt(g / k).
    ball = physics.Ball(buoyancy=False)
    vt = math.sqrt(physics.G / ball.drag_k)
    _, v = physics.integrate(np.zeros(3), np.zeros(3), 1.5, ball)
    assert -v[2] == pytest.approx(vt * math.tanh(physics.G * 1.5 / vt), rel=1e-9)


def test_aim_reaches_the_target_with_drag():
    ball = physics.Ball(drag_coefficient=0.55)
    target = np.array([0.375, 0.2, -0.1])
    p0 = np.array([2.4, -0.3, 0.6])
    v0 = physics.aim(p0, target, 0.5, ball)
    p, _ = physics.integrate(p0, v0, 0.5, ball)
    assert p == pytest.approx(target, abs=1e-7)
    # Drag makes it throw harder than in vacuum.
    v_free = (target - p0) / 0.5 + np.array([0, 0, ball.gravity * 0.25])
    assert np.linalg.norm(v0) > np.linalg.norm(v_free)


def test_barrier_bounce():
    bar = physics.Barrier(restitution=0.5, friction=0.8)
    ball = physics.Ball()
    traj = physics.fly([1.0, 0.0, 0.0], [-3.0, 0.5, 0.0], 0.0, 0.6, ball, bar, floor_z=-5.0)
    dup = np.flatnonzero(np.diff(traj.t) == 0)
    assert dup.size == 1
    i = dup[0]
    assert traj.p[i, 0] == pytest.approx(bar.x + ball.radius, abs=1e-9)
    assert traj.v[i + 1, 0] == pytest.approx(-0.5 * traj.v[i, 0])
    assert traj.v[i + 1, 1] == pytest.approx(0.8 * traj.v[i, 1])
    # Never through the barrier; Hermite sampling keeps the jump.
    pos, vel = traj.sample(np.linspace(0, 0.6, 2001))
    assert pos[:, 0].min() >= bar.x + ball.radius - 1e-6
    assert vel[-1, 0] > 0


def test_floor_bounce_and_beside_the_barrier():
    ball = physics.Ball()
    traj = physics.fly([1.0, 2.0, 0.0], [-2.0, 0.0, 0.0], 0.0, 1.0, ball, physics.Barrier(), -0.5)
    assert traj.p[:, 2].min() >= -0.5 + ball.radius - 1e-9  # bounced off the floor
    assert traj.p[:, 0].min() < 0.3  # passed beside the barrier


def test_no_barrier_flies_through_the_drone_plane():
    # A drone in the field: nothing stops the ball before the floor (the drone is no
    # obstacle either), the same path as the drag flight without contacts.
    ball = physics.Ball()
    traj = physics.fly([1.0, 0.0, 0.0], [-3.0, 0.5, 0.0], 0.0, 0.6, ball, None, floor_z=-5.0)
    assert not np.any(np.diff(traj.t) == 0)
    p, v = physics.integrate([1.0, 0.0, 0.0], [-3.0, 0.5, 0.0], 0.6, ball)
    np.testing.assert_allclose(traj.p[-1], p, atol=1e-12)
    assert traj.p[-1, 0] < 0 and v[0] < 0


def test_hand_motion_joins_the_flight():
    v0 = np.array([-3.0, 0.2, 2.0])
    hand = physics.hand_motion([2.0, 0.0, 0.0], v0, t_hold=0.1, t_wind=0.2)
    assert hand.t[-1] == pytest.approx(0.3)
    assert hand.p[-1] == pytest.approx([2.0, 0.0, 0.0])
    assert hand.v[-1] == pytest.approx(v0)
    assert hand.v[0] == pytest.approx(np.zeros(3))
    flight = physics.fly([2.0, 0.0, 0.0], v0, 0.3, 0.2, physics.Ball(), FAR, -5.0)
    traj = physics.join(hand, flight)
    p, v = traj.sample([0.05, 0.3, 0.35])
    assert p[0] == pytest.approx(hand.p[0])
    assert v[1] == pytest.approx(v0)


def test_physics_errors():
    ball = physics.Ball()
    with pytest.raises(ConfigError, match=r'integration step 0.002 s is outside \(0, 1 ms\]'):
        physics.fly(np.zeros(3), np.zeros(3), 0, 1, ball, FAR, -1, h=0.002)
    with pytest.raises(ConfigError, match='flight duration 0 s is not positive'):
        physics.fly(np.zeros(3), np.zeros(3), 0, 0, ball, FAR, -1)
    with pytest.raises(ConfigError, match='flight time -1.0 s is not positive'):
        physics.aim(np.zeros(3), np.ones(3), -1.0, ball)
    with pytest.raises(ConfigError, match='cannot aim a throw'):
        physics.aim(np.zeros(3), [1e6, 0, 0], 1e-3, ball)


def test_camera_frames():
    cam = Camera.from_fov('c', 'c', 320, 320, 70.0, (0.06, 0.0, 0.0), (0.0, 0.0, 0.0))
    # f = 160 / tan(35 deg); the optical axis is base_link +x, image right is -y, down -z.
    assert cam.fx == pytest.approx(160 / math.tan(math.radians(35)))
    p = cam.to_optical(np.array([[1.06, 0.0, 0.0], [1.06, -0.1, -0.2]]))
    assert p == pytest.approx(np.array([[0, 0, 1.0], [0.1, 0.2, 1.0]]))
    assert cam.project(p)[0] == pytest.approx([159.5, 159.5])
    assert cam.rays()[160, 160] @ [0, 0, 1] > 0.99
    r = rotation_rpy(0.1, -0.2, 0.3)
    q = quaternion_from_matrix(r)
    x, y, z, w = q
    assert w * w + x * x + y * y + z * z == pytest.approx(1)
    # Rotating about z by yaw: quaternion (0, 0, sin(y/2), cos(y/2)).
    assert quaternion_from_matrix(rotation_rpy(0, 0, 0.3)) == pytest.approx(
        (0, 0, math.sin(0.15), math.cos(0.15))
    )
