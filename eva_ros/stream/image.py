"""RGB camera frames (sensor_msgs/Image fields) to the model's (3, 80, 80) input.

Rule (paper, Inputs): the frame is demosaiced if raw Bayer (OpenCV, bilinear), turned
to RGB, optionally white balanced by the gray-world rule (the original code did;
:class:`ImageConfig`), resized to ``size`` x ``size`` with area interpolation (the
whole frame, aspect ratio not kept, as the original code), and scaled to [-1, 1]:

    x = 2 * value / max_value - 1

with max_value 255 for 8-bit encodings and ``2**bits16 - 1`` for 16-bit ones (a 10-bit
sensor in 16-bit containers: bits16 = 10). Output float32 (3, size, size), channels
R, G, B.

Encodings: rgb8, bgr8, mono8, bayer_rggb8, rgb16, bgr16, mono16, bayer_rggb16; mono is
repeated on the three channels. Anything else, or a step / data size that does not
match width and height, raises :class:`eva_ros.errors.DecodeError` naming the value.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from eva_ros.errors import ConfigError, DecodeError
from eva_ros.stream.cdr import Payload

# encoding -> (channels in the message, bytes per channel)
ENCODINGS = {
    'rgb8': (3, 1),
    'bgr8': (3, 1),
    'mono8': (1, 1),
    'bayer_rggb8': (1, 1),
    'rgb16': (3, 2),
    'bgr16': (3, 2),
    'mono16': (1, 2),
    'bayer_rggb16': (1, 2),
}


@dataclasses.dataclass(frozen=True)
class ImageConfig:
    """How frames become model inputs; saved inside each checkpoint.

    Attributes:
        size: output side, px (paper: 80).
        gray_world: scale each channel so its mean equals the mean of all three
            (the original code's white balance).
        bits16: significant bits of 16-bit encodings (full scale 2**bits16 - 1).
    """

    size: int = 80
    gray_world: bool = False
    bits16: int = 16

    def __post_init__(self) -> None:
        if not (8 <= self.size <= 1024):
            raise ConfigError(f'image size {self.size} is out of 8..1024')
        if not (8 <= self.bits16 <= 16):
            raise ConfigError(f'bits16 {self.bits16} is out of 8..16')

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, for a checkpoint."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ImageConfig:
        """Rebuild from :meth:`to_dict` output; unknown or missing keys raise ConfigError."""
        names = {f.name for f in dataclasses.fields(cls)}
        if set(d) != names:
            raise ConfigError(f'image config keys {sorted(d)} do not match {sorted(names)}')
        return cls(**d)


def image_array(
    encoding: str, width: int, height: int, step: int, is_bigendian: bool, data: Payload
) -> np.ndarray:
    """The pixels of an Image message as an (height, width, 3) RGB uint8/uint16 array.

    Raises:
        DecodeError: unsupported encoding, zero size, step too small or not a multiple
            of the channel size, data size != step * height.
    """
    import cv2

    if encoding not in ENCODINGS:
        raise DecodeError(
            f'unsupported image encoding {encoding!r} (supported: {", ".join(ENCODINGS)})'
        )
    if width <= 0 or height <= 0:
        raise DecodeError(f'image size {width}x{height} is empty')
    channels, nbytes = ENCODINGS[encoding]
    row = width * channels * nbytes
    if step < row:
        raise DecodeError(f'image step {step} is less than width * pixel size = {row}')
    if step % nbytes:
        raise DecodeError(f'image step {step} is not a multiple of {nbytes} ({encoding})')
    buf = memoryview(data).cast('B')  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    if buf.nbytes != step * height:
        raise DecodeError(
            f'image data size {buf.nbytes} does not match step * height = {step * height}'
        )
    dtype = np.dtype(np.uint8) if nbytes == 1 else np.dtype('>u2' if is_bigendian else '<u2')
    flat = np.frombuffer(buf, dtype=dtype).reshape(height, step // nbytes)
    img = flat[:, : width * channels].reshape(height, width, channels)
    if nbytes == 2:
        img = img.astype(np.uint16)  # native byte order for OpenCV
    if encoding.startswith('bayer_rggb'):
        # OpenCV names Bayer patterns by the second row's 2nd and 3rd pixels: RGGB
        # (R at 0,0) is its "BG" (as cv_bridge maps bayer_rggb8).
        return cv2.cvtColor(np.ascontiguousarray(img[:, :, 0]), cv2.COLOR_BayerBG2RGB)
    if encoding.startswith('bgr'):
        return img[:, :, ::-1]
    if encoding.startswith('mono'):
        return np.repeat(img, 3, axis=2)
    return img


def image_to_tensor(
    encoding: str,
    width: int,
    height: int,
    step: int,
    is_bigendian: bool,
    data: Payload,
    config: ImageConfig | None = None,
) -> np.ndarray:
    """An Image message's fields to float32 (3, size, size) in [-1, 1] (see module doc).

    Raises:
        DecodeError: as :func:`image_array`.
    """
    import cv2

    config = config or ImageConfig()
    img = image_array(encoding, width, height, step, is_bigendian, data)
    full = 255.0 if img.dtype == np.uint8 else float(2**config.bits16 - 1)
    x = img.astype(np.float32) * np.float32(1.0 / full)
    np.clip(x, 0.0, 1.0, out=x)  # a 10-bit stream with stray high bits stays in range
    if config.gray_world:
        means = x.reshape(-1, 3).mean(axis=0)
        gains = means.mean() / np.maximum(means, 1e-6)
        x *= gains.astype(np.float32)
        np.clip(x, 0.0, 1.0, out=x)
    small = cv2.resize(x, (config.size, config.size), interpolation=cv2.INTER_AREA)
    small = small * np.float32(2.0) - np.float32(1.0)
    return np.ascontiguousarray(small.transpose(2, 0, 1), dtype=np.float32)
