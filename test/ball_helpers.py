"""A ball for the tracker and refinement tests: its flight by the tracker's physics, where
that flight crosses the drone's plane (found here by small steps, not by the code under
test), event packets as bytes, and the CD events of the ball as an event camera sees it
(a disc whose edge fires in proportion to its normal speed: a known answer for its centre
and width)."""

import math

import numpy as np

PACKET = 'event_camera_msgs/msg/EventPacket'


def packet_bytes(stamp, seq, payload):
    """An EventPacket (ros_helpers.event_packet) serialized as the node receives it."""
    from ros_helpers import event_packet

    from eva_ros.bag.types import typestore

    return bytes(typestore().serialize_cdr(event_packet(stamp, seq, payload), PACKET))


def fly(p0, v0, t):
    """The ball's position (3,) t s after p0, v0 (the tracker's gravity and drag)."""
    from eva_ros.track import DRAG_K, GRAVITY, flight

    state = np.array([*p0, *v0], float)[:, None]
    return flight.propagate(state, t, DRAG_K, GRAVITY, max_step=1e-3)[:3, 0]


def true_crossing(p0, v0, h=1e-4):
    """(t s, y m, z m) where the flight meets x = 0 (steps of h, then linear)."""
    from eva_ros.track import DRAG_K, GRAVITY, flight

    s, t = np.array([*p0, *v0], float)[:, None], 0.0
    while True:
        nxt = flight.propagate(s, h, DRAG_K, GRAVITY, max_step=h)
        if nxt[0, 0] <= 0.0:
            a = s[0, 0] / (s[0, 0] - nxt[0, 0])
            q = s + a * (nxt - s)
            return t + a * h, float(q[1, 0]), float(q[2, 0])
        s, t = nxt, t + h


def ball_events(centre, velocity, radius, t_start_us, t_end_us, n, seed=0, blur_px=0.0):
    """The CD events (EVENT_DTYPE, sorted by t) of a disc of ``radius`` px whose centre
    is ``centre`` (u, v px) at the middle of [t_start_us, t_end_us) and moves at
    ``velocity`` (px per window), brighter than the background: ``n`` events on its
    edge, ON on the front half (the edge arrives), OFF on the back half (it leaves), at
    each edge point in proportion to the speed along its normal (a pixel's log
    intensity changes that fast). Across the motion such a cloud is uniform over the
    disc's width: its SD there is radius / sqrt(3). ``blur_px``: Gaussian jitter of the
    positions (px)."""
    from eva_ros.events import EVENT_DTYPE

    rng = np.random.default_rng(seed)
    vel = np.asarray(velocity, float)
    heading = math.atan2(vel[1], vel[0])
    # edge angle from the heading, drawn with density |cos| (normal speed)
    s = rng.uniform(-1.0, 1.0, n)
    phi = np.arcsin(s)  # |cos|-weighted on (-90, 90) deg: the front half
    back = rng.random(n) < 0.5
    phi = np.where(back, np.pi - phi, phi)
    frac = rng.random(n)
    t = np.sort((t_start_us + frac * (t_end_us - t_start_us)).astype(np.int64))
    frac = (t - t_start_us) / (t_end_us - t_start_us) - 0.5
    cx = centre[0] + frac * vel[0] + radius * np.cos(heading + phi)
    cy = centre[1] + frac * vel[1] + radius * np.sin(heading + phi)
    if blur_px:
        cx = cx + rng.normal(0, blur_px, n)
        cy = cy + rng.normal(0, blur_px, n)
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev['x'] = np.clip(np.rint(cx), 0, 2047)
    ev['y'] = np.clip(np.rint(cy), 0, 2047)
    ev['p'] = np.where(back, 0, 1)
    ev['t'] = t
    return ev


def ring_events(centre, radius, growth, t_start_us, t_end_us, n, seed=0, blur_px=0.0):
    """The CD events (EVENT_DTYPE, sorted by t) of a disc brighter than the background
    coming straight at the camera: centred on ``centre`` (u, v px), its radius ``radius``
    px at the middle of [t_start_us, t_end_us), growing by ``growth`` px over it. The
    edge moves outwards everywhere: ``n`` ON events uniform in angle on the ring at
    each instant's radius. The cloud is round, its SD radius / sqrt(2) on any axis.
    ``blur_px``: Gaussian jitter of the positions (px)."""
    from eva_ros.events import EVENT_DTYPE

    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t_start_us, t_end_us, n)).astype(np.int64)
    frac = (t - t_start_us) / (t_end_us - t_start_us) - 0.5
    rad = radius + frac * growth
    angle = rng.uniform(0.0, 2.0 * math.pi, n)
    cx = centre[0] + rad * np.cos(angle) + (rng.normal(0, blur_px, n) if blur_px else 0.0)
    cy = centre[1] + rad * np.sin(angle) + (rng.normal(0, blur_px, n) if blur_px else 0.0)
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev['x'] = np.clip(np.rint(cx), 0, 2047)
    ev['y'] = np.clip(np.rint(cy), 0, 2047)
    ev['p'] = 1
    ev['t'] = t
    return ev
