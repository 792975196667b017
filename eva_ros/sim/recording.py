"""One recording: a scenario turned into sensor data (events, RGB frames, Vicon poses).

Clocks: the simulation time ``tau`` (s) starts with the hand motion. The event sensor's
clock reads ``clock_start_us + floor(tau * 1e6)`` us; the host (ROS) clock reads
``host_start_ns + tau * 1e9`` ns. All sensors see the same instants; only their stamps
differ (see :mod:`eva_ros.sim.bagio`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eva_ros.sim import physics, scene
from eva_ros.sim.evsim import EventSimStats, EventSimulator
from eva_ros.sim.rgbsim import RgbFrame, render_frames
from eva_ros.sim.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class Contact:
    """The ball hitting the barrier: simulation time (s), ball centre (drone frame, m),
    normal speed before the bounce (m/s)."""

    t: float
    position: tuple[float, float, float]
    speed: float


@dataclasses.dataclass(frozen=True)
class Recording:
    """Sensor data of one scenario.

    - ``events``: EVENT_DTYPE, sensor time (us), sorted by (t, y, p, x);
    - ``frames``: RGB frames in time order;
    - ``vicon_t``: simulation times (s) of the Vicon samples; ``ball_world`` and
      ``drone_world``: positions (n, 3) in the world frame (m), with Vicon noise;
    - ``trajectory``: the true ball centre (drone frame), for overlays and tests.
    """

    scenario: Scenario
    events: np.ndarray
    frames: list[RgbFrame]
    vicon_t: np.ndarray
    ball_world: np.ndarray
    drone_world: np.ndarray
    trajectory: physics.Trajectory
    contact: Contact | None
    event_stats: EventSimStats

    def sensor_us(self, tau) -> np.ndarray:
        """Event-sensor time (us) of simulation times ``tau`` (s)."""
        es = self.scenario.event_sensor
        return es.clock_start_us + np.floor(np.asarray(tau) * 1e6 + 1e-6).astype(np.int64)

    def host_ns(self, tau) -> np.ndarray:
        """Host (ROS) time (ns) of simulation times ``tau`` (s)."""
        return self.scenario.host_start_ns + np.round(np.asarray(tau) * 1e9).astype(np.int64)


def ball_trajectory(scenario: Scenario) -> tuple[physics.Trajectory, Contact | None]:
    """The ball's full path (hand, flight, bounces) in the drone frame, and its barrier
    contact if any (None also for a recording without a barrier)."""
    th = scenario.throw
    hand = physics.hand_motion(th.release, th.launch_velocity, th.t_hold, th.t_wind)
    flight = physics.fly(
        th.release,
        th.launch_velocity,
        th.t_release,
        scenario.t_end - th.t_release + 0.01,
        scenario.ball,
        scenario.barrier,
        scenario.floor_z,
    )
    traj = physics.join(hand, flight)
    contact = None
    bar = scenario.barrier
    if bar is None:
        return traj, None
    for i in np.flatnonzero(np.diff(flight.t) == 0):
        p = flight.p[i]
        if abs(p[0] - (bar.x + scenario.ball.radius)) < 1e-6:
            contact = Contact(float(flight.t[i]), tuple(map(float, p)), float(-flight.v[i][0]))
            break
    return traj, contact


def vicon(scenario: Scenario, traj: physics.Trajectory):
    """Vicon samples: times (s) on the vicon_hz grid and noisy world positions (m)."""
    hz = scenario.config.vicon_hz
    k0 = int(np.ceil(scenario.t_start * hz - 1e-9))
    k1 = int(np.floor(scenario.t_end * hz + 1e-9))
    t = np.arange(k0, k1 + 1) / hz
    pos, _ = traj.sample(t)
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, 0xB1C]))
    drone = np.asarray(scenario.drone_position)
    ball_world = pos + drone + rng.normal(0, scenario.vicon_noise, pos.shape)
    drone_world = drone + rng.normal(0, scenario.vicon_noise, pos.shape)
    return t, ball_world, drone_world


def simulate(scenario: Scenario) -> Recording:
    """Render one recording (deterministic in the scenario, seed included)."""
    traj, contact = ball_trajectory(scenario)
    bg, vig = scene.background(scenario, scenario.event_camera, grey=True)
    contact_arg = None if contact is None else (contact.t, contact.speed)
    events, stats = EventSimulator(scenario, bg, vig).run(traj, contact_arg)
    frames = render_frames(scenario, traj, contact_arg) if scenario.config.rgb else []
    t, ball_world, drone_world = vicon(scenario, traj)
    return Recording(
        scenario=scenario,
        events=events,
        frames=frames,
        vicon_t=t,
        ball_world=ball_world,
        drone_world=drone_world,
        trajectory=traj,
        contact=contact,
        event_stats=stats,
    )
