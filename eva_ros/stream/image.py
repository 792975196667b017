"""RGB camera frames (sensor_msgs/Image or CompressedImage fields) to the model's (3, 80, 80) input.

Rule (paper, Inputs): the frame is demosaiced if raw Bayer (OpenCV, bilinear), turned
to RGB, optionally white balanced by the gray-world rule (the original code did;
:class:`ImageConfig`), resized to ``size`` x ``size`` with area interpolation (the
whole frame, aspect ratio not kept, as the original code), and scaled to [-1, 1]:

    x = 2 * value / max_value - 1

with max_value 255 for 8-bit encodings and ``2**bits16 - 1`` for 16-bit ones (a 10-bit
sensor in 16-bit containers: bits16 = 10). Output float32 (3, size, size), channels
R, G, B.

Encodings (sensor_msgs/image_encodings names; the conversions are cv_bridge's):

- ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8`` and their 16-bit forms (alpha
  dropped; mono repeated on the three channels);
- ``bayer_rggb8``, ``bayer_bggr8``, ``bayer_gbrg8``, ``bayer_grbg8`` and their 16-bit
  forms (the pattern named by the top-left 2x2 block, row by row);
- ``uyvy`` / ``yuv422`` (bytes U Y0 V Y1 per pixel pair) and ``yuyv`` /
  ``yuv422_yuy2`` (Y0 U Y1 V): YCbCr 4:2:2, BT.601 video range (Y 16-235), even width.

Compressed frames (:func:`compressed_array`, image_transport's ``compressed``
transport): JPEG or PNG, told by their first bytes; the ``format`` field
(``'rgb8; jpeg compressed bgr8'``) says only whether the pixels were compressed in RGB
order (``compressed rgb``) or OpenCV's BGR (anything else, as compressed_image_transport
writes them). For the model input (:func:`compressed_to_tensor`) a large JPEG is decoded
at a reduced DCT scale, a third of the time of a full decode.

Size: a frame of more than ``max_pixels`` (width x height; default
:data:`MAX_PIXELS`) or more data than such a frame can hold raises
:class:`ImageTooLargeError` from the header alone, before any conversion (a 4000x3000
frame took 366 ms to convert); a compressed frame's size is read from its JPEG / PNG
header before it is decoded. Anything else that is wrong (encoding, step, data size,
undecodable bytes) raises :class:`eva_ros.errors.DecodeError` naming the value.
"""

from __future__ import annotations

import dataclasses
import struct
from typing import Any

import numpy as np

from eva_ros.errors import ConfigError, DecodeError
from eva_ros.stream.cdr import Payload

# encoding -> (channels in the message, bytes per channel)
ENCODINGS = {
    'rgb8': (3, 1),
    'bgr8': (3, 1),
    'rgba8': (4, 1),
    'bgra8': (4, 1),
    'mono8': (1, 1),
    'bayer_rggb8': (1, 1),
    'bayer_bggr8': (1, 1),
    'bayer_gbrg8': (1, 1),
    'bayer_grbg8': (1, 1),
    'rgb16': (3, 2),
    'bgr16': (3, 2),
    'rgba16': (4, 2),
    'bgra16': (4, 2),
    'mono16': (1, 2),
    'bayer_rggb16': (1, 2),
    'bayer_bggr16': (1, 2),
    'bayer_gbrg16': (1, 2),
    'bayer_grbg16': (1, 2),
    'uyvy': (2, 1),
    'yuv422': (2, 1),
    'yuyv': (2, 1),
    'yuv422_yuy2': (2, 1),
}

# OpenCV names a Bayer pattern by the 2nd and 3rd pixels of its second row: RGGB (R at
# 0,0) is its "BG". The cv2 constants, by pattern (as cv_bridge maps them).
_BAYER = {'rggb': 'COLOR_BayerBG2RGB', 'bggr': 'COLOR_BayerRG2RGB',
          'gbrg': 'COLOR_BayerGR2RGB', 'grbg': 'COLOR_BayerGB2RGB'}
_YUV422 = {'uyvy': 'COLOR_YUV2RGB_UYVY', 'yuv422': 'COLOR_YUV2RGB_UYVY',
           'yuyv': 'COLOR_YUV2RGB_YUY2', 'yuv422_yuy2': 'COLOR_YUV2RGB_YUY2'}

MAX_PIXELS = 8_388_608
"""Default largest frame, width x height: 2**23, a little above the largest camera
supported (Sony IMX219, 3280 x 2464 = 8.08 M pixels)."""

MAX_PIXEL_BYTES = 8
"""Bytes of the largest pixel (rgba16): a frame's data (raw or compressed) is at most
``max_pixels`` times this, else it is not a frame of the allowed size."""

_JPEG_MAX_MARKERS = 4096  # a real JPEG has a few dozen segments before its frame header


class ImageTooLargeError(DecodeError):
    """A frame larger than the size limit: dropped before any conversion."""


def check_size(width: int, height: int, nbytes: int, max_pixels: int = MAX_PIXELS,
               what: str = 'image') -> None:
    """Refuse a frame of ``width`` x ``height`` px carried in ``nbytes`` bytes that is
    larger than ``max_pixels``, or whose data could not be a frame of that size.

    Raises:
        ImageTooLargeError: naming the size and the limit.
    """
    if width * height > max_pixels:
        raise ImageTooLargeError(f'{what} size {width}x{height} ({width * height} pixels) is '
                                 f'over the limit of {max_pixels} pixels (max_image_pixels)')
    if nbytes > max_pixels * MAX_PIXEL_BYTES:
        raise ImageTooLargeError(f'{what} data of {nbytes} bytes is over the '
                                 f'{max_pixels * MAX_PIXEL_BYTES} bytes of a frame of '
                                 f'{max_pixels} pixels (max_image_pixels)')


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
    encoding: str, width: int, height: int, step: int, is_bigendian: bool, data: Payload,
    max_pixels: int = MAX_PIXELS,
) -> np.ndarray:
    """The pixels of an Image message as an (height, width, 3) RGB uint8/uint16 array.

    The size is checked first, from the header (width, height, data length), before
    anything is converted.

    Raises:
        ImageTooLargeError: more than ``max_pixels`` (see :func:`check_size`).
        DecodeError: unsupported encoding, zero size, step too small or not a multiple
            of the channel size, data size != step * height, an odd width for 4:2:2,
            a Bayer frame smaller than 2x2.
    """
    import cv2

    if encoding not in ENCODINGS:
        raise DecodeError(
            f'unsupported image encoding {encoding!r} (supported: {", ".join(ENCODINGS)})'
        )
    if width <= 0 or height <= 0:
        raise DecodeError(f'image size {width}x{height} is empty')
    buf = memoryview(data).cast('B')  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    check_size(width, height, buf.nbytes, max_pixels)
    channels, nbytes = ENCODINGS[encoding]
    row = width * channels * nbytes
    if step < row:
        raise DecodeError(f'image step {step} is less than width * pixel size = {row}')
    if step % nbytes:
        raise DecodeError(f'image step {step} is not a multiple of {nbytes} ({encoding})')
    if buf.nbytes != step * height:
        raise DecodeError(
            f'image data size {buf.nbytes} does not match step * height = {step * height}'
        )
    dtype = np.dtype(np.uint8) if nbytes == 1 else np.dtype('>u2' if is_bigendian else '<u2')
    flat = np.frombuffer(buf, dtype=dtype).reshape(height, step // nbytes)
    img = flat[:, : width * channels].reshape(height, width, channels)
    if nbytes == 2:
        img = img.astype(np.uint16)  # native byte order for OpenCV
    if encoding.startswith('bayer_'):
        if width < 2 or height < 2:
            raise DecodeError(f'{encoding} image size {width}x{height} is under one 2x2 '
                              'Bayer block')
        code = getattr(cv2, _BAYER[encoding[6:10]])
        return cv2.cvtColor(np.ascontiguousarray(img[:, :, 0]), code)
    if encoding in _YUV422:
        if width % 2:
            raise DecodeError(f'{encoding} image width {width} is odd (4:2:2 pairs pixels)')
        return cv2.cvtColor(np.ascontiguousarray(img), getattr(cv2, _YUV422[encoding]))
    if encoding.startswith('bgr'):
        return img[:, :, 2::-1]
    if encoding.startswith('mono'):
        return np.repeat(img, 3, axis=2)
    return img[:, :, :3]


_REDUCED = {1: 'IMREAD_UNCHANGED', 2: 'IMREAD_REDUCED_COLOR_2', 4: 'IMREAD_REDUCED_COLOR_4',
            8: 'IMREAD_REDUCED_COLOR_8'}
"""cv2.imdecode's flags for each JPEG scale of :func:`compressed_array`."""


def compressed_size(data: Payload) -> tuple[str, int, int]:
    """(codec, width, height) of a compressed frame, read from its header alone: a PNG's
    IHDR chunk, or a JPEG's start-of-frame segment (the markers before it skipped by
    their lengths).

    Raises:
        DecodeError: neither JPEG nor PNG, or a header that is truncated or says no size.
    """
    buf = memoryview(data).cast('B')  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    head = bytes(buf[:8])
    if head == b'\x89PNG\r\n\x1a\n':
        if buf.nbytes < 24 or bytes(buf[12:16]) != b'IHDR':
            raise DecodeError(f'PNG of {buf.nbytes} bytes has no IHDR header')
        width, height = struct.unpack_from('>II', buf, 16)
        return 'png', width, height
    if head[:2] != b'\xff\xd8':
        raise DecodeError(f'compressed image is neither JPEG nor PNG (starts with '
                          f'{head.hex()!r})')
    pos = 2
    for _ in range(_JPEG_MAX_MARKERS):  # bounded: a crafted run of fill bytes costs little
        if pos + 4 > buf.nbytes:
            break
        if buf[pos] != 0xFF:
            raise DecodeError(f'JPEG marker expected at byte {pos}, got 0x{buf[pos]:02x}')
        marker = buf[pos + 1]
        if marker == 0xFF:  # a fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # no length
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no frame header before
            break
        (length,) = struct.unpack_from('>H', buf, pos + 2)
        # SOF0..SOF15 but DHT (C4), JPG (C8), DAC (CC): precision, height, width
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if pos + 9 > buf.nbytes:
                break
            height, width = struct.unpack_from('>HH', buf, pos + 5)
            if height == 0 or width == 0:
                raise DecodeError(f'JPEG frame header says {width}x{height}')
            return 'jpeg', width, height
        if length < 2:
            raise DecodeError(f'JPEG segment 0x{marker:02x} at byte {pos} has length {length}')
        pos += 2 + length
    raise DecodeError(f'JPEG of {buf.nbytes} bytes has no frame header in its first '
                      f'{_JPEG_MAX_MARKERS} markers, before its data')


def compressed_array(fmt: str, data: Payload, max_pixels: int = MAX_PIXELS,
                     reduce: int = 1) -> np.ndarray:
    """The pixels of a CompressedImage (``format``, ``data``) as an (height, width, 3) RGB
    uint8/uint16 array (cv2.imdecode, unchanged depth; alpha dropped, mono repeated).

    ``reduce`` 2, 4 or 8: a JPEG decoded at that fraction of its size (libjpeg's DCT
    scaling, ``cv2.IMREAD_REDUCED_COLOR_k``: (ceil(height / k), ceil(width / k)), 8-bit,
    several times faster); PNG ignores it. The byte size, then the size in the JPEG / PNG
    header, are checked before decoding.

    Raises:
        ImageTooLargeError: more than ``max_pixels`` (see :func:`check_size`).
        DecodeError: a depth image (``compressedDepth``), empty data, not JPEG or PNG,
            bytes that do not decode, or a decoded size other than the header's.
    """
    import cv2

    if 'compresseddepth' in fmt.lower():
        raise DecodeError(f'compressed format {fmt!r} is a depth image, not a camera frame')
    buf = memoryview(data).cast('B')  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    if buf.nbytes == 0:
        raise DecodeError('compressed image data is empty')
    check_size(0, 0, buf.nbytes, max_pixels, 'compressed image')  # the bytes first
    codec, width, height = compressed_size(buf)
    check_size(width, height, buf.nbytes, max_pixels, f'{codec} image')
    k = reduce if codec == 'jpeg' else 1
    flags = _REDUCED.get(k)
    if flags is None:
        raise ValueError(f'reduce {reduce!r} must be 1, 2, 4 or 8')
    img = cv2.imdecode(np.frombuffer(buf, dtype=np.uint8), getattr(cv2, flags))
    if img is None:
        raise DecodeError(f'{codec} image of {buf.nbytes} bytes ({width}x{height}) does not '
                          'decode')
    if img.shape[:2] != (-(-height // k), -(-width // k)) or img.dtype not in (np.uint8,
                                                                             np.uint16):
        raise DecodeError(f'{codec} image decoded to {img.shape} {img.dtype}, its header '
                          f'says {width}x{height}')
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 1:
        return np.repeat(img, 3, axis=2)
    # compressed_image_transport compresses colour in BGR order ("compressed bgr8") unless
    # the format says RGB
    return img[:, :, :3] if 'compressed rgb' in fmt.lower() else img[:, :, 2::-1]


def image_to_tensor(
    encoding: str,
    width: int,
    height: int,
    step: int,
    is_bigendian: bool,
    data: Payload,
    config: ImageConfig | None = None,
    max_pixels: int = MAX_PIXELS,
) -> np.ndarray:
    """An Image message's fields to float32 (3, size, size) in [-1, 1] (see module doc).

    Raises:
        ImageTooLargeError, DecodeError: as :func:`image_array`.
    """
    img = image_array(encoding, width, height, step, is_bigendian, data, max_pixels)
    return array_to_tensor(img, config or ImageConfig())


def compressed_to_tensor(
    fmt: str, data: Payload, config: ImageConfig | None = None, max_pixels: int = MAX_PIXELS
) -> np.ndarray:
    """A CompressedImage's fields to float32 (3, size, size) in [-1, 1] (see module doc).

    A JPEG is decoded at the smallest DCT scale (1/2, 1/4, 1/8) that keeps at least twice
    the model's size on each side (a 640 x 480 frame for 80 x 80: at 1/2, 320 x 240): 1.1
    instead of 3.2 ms a frame here, each input value within 0.017 (of the range 2) of
    full-size decoding after the resize, 0.0007 on average (the bundled bags' frames; up
    to 0.08 at a hard, saturated colour edge: test/stream/test_image.py). A frame too
    small for that is decoded whole.

    Raises:
        ImageTooLargeError, DecodeError: as :func:`compressed_array`.
    """
    config = config or ImageConfig()
    reduce = 1
    try:
        codec, width, height = compressed_size(data)
    except DecodeError:
        codec = ''  # compressed_array says what is wrong
    if codec == 'jpeg':
        while reduce < 8 and min(width, height) >= 2 * config.size * reduce * 2:
            reduce *= 2
    return array_to_tensor(compressed_array(fmt, data, max_pixels, reduce), config)


def array_to_tensor(img: np.ndarray, config: ImageConfig) -> np.ndarray:
    """An (height, width, 3) RGB uint8 / uint16 frame to float32 (3, size, size) in
    [-1, 1]: scaled, white balanced if configured, resized (see module doc)."""
    import cv2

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
