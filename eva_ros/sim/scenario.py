"""Per-recording parameters: everything random about a recording, drawn from its seed.

A :class:`Scenario` is a frozen dataclass of plain values (JSON-serialisable with
:func:`to_json`, restored with :func:`from_json`): the seed, the generation config and
every randomised quantity (throw, drag coefficient, room, lighting, ball look, sensor
thresholds and noise rates, camera mounting jitter, barrier reflections and vibration,
clock offsets). :func:`eva_ros.sim.recording.simulate` turns one into sensor data; the
pixel-level randomness (per-pixel thresholds, noise events, image noise) is drawn there
from the same seed, so a scenario regenerates its recording exactly.

Two set-ups (``SimConfig.barrier``): by default **no barrier**, a drone in the field,
labelled by the output contract's rule (``LabelConfig(rule='plane')``: where the free
flight crosses the drone's plane x = 0); with ``barrier=True`` the ABCD set-up, a
plexiglass sheet in front of the drone (transmission, reflections, vibration), labelled by
the paper's rule (``rule='barrier'``: the closest approach, cut at the sheet).

Throw sampling (documented ranges, ABCD's in brackets):

- aim point (y, z) on the drone's plane (drone frame, m): ``inside`` uniform in the
  central 0.6 x 0.6 m square; ``outside`` uniform in the rest of the +-0.7 m square (the
  one the barrier covers); ``miss`` beside (|y| 0.95-1.6 m) or above (z 0.95-1.4 m) it
  (with a barrier: never touching the sheet). Without a barrier every throw is aimed at
  x = 0; with one, hits are aimed at the point where the ball touches the barrier
  (x = barrier.x + ball radius = 0.375 m), misses at x = 0. The category is then checked
  on the throw's *label* (:mod:`eva_ros.learn.labels`, the set-up's rule; without a
  barrier: ``inside`` the square, ``outside`` it but within :data:`NEAR_HALF`, else
  ``miss``; with one: the closest approach, which for a steep throw lies above where it
  hits, and ``outside`` / ``miss`` by whether it touches the sheet): throws whose label
  falls in another category are redrawn, so the shares hold for the labels.
- flight length (horizontal distance release -> collision point) 0.50-2.47 m [0.50-2.47];
- elevation (apex height above the higher of release and collision point) log-uniform
  0.02-2.01 m [0.02-2.01];
- speed (mean horizontal speed, flight length / flight time) kept in 0.33-7.74 m/s
  [0.33-7.74] by rejection;
- release point in front of the drone: y uniform in +-0.6 m, 0.4-2.1 m above the floor;
- the flight time is the drag-free one for that apex; the launch velocity is then solved
  with drag (:func:`eva_ros.sim.physics.aim`).
"""

from __future__ import annotations

import colorsys
import dataclasses
import json
import math
import types
import typing

import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.learn.labels import LabelConfig, find_collision
from eva_ros.sim import physics
from eva_ros.sim.geometry import Camera

SCENARIO_VERSION = 1
CATEGORIES = ('inside', 'outside', 'miss')

SPEED_RANGE = (0.33, 7.74)
LENGTH_RANGE = (0.50, 2.47)
ELEVATION_RANGE = (0.02, 2.01)
CENTRAL_HALF = 0.30
"""Half side (m) of the central square of the drone plane."""
NEAR_HALF = 0.75
"""Without a barrier: half side (m) of the square on the drone's plane whose crossings
are ``outside`` (beyond it: ``miss``); the barrier's extent, so that a category means the
same with and without it."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Generation options (not random): the same for all recordings of a run."""

    inside_share: float = 0.5
    """Share of throws whose collision point is inside the central square."""
    miss_share: float = 0.1
    """Share of throws that miss the drone and the barrier entirely (taken from the
    outside half)."""
    max_duration: float | None = None
    """Trim recordings to their last ``max_duration`` s (None: from the hand's start)."""
    post_collision: float = 0.15
    """Seconds recorded after the collision."""
    rgb_encoding: str = 'rgb8'
    """'rgb8' (processed: white balance, gamma) or 'bayer_rggb8' (raw, linear)."""
    image_transport: str = 'raw'
    """How the RGB frames are recorded: 'raw' (sensor_msgs/Image on ``/camera/image_raw``)
    or 'compressed' (image_transport's compressed transport: sensor_msgs/CompressedImage,
    JPEG of the rgb8 frame at quality 90 (``eva_ros.sim.bagio.JPEG_QUALITY``), on
    ``/camera/image_raw/compressed``; about 40 KB a frame where a raw rgb8 one is 0.9 MB)."""
    rgb: bool = True
    """Render the RGB camera (False: events and poses only, for fast tests)."""
    event_hfov_deg: float = 70.0
    """Event camera field of view (square sensor: horizontal = vertical)."""
    rgb_hfov_deg: float = 62.2
    """IMX219 with the Raspberry Pi v2 lens (62.2 x 48.8 deg)."""
    vicon_hz: float = 200.0
    packet_us: int = 1000
    """Events per EventPacket: one packet per ``packet_us`` of sensor time."""
    rooms: int = 0
    """0: every recording in a room of its own; N: the recordings share N rooms (the
    room, its lights, the drone's place in it and the ball drawn from the room's seed,
    recording i in room i mod N), like a dataset recorded in a few labs."""
    barrier: bool = False
    """False: no barrier (a drone in the field), labels by rule 'plane'; True: the ABCD
    set-up's plexiglass barrier in front of the drone, labels by rule 'barrier'."""

    @property
    def label_rule(self) -> str:
        """The :class:`LabelConfig` rule of the recordings' labels (module doc)."""
        return 'barrier' if self.barrier else 'plane'

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        if not 0 <= self.inside_share <= 1:
            raise ConfigError(f'inside_share {self.inside_share} is outside [0, 1]')
        if not 0 <= self.miss_share <= 1 - self.inside_share:
            raise ConfigError(
                f'miss_share {self.miss_share} is outside [0, 1 - inside_share '
                f'= {1 - self.inside_share:g}]'
            )
        if not 0 <= self.post_collision <= 1:
            raise ConfigError(f'post_collision {self.post_collision} s is outside [0, 1] s')
        if self.max_duration is not None and self.max_duration <= self.post_collision:
            raise ConfigError(
                f'max_duration {self.max_duration} s must exceed post_collision '
                f'{self.post_collision} s'
            )
        if self.rgb_encoding not in ('rgb8', 'bayer_rggb8'):
            raise ConfigError(f'unknown rgb encoding {self.rgb_encoding!r}')
        if self.image_transport not in ('raw', 'compressed'):
            raise ConfigError(f"unknown image transport {self.image_transport!r}; expected 'raw' "
                              "or 'compressed'")
        if self.image_transport == 'compressed' and self.rgb_encoding != 'rgb8':
            raise ConfigError(f'image transport compressed needs rgb encoding rgb8, not '
                              f'{self.rgb_encoding!r} (JPEG holds a colour frame, not a '
                              'Bayer mosaic)')
        if self.packet_us <= 0:
            raise ConfigError(f'packet_us {self.packet_us} is not positive')
        if self.rooms < 0:
            raise ConfigError(f'rooms {self.rooms} is negative')


@dataclasses.dataclass(frozen=True)
class Throw:
    """A throw in the drone frame (m, s, m/s); times from the start of the hand motion."""

    category: str
    release: tuple[float, float, float]
    target: tuple[float, float, float]
    launch_velocity: tuple[float, float, float]
    flight_time: float
    t_hold: float
    """The ball rests in the hand this long before the wind-up."""
    t_wind: float
    """Uniform acceleration from rest to the launch velocity."""
    flight_length: float
    elevation: float
    speed: float
    """Mean horizontal speed (m/s) = flight_length / flight_time."""

    @property
    def t_release(self) -> float:
        return self.t_hold + self.t_wind

    @property
    def t_collision(self) -> float:
        """Aimed time of the collision (s)."""
        return self.t_release + self.flight_time


@dataclasses.dataclass(frozen=True)
class Light:
    """A lamp near the ceiling: world position (m) and power (radiance units m^2)."""

    position: tuple[float, float, float]
    power: float


@dataclasses.dataclass(frozen=True)
class Room:
    """The room around the drone, world frame (m); the drone looks at the front wall."""

    front: float
    """x of the wall behind the thrower."""
    back: float
    left: float
    right: float
    height: float
    ambient: float
    lights: tuple[Light, ...]
    tint: tuple[float, float, float]
    """Colour of the light (RGB gains)."""
    texture_seed: int
    wall_rgb: tuple[float, float, float]
    floor_rgb: tuple[float, float, float]
    ceiling_rgb: tuple[float, float, float]
    tile: float
    """Floor tile size (m)."""
    texture_contrast: float


@dataclasses.dataclass(frozen=True)
class BallLook:
    albedo_rgb: tuple[float, float, float]
    emissive_ir: float
    """Extra brightness in the event camera (the real ball carries IR LEDs)."""


@dataclasses.dataclass(frozen=True)
class Reflection:
    """A faint reflection on the barrier: a soft box in image pixels (additive)."""

    cx: float
    cy: float
    half_w: float
    half_h: float
    softness: float
    amplitude: float


@dataclasses.dataclass(frozen=True)
class Vibration:
    """Barrier vibration as a shift of its reflections (px of the event camera)."""

    freq: float
    amplitude: float
    phase: float
    direction: float
    """Angle (rad) of the shift in the image."""
    ring_freq: float
    ring_gain: float
    """Ringing amplitude (px) per m/s of normal impact speed."""
    ring_decay: float


@dataclasses.dataclass(frozen=True)
class EventSensor:
    """GenX320-like pixel model (log intensity, thresholds in log units)."""

    blur_px: float
    """Width (px) over which the optics spread an edge."""
    threshold_on: float
    threshold_off: float
    threshold_sigma: float
    """Pixel-to-pixel mismatch of the thresholds."""
    threshold_noise: float
    """Event-to-event noise of a pixel's threshold."""
    refractory_us: float
    cutoff_hz: float
    """Photoreceptor bandwidth at full-scale intensity (lower for darker pixels)."""
    leak_rate_hz: float
    shot_rate_hz: float
    shot_on_fraction: float
    hot_pixels: int
    hot_rate_hz: float
    log_eps: float
    clock_start_us: int
    """Sensor time (us) at simulation time 0."""
    packet_latency_us: float
    packet_jitter_us: float


@dataclasses.dataclass(frozen=True)
class RgbSensor:
    """IMX219-like camera: 50 fps, auto exposure, shot and read noise."""

    fps: float
    blur_px: float
    phase: float
    """Start of the first exposure after simulation time 0 (s)."""
    target_level: float
    max_exposure: float
    full_well: float
    read_noise: float
    stamp_jitter: float
    """Standard deviation of the header stamp jitter (s)."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything about one recording (units: m, s, rad, px; frames: docs/simulator.md)."""

    version: int
    seed: int
    config: SimConfig
    drone_position: tuple[float, float, float]
    """base_link origin in world (m); the drone is yaw-aligned with world."""
    ball: physics.Ball
    barrier: physics.Barrier | None
    """None: no barrier (``config.barrier`` False)."""
    throw: Throw
    t_start: float
    t_end: float
    room: Room
    ball_look: BallLook
    event_camera: Camera
    rgb_camera: Camera
    event_sensor: EventSensor
    rgb_sensor: RgbSensor
    transmission: float
    """Light kept through the plexiglass (1 without a barrier)."""
    reflections_event: tuple[Reflection, ...]
    reflections_rgb: tuple[Reflection, ...]
    vibration: Vibration | None
    """None without a barrier (as its reflections are empty)."""
    vicon_noise: float
    """Standard deviation of the Vicon position noise (m)."""
    host_start_ns: int
    """ROS (host) time at simulation time 0 (ns)."""

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    @property
    def floor_z(self) -> float:
        """Floor height in the drone frame (m)."""
        return -self.drone_position[2]


def recording_seed(seed: int, index: int) -> int:
    """Seed of recording ``index`` of a run with master seed ``seed`` (a 63-bit int)."""
    state = np.random.SeedSequence([int(seed), int(index)]).generate_state(2, np.uint32)
    return int(state[0]) << 31 ^ int(state[1])


def categories(n: int, seed: int, config: SimConfig) -> list[str]:
    """Stratified categories of n recordings: exact shares, shuffled by ``seed``."""
    n_in = round(n * config.inside_share)
    n_miss = round(n * config.miss_share)
    cats = ['inside'] * n_in + ['miss'] * n_miss + ['outside'] * (n - n_in - n_miss)
    order = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCA7])).permutation(n)
    return [cats[i] for i in order]


def _loguniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _vec(a) -> tuple[float, float, float]:
    return tuple(float(c) for c in a)


def _target(rng, category: str, barrier: physics.Barrier | None, ball: physics.Ball):
    # hits: where the ball touches the barrier, or on the drone's plane without one
    hit_x = 0.0 if barrier is None else barrier.x + ball.radius
    if category == 'inside':
        y, z = rng.uniform(-CENTRAL_HALF, CENTRAL_HALF, 2)
        return np.array([hit_x, y, z])
    if category == 'outside':
        sheet = barrier or physics.Barrier()  # the same square with or without it
        lim = min(sheet.half_width, sheet.half_height) - 0.05
        while True:
            y, z = rng.uniform(-lim, lim, 2)
            if max(abs(y), abs(z)) > CENTRAL_HALF:
                return np.array([hit_x, y, z])
    side = rng.choice(3, p=[0.4, 0.4, 0.2])
    if side == 2:
        return np.array([0.0, rng.uniform(-1.0, 1.0), rng.uniform(0.95, 1.4)])
    y = rng.uniform(0.95, 1.6) * (1 if side == 0 else -1)
    return np.array([0.0, y, rng.uniform(-0.5, 0.8)])


def _label_category(release, v0, flight_time, ball, barrier, floor_z) -> str:
    """Category of a throw by its label (:mod:`eva_ros.learn.labels`; rule 'plane' without
    a barrier, 'barrier' with one), computed as from Vicon samples of the noise-free
    flight (drone frame, the floor at ``floor_z``)."""
    duration = flight_time + 0.15
    traj = physics.fly(release, v0, 0.0, duration, ball, barrier, floor_z)
    t = np.arange(0.0, duration, 1 / 200)
    pos, _ = traj.sample(t)
    if barrier is None:
        col = find_collision(t, pos, np.zeros(3), config=LabelConfig(rule='plane', floor_z=floor_z))
        if col.inside:
            return 'inside'
        near = max(abs(col.point[1]), abs(col.point[2])) <= NEAR_HALF
        return 'outside' if col.case == 'crossing' and near else 'miss'
    col = find_collision(t, pos, np.zeros(3),
                         config=LabelConfig(rule='barrier', barrier_x=barrier.x))  # fmt: skip
    if col.inside:
        return 'inside'
    touch = np.abs(traj.p[:, 0] - (barrier.x + ball.radius)) < 1e-6
    hit = bool(np.any(np.diff(traj.t) == 0) and np.any(touch))
    return 'outside' if hit else 'miss'


def _throw(rng, category, ball, barrier, drone_z, ceiling) -> Throw:
    g = ball.gravity
    floor_z = -drone_z
    for _ in range(1000):
        target = _target(rng, category, barrier, ball)
        length = rng.uniform(*LENGTH_RANGE)
        # The thrower stands in front of the drone; a throw aimed wide crosses the view.
        y_rel = rng.uniform(-0.6, 0.6)
        dy = y_rel - target[1]
        if abs(dy) > 0.8 * length:
            continue
        z_rel = rng.uniform(0.4, 2.1) + floor_z
        rise = _loguniform(rng, *ELEVATION_RANGE)
        if max(z_rel, target[2]) + rise > ceiling - drone_z - 0.3:
            continue
        flight_time = physics.ballistic_flight_time(z_rel, target[2], rise, g)
        speed = length / flight_time
        if not SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]:
            continue
        release = np.array([target[0] + math.sqrt(length**2 - dy**2), y_rel, z_rel])
        try:
            v0 = physics.aim(release, target, flight_time, ball)
        except ConfigError:
            continue
        if np.linalg.norm(v0) > 12.0:
            continue
        # The flight must reach its target untouched (misses must clear a barrier).
        traj = physics.fly(release, v0, 0.0, flight_time * 0.999, ball, barrier, floor_z)
        if np.any(np.diff(traj.t) == 0):
            continue
        if _label_category(release, v0, flight_time, ball, barrier, floor_z) != category:
            continue
        t_wind = rng.uniform(0.12, 0.25)
        if v0[2] > 0:  # the hand starts low for an upward throw; keep it above the floor
            t_wind = min(t_wind, 2 * (z_rel - floor_z - 0.15) / v0[2])
        if t_wind < 0.05:
            continue
        return Throw(
            category=category,
            release=_vec(release),
            target=_vec(target),
            launch_velocity=_vec(v0),
            flight_time=float(flight_time),
            t_hold=float(rng.uniform(0.05, 0.2)),
            t_wind=float(t_wind),
            flight_length=float(length),
            elevation=float(rise),
            speed=float(speed),
        )
    raise ConfigError(f'no feasible {category!r} throw found')  # pragma: no cover


def _reflections(rng, width, height, scale) -> tuple[Reflection, ...]:
    out = []
    for _ in range(int(rng.integers(1, 5))):
        out.append(
            Reflection(
                cx=float(rng.uniform(0, width)),
                cy=float(rng.uniform(0, height)),
                half_w=float(rng.uniform(5, 40) * scale),
                half_h=float(rng.uniform(5, 40) * scale),
                softness=float(rng.uniform(1, 4) * scale),
                amplitude=float(rng.uniform(0.01, 0.06)),
            )
        )
    return tuple(out)


def _colour(rng, s_range, v_range):
    return _vec(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*s_range), rng.uniform(*v_range)))


def room_seed(seed: int, room: int) -> int:
    """The seed of room ``room`` of a run with master seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), 0x500, int(room)]).generate_state(1)[0])


def sample_scenario(
    seed: int, category: str = 'inside', config: SimConfig | None = None,
    room: int | None = None,
) -> Scenario:
    """Draw one recording's parameters from ``seed`` (deterministic); with ``room`` (a
    :func:`room_seed`), the room, its lights, the drone's place and the ball's look come
    from that seed instead, the same for every recording given it.

    Raises ConfigError for an unknown category or an invalid config.
    """
    config = config or SimConfig()
    config.validate()
    if category not in CATEGORIES:
        raise ConfigError(f'unknown throw category {category!r}; expected one of {CATEGORIES}')
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE]))
    # r: what belongs to the room (the recording's own stream when rooms are not shared)
    r = rng if room is None else np.random.default_rng(np.random.SeedSequence([room, 0x200]))

    drone = np.array([r.uniform(-0.5, 0.5), r.uniform(-0.5, 0.5), r.uniform(1.0, 1.4)])
    ball = physics.Ball(drag_coefficient=float(rng.uniform(0.40, 0.55)))
    barrier: physics.Barrier | None = physics.Barrier(
        restitution=float(rng.uniform(0.3, 0.6)), friction=float(rng.uniform(0.6, 0.9))
    )
    # Drawn either way (here and the plexiglass below): --barrier scenarios keep the
    # draws, and so the bytes, they had before the option.
    if not config.barrier:
        barrier = None
    ceiling = max(r.uniform(2.6, 3.5), drone[2] + 1.8)
    throw = _throw(rng, category, ball, barrier, drone[2], ceiling)
    t_end = throw.t_collision + config.post_collision
    t_start = 0.0 if config.max_duration is None else max(0.0, t_end - config.max_duration)

    front = drone[0] + r.uniform(4.0, 7.0)
    left = drone[1] + r.uniform(2.0, 4.0)
    right = drone[1] - r.uniform(2.0, 4.0)
    lights = tuple(
        Light(
            position=(
                float(r.uniform(drone[0] - 1.0, front - 0.5)),
                float(r.uniform(right + 0.5, left - 0.5)),
                float(ceiling - 0.05),
            ),
            power=float(r.uniform(2.0, 7.0)),
        )
        for _ in range(int(r.integers(1, 4)))
    )
    room = Room(
        front=float(front),
        back=float(drone[0] - r.uniform(1.5, 3.0)),
        left=float(left),
        right=float(right),
        height=float(ceiling),
        ambient=float(r.uniform(0.1, 0.5)),
        lights=lights,
        tint=(float(r.uniform(0.9, 1.1)), 1.0, float(r.uniform(0.8, 1.15))),
        texture_seed=int(r.integers(0, 2**31)),
        wall_rgb=_colour(r, (0.0, 0.4), (0.3, 0.8)),
        floor_rgb=_colour(r, (0.1, 0.6), (0.15, 0.5)),
        ceiling_rgb=_colour(r, (0.0, 0.1), (0.6, 0.9)),
        tile=float(r.uniform(0.25, 0.6)),
        texture_contrast=float(r.uniform(0.2, 0.6)),
    )
    # one lab, one ball (the paper's set used a single foam ball): a shared room has its
    # ball too, else a per-recording ball colour would name the recording to the RGB branch
    ball_look = BallLook(
        albedo_rgb=_colour(r, (0.2, 0.9), (0.6, 1.0)),
        emissive_ir=float(r.uniform(0.5, 3.0)),
    )

    def mount(y):
        position = np.array([0.06, y, 0.02]) + rng.normal(0, 0.002, 3)
        return _vec(position), _vec(rng.normal(0, math.radians(0.5), 3))

    ev_pos, ev_rpy = mount(0.025)
    rgb_pos, rgb_rpy = mount(-0.025)
    event_camera = Camera.from_fov(
        'event_camera', 'event_camera_optical_frame', 320, 320, config.event_hfov_deg, ev_pos,
        ev_rpy
    )
    rgb_camera = Camera.from_fov(
        'camera', 'camera_optical_frame', 640, 480, config.rgb_hfov_deg, rgb_pos, rgb_rpy
    )
    event_sensor = EventSensor(
        blur_px=float(rng.uniform(1.0, 2.0)),
        threshold_on=float(rng.uniform(0.22, 0.30)),
        threshold_off=float(rng.uniform(0.22, 0.30)),
        threshold_sigma=float(rng.uniform(0.02, 0.05)),
        threshold_noise=float(rng.uniform(0.005, 0.02)),
        refractory_us=_loguniform(rng, 50, 500),
        cutoff_hz=_loguniform(rng, 200, 1000),
        leak_rate_hz=_loguniform(rng, 0.01, 0.1),
        shot_rate_hz=_loguniform(rng, 0.01, 1.0),
        shot_on_fraction=float(rng.uniform(0.3, 0.7)),
        hot_pixels=int(rng.integers(0, 7)),
        hot_rate_hz=_loguniform(rng, 20, 200),
        log_eps=1e-3,
        clock_start_us=int(rng.integers(200_000, 10_000_000)),
        packet_latency_us=float(rng.uniform(200, 800)),
        packet_jitter_us=float(rng.uniform(20, 100)),
    )
    rgb_sensor = RgbSensor(
        fps=50.0,
        blur_px=float(rng.uniform(1.0, 2.0)),
        phase=float(rng.uniform(0, 0.02)),
        target_level=float(rng.uniform(0.3, 0.45)),
        max_exposure=float(rng.uniform(0.008, 0.016)),
        full_well=float(rng.uniform(4000, 20000)),
        read_noise=float(rng.uniform(0.002, 0.008)),
        stamp_jitter=float(rng.uniform(50e-6, 300e-6)),
    )
    vibration: Vibration | None = Vibration(
        freq=float(rng.uniform(4, 20)),
        amplitude=float(rng.uniform(0.05, 0.4)),
        phase=float(rng.uniform(0, 2 * math.pi)),
        direction=float(rng.uniform(0, math.pi)),
        ring_freq=float(rng.uniform(20, 60)),
        ring_gain=float(rng.uniform(0.1, 0.4)),
        ring_decay=float(rng.uniform(0.05, 0.25)),
    )
    transmission = float(rng.uniform(0.88, 0.93))
    reflections_event = _reflections(rng, 320, 320, 1.0)
    reflections_rgb = _reflections(rng, 640, 480, 2.0)
    if barrier is None:  # no plexiglass: nothing to look through, reflect or vibrate
        transmission, reflections_event, reflections_rgb, vibration = 1.0, (), (), None
    return Scenario(
        version=SCENARIO_VERSION,
        seed=int(seed),
        config=config,
        drone_position=_vec(drone),
        ball=ball,
        barrier=barrier,
        throw=throw,
        t_start=float(t_start),
        t_end=float(t_end),
        room=room,
        ball_look=ball_look,
        event_camera=event_camera,
        rgb_camera=rgb_camera,
        event_sensor=event_sensor,
        rgb_sensor=rgb_sensor,
        transmission=transmission,
        reflections_event=reflections_event,
        reflections_rgb=reflections_rgb,
        vibration=vibration,
        vicon_noise=float(rng.uniform(0.0001, 0.0004)),
        host_start_ns=1_700_000_000 * 10**9 + int(rng.integers(0, 30_000_000)) * 10**9,
    )


# ------------------------------------------------------------------------- JSON


def to_dict(scenario: Scenario) -> dict:
    """The scenario as plain JSON-compatible values (``config.rooms`` and
    ``config.image_transport`` only when not the default, so that recordings made before
    they existed keep their bytes)."""
    out = dataclasses.asdict(scenario)
    if not out['config'].get('rooms'):
        out['config'].pop('rooms', None)
    if out['config'].get('image_transport') == 'raw':
        out['config'].pop('image_transport', None)
    return out


def to_json(scenario: Scenario) -> str:
    """Compact, key-ordered JSON (floats round-trip exactly)."""
    return json.dumps(to_dict(scenario), sort_keys=True, separators=(',', ':'))


def _build(tp, value):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        unknown = set(value) - names
        if unknown:
            raise ConfigError(f'unknown {tp.__name__} field(s) {sorted(unknown)}')
        missing = {f.name for f in dataclasses.fields(tp) if f.name not in value
                   and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING}
        if missing:
            raise ConfigError(f'missing {tp.__name__} field(s) {sorted(missing)}')
        return tp(**{k: _build(hints[k], v) for k, v in value.items()})
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v) for v in value)
        return tuple(_build(a, v) for a, v in zip(args, value))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _build(args[0], value)
    if tp is float:
        return float(value)
    return value


def label_rule(data: dict) -> str:
    """The label rule of a recording from its scenario document (:func:`to_dict` output,
    the ``scenario`` of ``/eva/scenario``): 'barrier' with a barrier (also a document
    written before ``config.barrier`` existed), else 'plane'."""
    return 'barrier' if (data.get('config') or {}).get('barrier', True) else 'plane'


def from_dict(data: dict) -> Scenario:
    """Rebuild a Scenario from :func:`to_dict` output. A ``config`` without ``barrier``
    was written before the option existed, when every recording had one: True.

    Raises ConfigError for another scenario version or unknown / missing fields.
    """
    version = data.get('version')
    if version != SCENARIO_VERSION:
        raise ConfigError(f'scenario version {version!r} is not {SCENARIO_VERSION}')
    config = data.get('config')
    if isinstance(config, dict) and 'barrier' not in config:
        data = {**data, 'config': {**config, 'barrier': True}}
    return _build(Scenario, data)


def from_json(text: str) -> Scenario:
    """Rebuild a Scenario from :func:`to_json` output (see :func:`from_dict`)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f'scenario is not valid JSON: {exc}') from None
    return from_dict(data)
