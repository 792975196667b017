"""The static scene seen by a camera: a textured, lit room, rendered once per recording.

The room is a box in the world frame (floor z = 0, ceiling, a front wall behind the
thrower, side walls, a back wall behind the drone). Surfaces are Lambertian with
procedural textures (floor tiles with grout, value-noise plaster, posters, a door,
skirting boards, ceiling light panels); lamps are point lights with inverse-square
fall-off plus an ambient term. Radiance is linear, in arbitrary units where a lit wall is
~0.1-0.4. Only the ball and the barrier's reflections change over time; they are drawn
by the sensor kernels on top of this background.
"""

from __future__ import annotations

import numpy as np

from eva_ros.sim.geometry import Camera
from eva_ros.sim.scenario import Scenario

LUMA = np.array([0.30, 0.59, 0.11])
"""RGB -> grey weights of the (monochrome) event sensor."""


def luminance(rgb) -> np.ndarray:
    """Grey value(s) of RGB triple(s) (..., 3) for the event sensor."""
    return np.asarray(rgb, dtype=np.float64) @ LUMA


def _hash2(i, j, seed):
    h = np.sin(i * 127.1 + j * 311.7 + seed * 0.618) * 43758.5453
    return h - np.floor(h)


def value_noise(u, v, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at coordinates (m) with lattice ``scale`` (m)."""
    x = u / scale
    y = v / scale
    i = np.floor(x)
    j = np.floor(y)
    fx = x - i
    fy = y - j
    fx = fx * fx * (3 - 2 * fx)
    fy = fy * fy * (3 - 2 * fy)
    s = seed % 10007
    a = _hash2(i, j, s)
    b = _hash2(i + 1, j, s)
    c = _hash2(i, j + 1, s)
    d = _hash2(i + 1, j + 1, s)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def _fbm(u, v, seed):
    return (
        0.5 * value_noise(u, v, 0.8, seed)
        + 0.3 * value_noise(u, v, 0.2, seed + 1)
        + 0.2 * value_noise(u, v, 0.04, seed + 2)
    )


def _rects(rng, n, u_range, v_range, w_range, h_range):
    out = []
    for _ in range(n):
        w = rng.uniform(*w_range)
        h = rng.uniform(*h_range)
        u0 = rng.uniform(u_range[0], u_range[1] - w)
        v0 = rng.uniform(v_range[0], v_range[1] - h)
        colour = rng.uniform(0.05, 0.95, 3)
        out.append((u0, u0 + w, v0, v0 + h, colour))
    return out


def _paint(albedo, mask_surface, u, v, rects):
    for u0, u1, v0, v1, colour in rects:
        m = mask_surface & (u >= u0) & (u < u1) & (v >= v0) & (v < v1)
        albedo[m] = colour


def render_room(scenario: Scenario, camera: Camera, supersample: int = 2) -> np.ndarray:
    """Linear RGB radiance (height, width, 3) float32 of the empty room seen by ``camera``.

    Anti-aliased by ``supersample`` x ``supersample`` rays per pixel; no barrier, ball or
    vignetting (see :func:`background`).
    """
    room = scenario.room
    n = supersample
    offsets = (np.arange(n) + 0.5) / n - 0.5
    u = (np.arange(camera.width)[None, :, None, None] + offsets[None, None, None, :]) - camera.cx
    v = (np.arange(camera.height)[:, None, None, None] + offsets[None, None, :, None]) - camera.cy
    u, v = np.broadcast_arrays(u / camera.fx, v / camera.fy)
    d_opt = np.stack([u, v, np.ones_like(u)], axis=-1)
    d_opt /= np.linalg.norm(d_opt, axis=-1, keepdims=True)
    d = d_opt @ camera.rotation.T  # base_link axes = world axes
    o = np.asarray(scenario.drone_position) + np.asarray(camera.position)

    big = np.full(d.shape[:-1], np.inf)
    planes = [
        (0, room.front, 0),  # (axis, coordinate, surface id)
        (0, room.back, 1),
        (1, room.left, 2),
        (1, room.right, 3),
        (2, 0.0, 4),
        (2, room.height, 5),
    ]
    t_hit = big.copy()
    surface = np.full(d.shape[:-1], -1)
    with np.errstate(divide='ignore', invalid='ignore'):
        for axis, coord, sid in planes:
            t = (coord - o[axis]) / d[..., axis]
            better = (t > 1e-6) & (t < t_hit)
            t_hit = np.where(better, t, t_hit)
            surface = np.where(better, sid, surface)
    p = o + t_hit[..., None] * d
    x, y, z = p[..., 0], p[..., 1], p[..., 2]

    rng = np.random.default_rng(room.texture_seed)
    seed = room.texture_seed
    contrast = room.texture_contrast
    albedo = np.empty(p.shape)
    normal = np.zeros(p.shape)
    emissive = np.zeros(p.shape[:-1])

    wall = surface <= 3
    # Wall coordinates: horizontal along the wall, vertical = z.
    along = np.where(surface <= 1, y, x)
    plaster = 1 + contrast * (_fbm(along, z, seed) - 0.5)
    albedo[wall] = (np.asarray(room.wall_rgb) * plaster[..., None])[wall]
    for sid, axis_normal in ((0, (-1, 0, 0)), (1, (1, 0, 0)), (2, (0, -1, 0)), (3, (0, 1, 0))):
        normal[surface == sid] = axis_normal
    # Posters and a door on each wall; a dark skirting board.
    for sid in range(4):
        lo, hi = (room.right, room.left) if sid <= 1 else (room.back, room.front)
        rects = _rects(rng, int(rng.integers(2, 6)), (lo, hi), (0.6, 2.2), (0.3, 1.2), (0.3, 1.0))
        door_u = rng.uniform(lo, hi - 1.0)
        rects.append((door_u, door_u + 0.9, 0.0, 2.05, rng.uniform(0.1, 0.5, 3)))
        _paint(albedo, surface == sid, along, z, rects)
    skirting = wall & (z < 0.1)
    albedo[skirting] = 0.08

    floor = surface == 4
    cell = (np.floor(x / room.tile) + np.floor(y / room.tile)) % 2
    grain = 1 + contrast * (value_noise(x, y, 0.05, seed + 5) - 0.5)
    shade = (1 - 0.25 * contrast * cell) * grain
    grout = (np.abs((x / room.tile) - np.round(x / room.tile)) * room.tile < 0.006) | (
        np.abs((y / room.tile) - np.round(y / room.tile)) * room.tile < 0.006
    )
    shade = np.where(grout, 0.4, shade)
    albedo[floor] = (np.asarray(room.floor_rgb) * shade[..., None])[floor]
    normal[floor] = (0, 0, 1)

    ceiling = surface == 5
    albedo[ceiling] = room.ceiling_rgb
    normal[ceiling] = (0, 0, -1)
    for light in room.lights:
        lx, ly, _ = light.position
        panel = ceiling & (np.abs(x - lx) < 0.3) & (np.abs(y - ly) < 0.3)
        emissive[panel] = 2.0 * light.power

    irradiance = np.full(p.shape[:-1], room.ambient)
    for light in room.lights:
        to_light = np.asarray(light.position) - p
        dist2 = np.maximum(np.sum(to_light * to_light, axis=-1), 0.05)
        cos = np.maximum(np.sum(normal * to_light, axis=-1) / np.sqrt(dist2), 0)
        irradiance += light.power * cos / dist2
    radiance = (albedo * irradiance[..., None] + emissive[..., None]) * np.asarray(room.tint)
    return radiance.mean(axis=(2, 3)).astype(np.float32)


def vignette(camera: Camera, strength: float = 0.4) -> np.ndarray:
    """Relative illumination (height, width) float32: 1 - strength (1 - cos^4)."""
    cos = camera.rays()[..., 2]
    return (1 - strength * (1 - cos**4)).astype(np.float32)


def background(
    scenario: Scenario, camera: Camera, grey: bool, supersample: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Background seen through the barrier (``transmission``; 1 without one), vignetted:
    (image, vignette) float32.

    ``grey``: the event sensor's luminance (height, width); else RGB (height, width, 3).
    """
    rgb = render_room(scenario, camera, supersample)
    vig = vignette(camera)
    img = rgb @ LUMA.astype(np.float32) if grey else rgb
    factor = scenario.transmission * (vig if grey else vig[..., None])
    return (img * factor).astype(np.float32), vig


def ball_lighting(scenario: Scenario, ball_world: np.ndarray, camera: Camera):
    """Shading inputs of the ball at world positions (n, 3): light direction in the
    camera's optical frame (n, 3), directional irradiance (n,) and ambient (n,)."""
    ball_world = np.atleast_2d(ball_world)
    total = np.zeros_like(ball_world)
    summed = np.zeros(ball_world.shape[0])
    for light in scenario.room.lights:
        to_light = np.asarray(light.position) - ball_world
        dist2 = np.maximum(np.sum(to_light**2, axis=1), 0.05)
        e = light.power / dist2
        total += e[:, None] * to_light / np.sqrt(dist2)[:, None]
        summed += e
    strength = np.linalg.norm(total, axis=1)
    direction = total / np.maximum(strength, 1e-9)[:, None]
    direction_opt = direction @ camera.rotation  # world axes = base_link axes
    # What the vector sum cancels (lights on opposite sides) lights the ball evenly.
    ambient = scenario.room.ambient + 0.5 * (summed - strength)
    return direction_opt, strength, ambient

