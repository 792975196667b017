"""Image message fields to the (3, 80, 80) model input."""

import numpy as np
import pytest

from eva_ros.errors import ConfigError, DecodeError
from eva_ros.stream.image import ImageConfig, image_array, image_to_tensor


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
    with pytest.raises(DecodeError, match="unsupported image encoding 'yuv422'"):
        image_to_tensor('yuv422', 80, 80, 160, False, bytes(80 * 160))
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
