"""The predictor's debug picture (``~/debug_image``), without ROS: arrays in, RGB out.

:func:`render_debug_image` draws what the model saw in one window: its event frame (the
model's input, e.g. 80 x 80 bins, net ON events in :data:`ON_COLOUR` and net OFF events
in :data:`OFF_COLOUR` on :data:`GREY`), upscaled by an integer factor with nearest
neighbour, beside the paired RGB frame as the model got it (image models), with the
detected ball (tracker models) circled on the event frame and the prediction written
at the top. :class:`DebugView` is what the engine keeps of the last window for it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

GREY = (128, 128, 128)
"""A bin with no net event."""
ON_COLOUR = (255, 160, 0)
"""A bin with net ON events (at least 1 / ``gain`` of the frame's full scale)."""
OFF_COLOUR = (0, 110, 255)
"""A bin with net OFF events."""
BALL_COLOUR = (0, 255, 0)
TEXT_COLOUR = (255, 255, 255)


@dataclasses.dataclass(frozen=True)
class DebugView:
    """What the picture of one window needs (copies, not the window's own arrays).

    Attributes:
        stamp_ns: the window's stamp (ROS time of its end, ns).
        frame_id: the event camera's frame (of the packets).
        frame: float32 (size, size) in [-1, 1], this window's event frame.
        rgb: float32 (3, size, size) in [-1, 1], its paired RGB frame as the model got
            it (zeros: none paired), or None for a model without images.
        ball: the detection given to the tracker, (u, v, radius) in sensor px (pixel
            centres at integers), or None (not a tracker model, or no detection).
        sensor_size: (width, height) of the event sensor, px (for ``ball``).
        collision: the published prediction (y m, z m, TTC s), or None.
    """

    stamp_ns: int
    frame_id: str
    frame: np.ndarray
    rgb: np.ndarray | None = None
    ball: tuple[float, float, float] | None = None
    sensor_size: tuple[int, int] | None = None
    collision: tuple[float, float, float] | None = None

    def render(self, scale: int = 4) -> np.ndarray:
        """The picture: :func:`render_debug_image` of these fields."""
        return render_debug_image(self.frame, self.rgb, ball=self.ball,
                                  sensor_size=self.sensor_size, collision=self.collision,
                                  scale=scale)


def render_debug_image(frame: np.ndarray, rgb: np.ndarray | None = None, *,
                       ball: tuple[float, float, float] | None = None,
                       sensor_size: tuple[int, int] | None = None,
                       collision: tuple[float, float, float] | None = None,
                       scale: int = 4, gain: float = 4.0) -> np.ndarray:
    """uint8 (H, W, 3) RGB: the event frame, then the RGB frame to its right if given.

    Args:
        frame: (size, size) or (k, size, size) event frame in [-1, 1] (net ON minus OFF
            count over the full scale); of a stack, the last (this window's) is drawn.
        rgb: (3, size, size) or (3k, size, size) in [-1, 1] (R, G, B; the last three
            channels are drawn), or None: no RGB panel.
        ball: (u, v, radius) in sensor px, drawn as a circle on the event panel.
        sensor_size: (width, height) of the sensor, px; needed with ``ball``.
        collision: (y m, z m, TTC s), written at the top; None writes ``no prediction``.
        scale: integer upscaling of each panel (nearest neighbour): 4 makes 80 bins 320 px.
        gain: a bin at 1 / gain of full scale or more is full colour; weaker ones blend
            into grey in proportion.

    Returns:
        (size * scale, size * scale * panels, 3) uint8.

    Raises:
        ValueError: a shape that is not the above, a scale < 1, or ``ball`` without
            ``sensor_size``.
    """
    import cv2

    if scale < 1:
        raise ValueError(f'scale {scale} must be at least 1')
    events = np.asarray(frame, dtype=np.float32)
    if events.ndim == 3:
        events = events[-1]
    if events.ndim != 2:
        raise ValueError(f'event frame of shape {np.shape(frame)}: expected (size, size) or '
                         '(k, size, size)')
    weight = np.clip(np.abs(events) * gain, 0.0, 1.0)[..., None]
    grey = np.asarray(GREY, np.float32)
    colour = np.where((events > 0)[..., None], np.asarray(ON_COLOUR, np.float32),
                      np.asarray(OFF_COLOUR, np.float32))
    panel = grey + weight * (colour - grey)
    panels = [_upscale(np.rint(panel).astype(np.uint8), scale)]
    if rgb is not None:
        image = np.asarray(rgb, dtype=np.float32)
        if image.ndim != 3 or image.shape[0] % 3 or image.shape[0] == 0:
            raise ValueError(f'RGB frame of shape {image.shape}: expected (3k, size, size)')
        image = np.transpose(image[-3:], (1, 2, 0))
        image = np.rint((np.clip(image, -1.0, 1.0) + 1.0) * 127.5).astype(np.uint8)
        panels.append(_upscale(image, scale))
    height = max(p.shape[0] for p in panels)
    picture = np.zeros((height, sum(p.shape[1] for p in panels), 3), np.uint8)
    x = 0
    for p in panels:
        picture[:p.shape[0], x:x + p.shape[1]] = p
        x += p.shape[1]
    if ball is not None:
        if sensor_size is None:
            raise ValueError('a ball needs the sensor size')
        u, v, r = ball
        sx = panels[0].shape[1] / sensor_size[0]
        sy = panels[0].shape[0] / sensor_size[1]
        if all(np.isfinite((u, v, r))):
            # sensor pixel centres at integers, its left edge at -0.5; the picture's too
            centre = (round((u + 0.5) * sx - 0.5), round((v + 0.5) * sy - 0.5))
            cv2.circle(picture, centre, max(1, round(r * sx)), BALL_COLOUR, 1, cv2.LINE_AA)
    text = 'no prediction' if collision is None else (
        f'y {collision[0]:+.2f} m  z {collision[1]:+.2f} m  TTC {collision[2] * 1e3:.0f} ms')
    cv2.putText(picture, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, TEXT_COLOUR, 1,
                cv2.LINE_AA)
    return picture


def _upscale(image: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)
