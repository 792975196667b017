"""The paper's networks: layer list, shapes, parameter counts and FLOPs (paper.md)."""

import math

import pytest
import torch
from torch import nn

from eva_ros.errors import ConfigError
from eva_ros.models.build import build_model
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.models.nets import (
    FusionNet,
    SelfAttention,
    count_flops,
    count_parameters,
    example_inputs,
)


def _conv(cin, cout):
    return cin * cout * 9 + cout


def _hand_params(cin):
    """Parameters of one branch, worked out from the layer list of paper.md."""
    chans = [cin, 48, 56, 64, 72, 84, 96]
    conv = sum(_conv(a, b) for a, b in zip(chans, chans[1:]))
    bn = sum(2 * c for c in chans[1:])
    fc = (384 * 128 + 128) + (128 * 16 + 16)
    return conv + bn + fc


def test_parameter_counts_match_the_paper():
    evs = count_parameters(build_model(ModelConfig(modality='evs')))
    rgb = count_parameters(build_model(ModelConfig(modality='rgb')))
    fusion = count_parameters(build_model(ModelConfig(modality='fusion')))
    assert evs == _hand_params(1) + 16 * 3 + 3 == 278_015
    assert rgb == _hand_params(3) + 51 == 278_879
    assert fusion == _hand_params(1) + _hand_params(3) + 3 * (16 * 16 + 16) + 32 * 3 + 3
    # the paper: about 278k / 279k / 558k
    assert round(evs, -3) == 278_000 and round(rgb, -3) == 279_000
    assert round(fusion, -3) == 558_000


def test_flops_match_the_paper():
    evs_cfg, fus_cfg = ModelConfig(modality='evs'), ModelConfig(modality='fusion')
    evs = count_flops(build_model(evs_cfg), evs_cfg)
    fusion = count_flops(build_model(fus_cfg), fus_cfg)
    # hand count of the conv MACs: sizes 78, 37, 35, 15, 13, 4 (paper.md)
    macs = (78**2 * 48 * 9 + 37**2 * 56 * 48 * 9 + 35**2 * 64 * 56 * 9 + 15**2 * 72 * 64 * 9
            + 13**2 * 84 * 72 * 9 + 4**2 * 96 * 84 * 9 + 384 * 128 + 128 * 16 + 16 * 3)
    assert evs == 2 * macs
    assert evs / 1e9 == pytest.approx(0.19, abs=0.005)
    assert fusion / 1e9 == pytest.approx(0.39, abs=0.005)
    assert fusion / evs - 1 == pytest.approx(1.05, abs=0.02)  # "+105% FLOPs"


def test_layer_list_and_feature_sizes():
    cfg = ModelConfig(modality='evs')
    model = build_model(cfg)
    sizes = []
    x = torch.zeros(1, 1, 80, 80)
    for layer in model.encoder.features:
        x = layer(x)
        if isinstance(layer, (nn.Conv2d, nn.AvgPool2d)):
            sizes.append(x.shape[-1])
    assert sizes == [78, 39, 37, 35, 17, 15, 13, 6, 4, 2]
    convs = [m for m in model.encoder.features if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [48, 56, 64, 72, 84, 96]
    assert all(c.padding == (0, 0) and c.stride == (1, 1) for c in convs)
    slopes = {m.negative_slope for m in model.modules() if isinstance(m, nn.LeakyReLU)}
    assert slopes == {0.1015625}
    assert sum(isinstance(m, nn.Dropout) for m in model.encoder.features) == 6


@pytest.mark.parametrize('modality', ['evs', 'rgb', 'fusion'])
@pytest.mark.parametrize('k', [1, 2])
def test_output_shape(modality, k):
    cfg = ModelConfig(modality=modality, windows_stacked=k)
    model = build_model(cfg).eval()
    out = model(*example_inputs(cfg, batch=3))
    assert out.shape == (3, 3)
    assert [example_inputs(cfg)[i].shape[1] for i in range(len(cfg.input_names))] == [
        {'events': k, 'rgb': 3 * k}[n] for n in cfg.input_names]


def test_attention_scales_by_token_width_not_token_count():
    torch.manual_seed(0)
    att = SelfAttention(16)
    tokens = torch.randn(2, 2, 16)
    q, k, v = att.q(tokens), att.k(tokens), att.v(tokens)
    want = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(16), -1) @ v
    torch.testing.assert_close(att(tokens), want)
    wrong = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(2), -1) @ v
    assert not torch.allclose(att(tokens), wrong)


def test_fusion_token_order_is_rgb_then_events():
    torch.manual_seed(0)
    cfg = ModelConfig(modality='fusion', dropout=0.0)
    model = build_model(cfg).eval()
    assert isinstance(model, FusionNet)
    ev, rgb = example_inputs(cfg, batch=2)
    ev.uniform_(-1, 1)
    rgb.uniform_(-1, 1)
    tokens = torch.stack([model.rgb_encoder(rgb), model.event_encoder(ev)], 1)
    want = model.out(model.attention(tokens).flatten(1))
    torch.testing.assert_close(model(ev, rgb), want)


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown modality 'ir'"):
        ModelConfig(modality='ir')
    with pytest.raises(ConfigError, match='windows_stacked must be 1 or 2, got 3'):
        ModelConfig(windows_stacked=3)
    with pytest.raises(ConfigError, match=r'window_us 0 is out of range \[1, 1000000\]'):
        ModelConfig(window_us=0)
    with pytest.raises(ConfigError, match=r'dropout must be in \[0, 1\)'):
        ModelConfig(dropout=1.0)
    with pytest.raises(ConfigError, match='in_size 20 is too small'):
        ModelConfig(in_size=20)
    with pytest.raises(ConfigError, match='pool_after .* names a block that does not exist'):
        ModelConfig(pool_after=(7,))
    with pytest.raises(ConfigError, match=r"unknown fields \['colour'\]"):
        ModelConfig.from_dict({**ModelConfig().to_dict(), 'colour': 1})
    d = ModelConfig().to_dict()
    del d['modality']
    with pytest.raises(ConfigError, match=r"lacks fields \['modality'\]"):
        ModelConfig.from_dict(d)
    with pytest.raises(ConfigError, match="range of 'ttc' is empty"):
        TargetNorm(low=(0, 0, 1), high=(1, 1, 1))


def test_config_round_trip_and_name():
    cfg = ModelConfig(modality='fusion', windows_stacked=2, event_scaling='clip:10')
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.name == 'fusion-25Hz'
    assert ModelConfig().name == 'evs-50Hz'


def test_target_norm_known_values():
    norm = TargetNorm(low=(-1.0, -2.0, 0.0), high=(1.0, 2.0, 1.0))
    x = torch.tensor([[0.5, -2.0, 1.0]])
    torch.testing.assert_close(norm.normalise(x), torch.tensor([[0.5, -1.0, 1.0]]))
    torch.testing.assert_close(norm.denormalise(norm.normalise(x)), x)
    import numpy as np

    np.testing.assert_allclose(norm.denormalise(np.array([0.0, 0.0, 0.0])), [0.0, 0.0, 0.5])
    fitted = TargetNorm.from_targets([[0, 0, 0], [1, 2, 4]], margin=0.0)
    assert fitted.low == (0, 0, 0) and fitted.high == (1, 2, 4)


def test_dropout_semantics():
    from eva_ros.models.nets import Dropout

    torch.manual_seed(0)
    drop = Dropout(0.5)
    x = torch.ones(8, 16, 20, 20).contiguous(memory_format=torch.channels_last)
    x.requires_grad_(True)
    y = drop(x)
    assert set(y.unique().tolist()) == {0.0, 2.0}  # survivors scaled by 1 / (1 - p)
    assert (y == 0).float().mean().item() == pytest.approx(0.5, abs=0.01)
    y.sum().backward()
    torch.testing.assert_close(x.grad, y.detach())  # gradient flows through kept elements
    # the mask is independent per element, also along channels in channels-last layout
    assert not torch.equal(y[0, 0], y[0, 1])
    drop.eval()
    assert drop(x) is x
    assert Dropout(0.2).train()(torch.ones(100_000)).eq(0).float().mean().item() == \
        pytest.approx(51 / 256, abs=0.01)  # p rounded to a multiple of 1/256
