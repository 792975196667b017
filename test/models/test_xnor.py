"""Bit-packed XNOR-popcount convolution equals the float convolution of the signs."""

import numpy as np
import pytest
import torch

from eva_ros.errors import ConfigError
from eva_ros.models.compress import xnor


@pytest.mark.parametrize(('c', 'o', 'h', 'w'), [(5, 3, 6, 7), (64, 4, 5, 5), (70, 9, 4, 6)])
def test_equals_conv_of_signs(rng, c, o, h, w):
    x = rng.standard_normal((c, h, w)).astype(np.float32)
    x[0, 0, 0] = 0.0  # sign(0) = +1
    wt = rng.standard_normal((o, c, 3, 3)).astype(np.float32)
    sx, sw = (torch.from_numpy(np.where(v >= 0, 1.0, -1.0).astype(np.float32)) for v in (x, wt))
    want = torch.nn.functional.conv2d(sx[None], sw)[0].numpy().astype(np.int32)
    got = xnor.xnor_conv2d(xnor.pack_activations(x), xnor.pack_weights(wt), c, (3, 3))
    np.testing.assert_array_equal(got, want)


def test_packing_known_answer():
    x = np.array([[[1.0]], [[-1.0]], [[0.0]]], np.float32)  # C=3, 1x1: bits 0 and 2 set
    assert xnor.pack_activations(x)[0, 0, 0] == 0b101
    assert xnor.words_for(64) == 1 and xnor.words_for(65) == 2


def test_errors():
    with pytest.raises(ConfigError, match=r'needs \(C, H, W\), got shape \(2, 2\)'):
        xnor.pack_activations(np.zeros((2, 2), np.float32))
    with pytest.raises(ConfigError, match=r'pack_activations out must be uint64 \(1, 1, 1\)'):
        xnor.pack_activations(np.zeros((1, 1, 1), np.float32), np.zeros((1, 1, 1), np.int64))
    with pytest.raises(ConfigError, match=r'pack_weights needs \(O, C, kh, kw\)'):
        xnor.pack_weights(np.zeros((2, 2, 2), np.float32))
    a = xnor.pack_activations(np.zeros((3, 4, 4), np.float32))
    with pytest.raises(ConfigError, match='packed shapes do not fit'):
        xnor.xnor_conv2d(a, np.zeros((4, 2), np.uint64), 3, (3, 3))
