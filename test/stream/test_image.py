"""Image and CompressedImage fields to the (3, 80, 80) model input: every encoding
against a known image encoded here by hand, the size limit, and bad input."""

import struct
import tracemalloc

import numpy as np
import pytest

from eva_ros.errors import ConfigError, DecodeError
from eva_ros.stream.image import (
    MAX_PIXELS,
    ImageConfig,
    ImageTooLargeError,
    array_to_tensor,
    compressed_array,
    compressed_size,
    compressed_to_tensor,
    image_array,
    image_to_tensor,
)


def uniform(h, w, rgb, dtype=np.uint8):
    return np.broadcast_to(np.array(rgb, dtype=dtype), (h, w, 3)).copy()


def test_rgb8_uniform_known_answer():
    img = uniform(120, 160, (255, 0, 51))
    x = image_to_tensor('rgb8', 160, 120, 480, False, img.tobytes())
    assert x.shape == (3, 80, 80) and x.dtype == np.float32
    np.testing.assert_allclose(x[:, 40, 40], [1.0, -1.0, 2 * 51 / 255 - 1], atol=1e-6)


def test_bgr8_and_orientation():
    # Left half red, right half blue, given in BGR order.
    img = np.zeros((80, 160, 3), np.uint8)
    img[:, :80, 2] = 255  # B G R: red is the third byte
    img[:, 80:, 0] = 255
    x = image_to_tensor('bgr8', 160, 80, 480, False, img.tobytes())
    assert x[0, 10, 5] == 1.0 and x[2, 10, 5] == -1.0  # left: red
    assert x[0, 10, 75] == -1.0 and x[2, 10, 75] == 1.0  # right: blue


def test_mono8_repeated_on_channels():
    img = np.full((80, 80), 255, np.uint8)
    img[:40] = 0
    x = image_to_tensor('mono8', 80, 80, 80, False, img.tobytes())
    assert (x[:, :40] == -1).all() and (x[:, 40:] == 1).all()


@pytest.mark.parametrize('bits', [8, 16])
def test_bayer_rggb_uniform_known_answer(bits):
    # RGGB: R at (0, 0), G at (0, 1) and (1, 0), B at (1, 1). A uniform colour must
    # come back as that colour, in R, G, B order.
    dtype = np.uint8 if bits == 8 else np.uint16
    full = 255 if bits == 8 else 65535
    r, g, b = (0.8 * full, 0.4 * full, 0.2 * full)
    raw = np.zeros((120, 160), dtype)
    raw[0::2, 0::2] = r
    raw[0::2, 1::2] = g
    raw[1::2, 0::2] = g
    raw[1::2, 1::2] = b
    encoding = f'bayer_rggb{bits}'
    rgb = image_array(encoding, 160, 120, 160 * raw.itemsize, False, raw.tobytes())
    np.testing.assert_allclose(rgb[60, 80], [r, g, b], atol=1)
    x = image_to_tensor(encoding, 160, 120, 160 * raw.itemsize, False, raw.tobytes())
    np.testing.assert_allclose(x[:, 40, 40], [0.6, -0.2, -0.6], atol=1e-2)


@pytest.mark.parametrize('big', [False, True])
def test_rgb16_byte_order_and_bits(big):
    img = uniform(80, 80, (65535, 0, 32768), np.uint16)
    data = img.astype('>u2' if big else '<u2').tobytes()
    x = image_to_tensor('rgb16', 80, 80, 480, big, data)
    np.testing.assert_allclose(x[:, 0, 0], [1.0, -1.0, 2 * 32768 / 65535 - 1], atol=1e-5)
    # A 10-bit sensor in 16-bit containers: 1023 is full scale.
    img10 = uniform(80, 80, (1023, 0, 0), np.uint16)
    x = image_to_tensor('bgr16', 80, 80, 480, False, img10.tobytes(), ImageConfig(bits16=10))
    np.testing.assert_allclose(x[:, 0, 0], [-1.0, -1.0, 1.0], atol=1e-6)
    mono = img10[:, :, 0].tobytes()
    x = image_to_tensor('mono16', 80, 80, 160, False, mono, ImageConfig(bits16=10))
    assert (x == 1.0).all()


def test_row_padding_ignored():
    img = uniform(80, 80, (0, 255, 0))
    padded = np.zeros((80, 256), np.uint8)
    padded[:, 240:] = 255  # padding bytes: must not show
    padded[:, :240] = img.reshape(80, 240)
    x = image_to_tensor('rgb8', 80, 80, 256, False, padded.tobytes())
    assert (x[1] == 1.0).all() and (x[0] == -1.0).all() and (x[2] == -1.0).all()


def test_gray_world():
    img = uniform(80, 80, (200, 100, 50))
    x = image_to_tensor('rgb8', 80, 80, 240, False, img.tobytes(), ImageConfig(gray_world=True))
    assert np.ptp(x[:, 0, 0]) < 1e-5  # neutral


def test_errors_name_the_value():
    data = bytes(80 * 80 * 3)
    with pytest.raises(DecodeError, match="unsupported image encoding 'nv21'"):
        image_to_tensor('nv21', 80, 80, 160, False, bytes(80 * 160))
    with pytest.raises(DecodeError, match='image step 200 is less than width \\* pixel size = 240'):
        image_to_tensor('rgb8', 80, 80, 200, False, data)
    with pytest.raises(DecodeError, match='image data size 19199 does not match step \\* height'):
        image_to_tensor('rgb8', 80, 80, 240, False, data[:-1])
    with pytest.raises(DecodeError, match='image step 161 is not a multiple of 2'):
        image_to_tensor('mono16', 80, 80, 161, False, bytes(161 * 80))
    with pytest.raises(DecodeError, match='image size 0x80 is empty'):
        image_to_tensor('rgb8', 0, 80, 0, False, b'')
    with pytest.raises(ConfigError, match='image size 4 is out of 8..1024'):
        ImageConfig(size=4)
    with pytest.raises(ConfigError, match='bits16 4 is out of'):
        ImageConfig(bits16=4)
    with pytest.raises(ConfigError, match="image config keys .*'x'"):
        ImageConfig.from_dict({'x': 1})
    assert ImageConfig.from_dict(ImageConfig().to_dict()) == ImageConfig()


# -- every encoding against a known image -----------------------------------------------
def known_rgb(h=40, w=60, pairs=False):
    """R, G, B linear in x and y (so bilinear demosaicing is exact inside the frame);
    ``pairs``: each horizontal pixel pair one colour (so 4:2:2 chroma loses nothing)."""
    y, x = np.mgrid[0:h, 0:w]
    if pairs:
        x = x // 2 * 2
    return np.dstack([10 + 3 * x, 20 + 2 * y, 200 - x - y]).astype(np.uint8)


@pytest.mark.parametrize('bits', [8, 16])
@pytest.mark.parametrize('pattern', ['rggb', 'bggr', 'gbrg', 'grbg'])
def test_bayer_patterns_give_the_known_image(pattern, bits):
    """Each pixel keeps the channel its pattern letter names (top-left 2x2 block, row by
    row); demosaiced, the frame is the known one inside the 2-px border (bilinear)."""
    rgb = known_rgb()
    img = rgb.astype(np.uint16) * 257 if bits == 16 else rgb  # 255 -> 65535
    h, w = rgb.shape[:2]
    raw = np.zeros((h, w), img.dtype)
    for k, letter in enumerate(pattern):
        dy, dx = divmod(k, 2)
        raw[dy::2, dx::2] = img[dy::2, dx::2, 'rgb'.index(letter)]
    out = image_array(f'bayer_{pattern}{bits}', w, h, w * raw.itemsize, False, raw.tobytes())
    assert out.shape == (h, w, 3) and out.dtype == img.dtype
    np.testing.assert_array_equal(out[2:-2, 2:-2], img[2:-2, 2:-2])
    # the whole frame as the model sees it: the border pixels (up to 3 levels off, 0.024
    # in [-1, 1]) included
    x = image_to_tensor(f'bayer_{pattern}{bits}', w, h, w * raw.itemsize, False, raw.tobytes())
    want = image_to_tensor('rgb8', w, h, w * 3, False, rgb.tobytes())
    np.testing.assert_allclose(x, want, atol=0.025)


@pytest.mark.parametrize('encoding', ['rgba8', 'bgra8', 'rgba16', 'bgra16'])
def test_alpha_encodings_drop_alpha(encoding):
    rgb = known_rgb()
    h, w = rgb.shape[:2]
    img = rgb.astype(np.uint16) * 257 if encoding.endswith('16') else rgb
    alpha = np.full((h, w, 1), 7, img.dtype)  # anything: it must not show
    ordered = img if encoding.startswith('rgb') else img[:, :, ::-1]
    data = np.concatenate([ordered, alpha], axis=2)
    out = image_array(encoding, w, h, w * 4 * img.itemsize, False, data.tobytes())
    np.testing.assert_array_equal(out, img)


def _bt601(rgb):
    """Y, Cb, Cr of 8-bit RGB, BT.601 video range (Y 16-235, C 16-240), by the formulas."""
    r, g, b = (rgb[..., i].astype(np.float64) / 255 for i in range(3))
    y = 16 + 65.481 * r + 128.553 * g + 24.966 * b
    cb = 128 - 37.797 * r - 74.203 * g + 112.0 * b
    cr = 128 + 112.0 * r - 93.786 * g - 18.214 * b
    return (np.clip(np.round(v), 0, 255).astype(np.uint8) for v in (y, cb, cr))


@pytest.mark.parametrize('encoding', ['uyvy', 'yuv422', 'yuyv', 'yuv422_yuy2'])
def test_yuv422_gives_the_known_image(encoding):
    """4:2:2: one Cb and one Cr per pixel pair; UYVY bytes U Y0 V Y1, YUYV Y0 U Y1 V."""
    rgb = known_rgb(pairs=True)
    h, w = rgb.shape[:2]
    y, cb, cr = _bt601(rgb)
    packed = np.empty((h, w // 2, 4), np.uint8)
    first = encoding in ('uyvy', 'yuv422')
    packed[..., 0 if first else 1] = cb[:, 0::2]
    packed[..., 1 if first else 0] = y[:, 0::2]
    packed[..., 2 if first else 3] = cr[:, 0::2]
    packed[..., 3 if first else 2] = y[:, 1::2]
    out = image_array(encoding, w, h, w * 2, False, packed.tobytes())
    # the rounding of Y, Cb, Cr to bytes, times the conversion's gains (<= 2.02)
    np.testing.assert_allclose(out.astype(int), rgb.astype(int), atol=3)
    with pytest.raises(DecodeError, match=f'{encoding} image width 59 is odd'):
        image_array(encoding, 59, h, 118, False, bytes(118 * h))


# -- compressed frames ------------------------------------------------------------------
def _encode(ext, img_bgr, *args):
    import cv2

    ok, buf = cv2.imencode(ext, np.ascontiguousarray(img_bgr), list(args))
    assert ok
    return buf.tobytes()


def test_png_and_jpeg_give_the_known_image():
    """As compressed_image_transport writes them: OpenCV's encoder fed BGR ('rgb8; jpeg
    compressed bgr8'); PNG is lossless, JPEG (quality 95, 4:2:0) close."""
    import cv2

    rgb = known_rgb()
    h, w = rgb.shape[:2]
    bgr = rgb[:, :, ::-1]
    np.testing.assert_array_equal(
        compressed_array('rgb8; png compressed bgr8', _encode('.png', bgr)), rgb)
    jpeg = _encode('.jpg', bgr, cv2.IMWRITE_JPEG_QUALITY, 95)
    for fmt in ('rgb8; jpeg compressed bgr8', 'bgr8; jpeg compressed bgr8', 'jpeg'):
        out = compressed_array(fmt, jpeg)
        err = np.abs(out.astype(int) - rgb.astype(int))
        assert out.shape == (h, w, 3) and err.max() <= 8 and err.mean() < 1.5, (fmt, err.max())
    # a publisher that compressed RGB-ordered pixels says so: no swap then
    swapped = _encode('.png', rgb)
    np.testing.assert_array_equal(compressed_array('rgb8; png compressed rgb8', swapped), rgb)
    # mono, 16-bit, alpha
    mono = rgb[:, :, 1]
    np.testing.assert_array_equal(compressed_array('mono8; png compressed mono8',
                                                   _encode('.png', mono)),
                                  np.repeat(mono[:, :, None], 3, axis=2))
    deep = rgb.astype(np.uint16) * 257
    out = compressed_array('rgb16; png compressed bgr16', _encode('.png', deep[:, :, ::-1]))
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, deep)
    bgra = np.concatenate([bgr, np.full((h, w, 1), 9, np.uint8)], axis=2)
    np.testing.assert_array_equal(compressed_array('bgra8; png compressed bgra8',
                                                   _encode('.png', bgra)), rgb)
    # the model input: as from the raw frame
    want = image_to_tensor('rgb8', w, h, w * 3, False, rgb.tobytes())
    np.testing.assert_allclose(compressed_to_tensor('png', _encode('.png', bgr)), want,
                               atol=1e-6)
    np.testing.assert_allclose(compressed_to_tensor('jpeg', jpeg), want, atol=2 * 8 / 255)


def test_a_large_jpeg_is_decoded_at_a_reduced_scale():
    """compressed_array(reduce=k): libjpeg's DCT scaling, (ceil(h / k), ceil(w / k));
    compressed_to_tensor picks the smallest scale keeping twice the model's size, and the
    input it gives stays within a little of the full decode's; PNG, and a JPEG too small
    for a scale, are decoded whole."""
    import cv2

    rng = np.random.default_rng(3)
    # a camera-like frame: smooth shading, an edge, sensor noise
    yy, xx = np.mgrid[0:481, 0:642]
    base = 60 + 120 * (xx / 642.0)[..., None] * np.array([1.0, 0.8, 0.6])
    base[(xx - 300) ** 2 + (yy - 200) ** 2 < 60 ** 2] = (230, 200, 40)
    rgb = np.clip(base + rng.normal(0, 4, base.shape), 0, 255).astype(np.uint8)
    jpeg = _encode('.jpg', rgb[:, :, ::-1], cv2.IMWRITE_JPEG_QUALITY, 90)
    fmt = 'rgb8; jpeg compressed bgr8'
    full = compressed_array(fmt, jpeg)
    assert full.shape == (481, 642, 3)
    for k in (2, 4, 8):
        small = compressed_array(fmt, jpeg, reduce=k)
        assert small.shape == (-(-481 // k), -(-642 // k), 3) and small.dtype == np.uint8
        # colour order restored at every scale: the disc is yellow
        centre = small[200 // k, 300 // k]
        assert (centre[:2] > (180, 150)).all() and centre[2] < 100
    with pytest.raises(ValueError, match='reduce 3 must be 1, 2, 4 or 8'):
        compressed_array(fmt, jpeg, reduce=3)
    config = ImageConfig(size=80)
    want = array_to_tensor(full, config)
    got = compressed_to_tensor(fmt, jpeg, config)  # 481 x 642: at 1/2 (241 x 321)
    # (up to 0.08 at the disc's hard, saturated edge: chroma at a quarter of the pixels)
    assert np.abs(got - want).max() < 0.1 and np.abs(got - want).mean() < 0.002
    assert not np.array_equal(got, want)  # it did take the reduced path
    # too small to reduce (a side under 4x the model's): the full decode's input exactly
    tiny = _encode('.jpg', rgb[:300, :300, ::-1], cv2.IMWRITE_JPEG_QUALITY, 90)
    np.testing.assert_array_equal(compressed_to_tensor(fmt, tiny, config),
                                  array_to_tensor(compressed_array(fmt, tiny), config))
    # PNG ignores reduce
    png = _encode('.png', rgb[:, :, ::-1])
    np.testing.assert_array_equal(compressed_array(fmt, png, reduce=4), rgb)


def _jpeg_header(width, height, marker=0xC0):
    """SOI, an APP0 (JFIF) segment, a frame header: what a JPEG starts with."""
    app0 = b'\xff\xe0' + struct.pack('>H', 16) + b'JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00'
    sof = bytes((0xFF, marker)) + struct.pack('>HBHHB', 11, 8, height, width, 1) + b'\x01\x11\x00'
    return b'\xff\xd8' + app0 + sof


def test_compressed_size_from_the_header_alone():
    rgb = known_rgb()
    assert compressed_size(_encode('.png', rgb)) == ('png', 60, 40)
    assert compressed_size(_encode('.jpg', rgb)) == ('jpeg', 60, 40)
    # hand-made headers, nothing to decode after them: the sizes they state
    png = b'\x89PNG\r\n\x1a\n' + struct.pack('>I', 13) + b'IHDR' + struct.pack('>II', 4000, 3000)
    assert compressed_size(png + bytes(5)) == ('png', 4000, 3000)
    assert compressed_size(_jpeg_header(4000, 3000)) == ('jpeg', 4000, 3000)
    assert compressed_size(_jpeg_header(641, 479, marker=0xC2)) == ('jpeg', 641, 479)  # progressive
    with pytest.raises(DecodeError, match="neither JPEG nor PNG \\(starts with '474946"):
        compressed_size(b'GIF89a..')
    with pytest.raises(DecodeError, match='PNG of 10 bytes has no IHDR header'):
        compressed_size(png[:10])
    with pytest.raises(DecodeError, match='JPEG frame header says 0x3000'):
        compressed_size(_jpeg_header(0, 3000))
    with pytest.raises(DecodeError, match='JPEG of 2 bytes has no frame header'):
        compressed_size(b'\xff\xd8')
    with pytest.raises(DecodeError, match='JPEG of 5002 bytes has no frame header in its '
                                          'first 4096 markers'):
        compressed_size(b'\xff\xd8' + b'\xff' * 5000)  # fill bytes: bounded work


def test_bad_compressed_data_raises_decode_error_naming_it():
    rgb = known_rgb()
    png = bytearray(_encode('.png', rgb))
    png[60] ^= 0xFF  # inside the image data: the PNG decoder refuses it
    with pytest.raises(DecodeError, match='png image of 2016 bytes \\(60x40\\) does not decode'):
        compressed_array('png', bytes(png))
    jpeg = _encode('.jpg', rgb)
    with pytest.raises(DecodeError, match='jpeg image of 300 bytes \\(60x40\\) does not decode'):
        compressed_array('jpeg', jpeg[:300])
    with pytest.raises(DecodeError, match='compressed image data is empty'):
        compressed_array('jpeg', b'')
    with pytest.raises(DecodeError, match="format '16UC1; compressedDepth png' is a depth"):
        compressed_array('16UC1; compressedDepth png', _encode('.png', rgb))
    with pytest.raises(DecodeError, match='neither JPEG nor PNG'):
        compressed_array('jpeg', np.random.default_rng(0).integers(0, 256, 500, np.uint8))


# -- the size limit ---------------------------------------------------------------------
def test_oversized_frames_are_refused_from_the_header_before_any_conversion():
    """A 4000x3000 frame (12 M pixels, over the default 2^23) is refused before anything
    is converted (converting it allocates ~190 MB, decoding it as PNG ~180 MB; measured
    by tracemalloc, not by the clock: the machines are shared), raw or compressed; so is
    a header that states a size its data cannot hold."""
    assert MAX_PIXELS == 2**23 > 3280 * 2464  # above the IMX219, below 4000x3000
    big = bytes(4000 * 3000)
    tracemalloc.start()
    with pytest.raises(ImageTooLargeError, match='image size 4000x3000 \\(12000000 pixels\\) '
                                                 'is over the limit of 8388608 pixels'):
        image_to_tensor('mono8', 4000, 3000, 4000, False, big)
    assert tracemalloc.get_traced_memory()[1] < 1_000_000  # peak bytes
    with pytest.raises(ImageTooLargeError, match='4294967295x4294967295'):
        image_array('rgb8', 2**32 - 1, 2**32 - 1, 0, False, b'')
    # data more than any frame of the limit holds (a huge step): refused before reshaping
    with pytest.raises(ImageTooLargeError, match='image data of 1000 bytes is over the 800 '
                                                 'bytes of a frame of 100 pixels'):
        image_array('mono8', 10, 10, 100, False, bytes(1000), max_pixels=100)
    image_array('mono8', 10, 10, 10, False, bytes(100), max_pixels=100)  # at the limit: fine
    # compressed: by the size in its header, decoding nothing
    png = _encode('.png', np.zeros((3000, 4000), np.uint8))  # a real one, 16 kB
    tracemalloc.reset_peak()
    with pytest.raises(ImageTooLargeError, match='jpeg image size 4000x3000'):
        compressed_array('jpeg', _jpeg_header(4000, 3000))
    with pytest.raises(ImageTooLargeError, match='png image size 4000x3000'):
        compressed_to_tensor('png', png)
    assert tracemalloc.get_traced_memory()[1] - len(png) < 1_000_000
    tracemalloc.stop()
    with pytest.raises(ImageTooLargeError, match='compressed image data of 801 bytes'):
        compressed_array('png', bytes(801), max_pixels=100)
    assert issubclass(ImageTooLargeError, DecodeError)


def test_input_counts_oversized_and_bad_frames_apart_and_goes_on():
    """EventInput: an oversized frame is counted in oversized_images (not bad_images),
    logged once per interval naming its size; bad compressed bytes in bad_images; good
    frames after them are converted."""
    from eva_ros.stream.input import EventInput, InputParams

    log, now = [], [0.0]
    inp = EventInput(params=InputParams(use_images=True), log=log.append,
                     clock=lambda: now[0])
    big = bytes(4000 * 3000)
    for k in range(3):
        assert inp.push_image(k * 10**7, 'mono8', 4000, 3000, 4000, False, big) == []
    assert (inp.stats.oversized_images, inp.stats.bad_images, inp.stats.images) == (3, 0, 0)
    assert len(log) == 1 and '/camera/image_raw: dropped image stamped 0: image size ' \
        '4000x3000 (12000000 pixels) is over the limit of 8388608 pixels' in log[0]
    now[0] = 10.0  # the next interval: logged again, with the count suppressed
    inp.push_image(4 * 10**7, 'mono8', 4000, 3000, 4000, False, big)
    assert len(log) == 2 and log[1].endswith('(2 similar suppressed)')
    inp.push_compressed_image(5 * 10**7, 'jpeg', b'\xff\xd8 not a marker')
    assert inp.stats.bad_images == 1 and 'JPEG marker expected at byte 2' in log[-1]
    rgb = known_rgb()
    inp.push_image(6 * 10**7, 'rgb8', 60, 40, 180, False, rgb.tobytes())
    inp.push_compressed_image(7 * 10**7, 'png', _encode('.png', rgb[:, :, ::-1]))
    assert (inp.stats.images, inp.stats.oversized_images, inp.stats.bad_images) == (2, 4, 1)
    # a smaller limit, from the parameters
    small = EventInput(params=InputParams(use_images=True, max_image_pixels=1000))
    small.push_image(0, 'rgb8', 60, 40, 180, False, rgb.tobytes())
    assert small.stats.oversized_images == 1
    with pytest.raises(ConfigError, match='max_image_pixels 0 must be >= 1'):
        InputParams(max_image_pixels=0)
