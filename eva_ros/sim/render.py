"""``eva_ros render BAG --out sheet.png``: a contact sheet of one recording, for humans.

Top row: 20 ms event frames (ON red, OFF blue) at a few instants before the collision;
second row: the RGB frame of each instant; both with the true ball trajectory (from the
Vicon poses, past solid, future dotted), the ball's current outline and the collision
point (cross) projected with the recording's camera models. Bottom row: the trajectory
seen from the side and from above (drone and, if the recording has one, barrier marked)
and the collision point on the drone's plane with the central 0.6 x 0.6 m square.

Everything comes from the bag: events are decoded from the EVT3 packets, sensor time is
mapped to ROS time by the smallest packet offset (header stamp minus the first event's
sensor time), the label from the poses (:mod:`eva_ros.learn.labels`, by the recording's own
rule unless ``--label-rule`` says otherwise); the camera models come from the
``/eva/scenario`` message of a simulated bag (without it, no overlays).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, user_error

WINDOW_S = 0.02


def _cameras(doc: dict | None):
    if doc is None:
        return None, None
    from eva_ros.sim.geometry import Camera

    sc = doc['scenario']

    def make(d):
        d = dict(d)
        d['position'] = tuple(d['position'])
        d['rpy'] = tuple(d['rpy'])
        return Camera(**d)

    return make(sc['event_camera']), make(sc['rgb_camera'])


def load(bag: str | Path) -> dict:
    """Everything the sheet shows, read from ``bag``: events (EVENT_DTYPE, sensor us),
    the sensor->ROS offset (ns), images (stamp ns, RGB array), poses, scenario doc."""
    import json

    from eva_ros.bag.poses import read_poses
    from eva_ros.bag.reader import Bag
    from eva_ros.bag.types import stamp_ns
    from eva_ros.events import empty_events
    from eva_ros.stream.evt3 import Evt3Decoder
    from eva_ros.stream.image import compressed_array, image_array
    from eva_ros.topics import COMPRESSED_IMAGES, EVENTS, IMAGES, SCENARIO

    chunks = []
    offsets = []
    images = []
    decoder = None
    doc = None
    size = (320, 320)
    with Bag(bag) as b:
        for topic, _, _, msg in b.messages([EVENTS.name, IMAGES.name, COMPRESSED_IMAGES.name,
                                            SCENARIO.name]):
            if topic == EVENTS.name:
                if msg.encoding != 'evt3':
                    raise ConfigError(f'event encoding {msg.encoding!r} is not evt3')
                if decoder is None:
                    size = (int(msg.width), int(msg.height))
                    decoder = Evt3Decoder(*size)
                ev, _ = decoder.decode(msg.events)
                if ev.size:
                    chunks.append(ev)
                    offsets.append(stamp_ns(msg.header.stamp) - int(ev['t'][0]) * 1000)
            elif topic == IMAGES.name:
                rgb = image_array(msg.encoding, msg.width, msg.height, msg.step,
                                  msg.is_bigendian, msg.data)  # fmt: skip
                images.append((stamp_ns(msg.header.stamp), rgb))
            elif topic == COMPRESSED_IMAGES.name:
                images.append((stamp_ns(msg.header.stamp), compressed_array(msg.format, msg.data)))
            else:
                doc = json.loads(msg.data)
        poses = read_poses(b)
    events = np.concatenate(chunks) if chunks else empty_events()
    return {
        'events': events,
        'offset_ns': min(offsets) if offsets else 0,
        'size': size,
        'images': images,
        'poses': poses,
        'scenario': doc,
    }


def _event_frame(events, t0_us, t1_us, size):
    w, h = size
    sel = events[(events['t'] >= t0_us) & (events['t'] < t1_us)]
    on = np.zeros((h, w))
    off = np.zeros((h, w))
    np.add.at(on, (sel['y'][sel['p'] == 1], sel['x'][sel['p'] == 1]), 1)
    np.add.at(off, (sel['y'][sel['p'] == 0], sel['x'][sel['p'] == 0]), 1)
    img = np.full((h, w, 3), 0.08)
    scale = max(2.0, np.percentile(np.concatenate([on[on > 0], off[off > 0], [1]]), 99))
    a = np.clip(on / scale, 0, 1)[..., None]
    b = np.clip(off / scale, 0, 1)[..., None]
    img = img * (1 - a) + a * np.array([1.0, 0.25, 0.2])
    img = img * (1 - b) + b * np.array([0.25, 0.55, 1.0])
    return img, int(sel.size)


def render(bag: str | Path, out: str | Path, columns: int = 5, span: float = 0.5,
           rule: str | None = None) -> Path:
    """Write the contact sheet of ``bag`` to ``out`` (PNG); ``columns`` instants spread
    over the last ``span`` s before the collision; the label by ``rule`` (None: the
    recording's, :func:`eva_ros.sim.scenario.label_rule`; the default rule for a bag
    without ``/eva/scenario``). Raises BagError / ConfigError."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from eva_ros.learn.labels import LabelConfig, find_collision
    from eva_ros.sim.scenario import label_rule

    data = load(bag)
    poses = data['poses']
    doc = data['scenario']
    if rule is None:
        rule = LabelConfig.rule if doc is None else label_rule(doc['scenario'])
    col = find_collision(poses.t, poses.ball, poses.drone, poses.drone_quat,
                         LabelConfig(rule=rule))  # fmt: skip
    ev_cam, rgb_cam = _cameras(data['scenario'])
    drone = poses.drone.mean(axis=0)
    ball_d = poses.ball - drone  # drone frame (axes aligned with world)
    t_c = col.t
    t_lo = max(poses.t[0] + WINDOW_S, t_c - span)
    instants = np.linspace(t_lo, t_c, columns)
    radius = 0.075
    barrier_x = None
    if doc is not None:
        radius = doc['scenario']['ball']['diameter'] / 2
        barrier_x = (doc['scenario'].get('barrier') or {}).get('x')

    fig = plt.figure(figsize=(3.2 * columns, 10.4), dpi=100)
    gs = fig.add_gridspec(
        3, columns, height_ratios=[1, 0.8, 0.9], hspace=0.25, wspace=0.05,
        left=0.04, right=0.99, top=0.92, bottom=0.05,
    )  # fmt: skip

    def overlay(ax, cam, t_now, w, h):
        if cam is None:
            return
        p = cam.to_optical(ball_d)
        front = p[:, 2] > 0.05
        uv = np.full((p.shape[0], 2), np.nan)
        uv[front] = cam.project(p[front])
        past = poses.t <= t_now
        ax.plot(uv[past, 0], uv[past, 1], '-', color='yellow', lw=1.2)
        ax.plot(uv[~past, 0], uv[~past, 1], ':', color='yellow', lw=1.2)
        pc = cam.to_optical(np.asarray(col.point))
        if pc[2] > 0.05:
            u, v = cam.project(pc)
            ax.plot(u, v, 'x', color='lime', ms=12, mew=2.5)
        k = int(np.argmin(np.abs(poses.t - t_now)))
        if front[k]:
            u, v = uv[k]
            r = float(cam.sphere_radius_px(p[k], radius))
            ax.add_patch(plt.Circle((u, v), r, fill=False, color='white', lw=0.8))
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)

    offset = data['offset_ns']
    for c, t_now in enumerate(instants):
        t_ns = poses.t0_ns + int(round(t_now * 1e9))
        t1_us = (t_ns - offset) // 1000
        img, n = _event_frame(data['events'], t1_us - int(WINDOW_S * 1e6), t1_us, data['size'])
        ax = fig.add_subplot(gs[0, c])
        ax.imshow(img, interpolation='nearest')
        overlay(ax, ev_cam, t_now, *data['size'])
        ttc = (t_c - t_now) * 1e3
        ax.set_title(f'TTC {ttc:.0f} ms, {n} events / 20 ms', fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax = fig.add_subplot(gs[1, c])
        before = [im for im in data['images'] if im[0] <= t_ns]
        if before:
            stamp, rgb = before[-1]
            ax.imshow(rgb)
            h, w = rgb.shape[:2]
            overlay(ax, rgb_cam, t_now, w, h)
            ax.set_title(f'RGB, {(t_ns - stamp) / 1e6:.0f} ms old', fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])

    # Bottom: side view, top view, drone plane.
    views = [
        (0, 2, 'side view (x forward, z up)', 'x (m)', 'z (m)'),
        (0, 1, 'top view (x forward, y left)', 'x (m)', 'y (m)'),
    ]
    n_plot = 3
    spans = np.array_split(np.arange(columns), n_plot)
    for (a, b, title, xl, yl), cols in zip(views, spans):
        ax = fig.add_subplot(gs[2, cols[0] : cols[-1] + 1])
        ax.plot(ball_d[:, a], ball_d[:, b], '.', ms=2, color='tab:orange', label='ball (Vicon)')
        ax.plot(col.point[a], col.point[b], 'x', color='green', ms=10, mew=2, label='collision')
        ax.plot(0, 0, 's', color='k', ms=8, label='drone')
        if barrier_x is not None:
            ax.axvline(barrier_x, color='tab:blue', lw=1, alpha=0.6, label='barrier')
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(xl, fontsize=8)
        ax.set_ylabel(yl, fontsize=8)
        ax.invert_xaxis()
        ax.set_aspect('equal', adjustable='datalim')
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc='best')
    ax = fig.add_subplot(gs[2, spans[2][0] : spans[2][-1] + 1])
    ax.add_patch(plt.Rectangle((-0.3, -0.3), 0.6, 0.6, fill=False, color='gray', ls='--'))
    ax.plot(col.point[1], col.point[2], 'x', color='green', ms=12, mew=2.5)
    ax.plot(0, 0, 's', color='k', ms=8)
    lim = max(1.0, abs(col.point[1]) + 0.2, abs(col.point[2]) + 0.2)
    ax.set_xlim(lim, -lim)  # as the drone's cameras see it: +y (left) on the left
    ax.set_ylim(-lim, lim)
    ax.set_aspect('equal')
    where = 'inside' if col.inside else 'outside'
    ax.set_title(
        f'drone plane: y {col.point[1]:+.3f} m, z {col.point[2]:+.3f} m ({where})', fontsize=9
    )
    ax.set_xlabel('y (m)', fontsize=8)
    ax.set_ylabel('z (m)', fontsize=8)
    ax.tick_params(labelsize=7)

    name = Path(bag).name
    fig.suptitle(
        f'{name}: collision at t = {t_c:.3f} s, {col.distance:.2f} m from the drone'
        f'{" (at the barrier)" if col.at_barrier else ""} (label rule {rule!r})',
        fontsize=11,
    )
    out = Path(out)
    tmp = out.with_name(f'.{out.name}.tmp.png')
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for a user error)."""
    from eva_ros.learn.labels import RULES

    parser = argparse.ArgumentParser(
        prog='eva_ros render', description='render one recording as a PNG contact sheet'
    )
    parser.add_argument('bag', help='bag folder, or a single .mcap / .db3 file')
    parser.add_argument('--out', required=True, help='PNG file to write')
    parser.add_argument('--columns', type=int, default=5, help='instants shown (default 5)')
    parser.add_argument('--span', type=float, default=0.5,
                        help='seconds before the collision they cover (default 0.5)')
    parser.add_argument('--label-rule', choices=RULES, default=None,
                        help="the label's rule (default: the recording's own, from its "
                             "/eva/scenario: barrier with a barrier, else plane)")  # fmt: skip
    args = parser.parse_args(argv)
    try:
        if args.columns < 2:
            raise ConfigError(f'--columns {args.columns} must be at least 2')
        if not args.span > 0:
            raise ConfigError(f'--span {args.span} must be positive')
        if not args.out.endswith('.png'):
            raise ConfigError(f'--out {args.out!r} must end in .png')
        path = render(args.bag, args.out, args.columns, args.span, args.label_rule)
    except EvaError as exc:
        return user_error('eva_ros render', exc)
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
