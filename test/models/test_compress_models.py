"""CompressionSpec strings and the compressed-model builder."""

import dataclasses

import pytest
import torch
from torch import nn

from eva_ros.errors import ConfigError
from eva_ros.models.build import build_model
from eva_ros.models.compress import quantizers as q
from eva_ros.models.compress.layers import QuantConv2d, QuantLinear
from eva_ros.models.compress.models import compress_model, initialise_quantizers
from eva_ros.models.config import ModelConfig
from eva_ros.models.nets import SingleNet
from eva_ros.models.spec import CompressionSpec, parse_compression

SMALL = ModelConfig(channels=(4, 4, 4, 4, 4, 4), hidden=8, embed=4)


@pytest.mark.parametrize(('text', 'method', 'bits', 'keep', 'canonical'), [
    ('lsq+:4', 'lsq+', 4, True, 'lsq+:4'),
    ('LSQ+:8', 'lsq+', 8, True, 'lsq+:8'),
    ('lsq+:2:all', 'lsq+', 2, False, 'lsq+:2:all'),
    ('dorefa:3', 'dorefa', 3, True, 'dorefa:3'),
    ('dorefa:1', 'dorefa', 1, True, 'binary:dorefa'),
    ('binary:irnet', 'irnet', 1, True, 'binary:irnet'),
    ('binary:irnet*:all', 'irnet*', 1, False, 'binary:irnet*:all'),
    ('binary:reactnet', 'reactnet', 1, True, 'binary:reactnet'),
])
def test_parse_and_string_form(text, method, bits, keep, canonical):
    spec = CompressionSpec.parse(text)
    assert (spec.method, spec.bits, spec.keep_first_last) == (method, bits, keep)
    assert str(spec) == canonical
    assert CompressionSpec.parse(str(spec)) == spec


def test_layer_bits_first_last():
    spec = CompressionSpec('lsq+', 3)
    assert (spec.layer_bits(True), spec.layer_bits(False)) == (8, 3)
    assert CompressionSpec('lsq+', 3, keep_first_last=False).layer_bits(True) == 3


@pytest.mark.parametrize(('text', 'message'), [
    ('lsq+', r"compression 'lsq\+' is not METHOD:BITS or binary:METHOD"),
    ('lsq+:4:none', r"compression 'lsq\+:4:none' is not METHOD:BITS"),
    ('lsq+:four', r"compression 'lsq\+:four': bits 'four' is not an integer"),
    ('int:4', r"unknown compression method 'int'"),
    ('lsq+:1', r"'lsq\+' has no binary form"),
    ('irnet:4', r"'irnet' is a binary method \(bits=1\), got bits=4"),
    ('lsq+:9', 'bits must be 1 or 2 to 8, got 9'),
    ('binary:xnor', "unknown compression method 'xnor'"),
])
def test_parse_errors(text, message):
    with pytest.raises(ConfigError, match=message):
        CompressionSpec.parse(text)


def test_bits_type_error():
    with pytest.raises(ConfigError, match="bits must be an int, got '4'"):
        CompressionSpec('lsq+', '4')


def test_from_flags():
    assert CompressionSpec.from_flags(quant='lsq+:4') == CompressionSpec('lsq+', 4)
    assert CompressionSpec.from_flags(binary='irnet') == CompressionSpec('irnet', 1)
    assert CompressionSpec.from_flags(binary='binary:reactnet:all') == \
        CompressionSpec('reactnet', 1, False)
    assert CompressionSpec.from_flags() is None
    assert parse_compression('') is None
    with pytest.raises(ConfigError, match="give --quant or --binary, not both"):
        CompressionSpec.from_flags(quant='lsq+:4', binary='irnet')


def test_builder_quantizes_weights_and_activations_everywhere():
    net = compress_model(SingleNet(SMALL), 'lsq+:4')
    layers = [m for m in net.modules() if isinstance(m, nn.Conv2d | nn.Linear)]
    assert len(layers) == 9 and all(isinstance(m, QuantConv2d | QuantLinear) for m in layers)
    assert [m.bits for m in layers] == [8, 4, 4, 4, 4, 4, 4, 4, 8]
    for m in layers:  # weights AND activations
        assert isinstance(m.weight_quant, q.LsqPlusQuantizer) and m.weight_quant.kind == 'weight'
        assert isinstance(m.act_quant, q.LsqPlusQuantizer) and m.act_quant.kind == 'activation'


def test_builder_shares_float_weights_and_keeps_names():
    float_net = SingleNet(SMALL)
    names = set(float_net.state_dict())
    weight = float_net.encoder.features[0].weight
    net = compress_model(float_net, 'binary:irnet')
    assert net.encoder.features[0].weight is weight
    assert names <= set(net.state_dict())
    assert isinstance(net.encoder.features[5].act_quant, q.EdeSign)
    assert net.encoder.features[0].bits == 8  # first layer kept at 8 bits (LSQ+)
    assert isinstance(net.encoder.features[0].weight_quant, q.LsqPlusQuantizer)


def test_reactnet_replaces_leaky_relu_by_rprelu():
    net = compress_model(SingleNet(SMALL), 'binary:reactnet:all')
    assert not any(isinstance(m, nn.LeakyReLU) for m in net.modules())
    act = net.encoder.features[2]
    assert isinstance(act, q.RPReLU) and act.beta.numel() == 4
    assert float(act.beta[0].detach()) == SMALL.negative_slope
    assert isinstance(net.encoder.features[0].act_quant, q.RSign)  # ':all': first is binary


@pytest.mark.parametrize('text', ['lsq+:3', 'dorefa:2', 'binary:dorefa', 'binary:irnet',
                                  'binary:irnet*', 'binary:reactnet'])
def test_compressed_net_trains(text):
    torch.manual_seed(0)
    net = compress_model(SingleNet(SMALL), text).train()
    q.set_epoch(net, 1, 4)
    net(torch.rand(2, 1, 80, 80) * 2 - 1).pow(2).mean().backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None]
    assert not missing


def test_builder_errors():
    net = compress_model(SingleNet(SMALL), 'lsq+:4')
    with pytest.raises(ConfigError, match='SingleNet is already compressed'):
        compress_model(net, 'lsq+:4')
    with pytest.raises(ConfigError, match='ReLU has no Conv2d or Linear layer to compress'):
        compress_model(nn.ReLU(), 'lsq+:4')
    leaky_first = nn.Sequential(nn.LeakyReLU(0.1), nn.Conv2d(1, 4, 3))
    with pytest.raises(ConfigError, match='^0: a LeakyReLU before any Conv2d or Linear layer '
                                          'has no channel count for its RPReLU$'):
        compress_model(leaky_first, 'binary:reactnet')


def test_build_model_builds_the_compressed_network_of_a_config():
    net = build_model(dataclasses.replace(SMALL, compression='lsq+:4'))
    assert isinstance(net, SingleNet) and isinstance(net.encoder.features[0], QuantConv2d)
    assert not any(isinstance(m, QuantConv2d) for m in build_model(SMALL).modules())


def test_initialise_quantizers_runs_just_enough_batches():
    torch.manual_seed(0)
    net = compress_model(SingleNet(SMALL), 'lsq+:4').eval()
    batches = [(torch.rand(2, 1, 80, 80) * 2 - 1,) for _ in range(9)]
    assert initialise_quantizers(net, batches) == 4  # activation quantizers: 4 batches
    assert not net.training  # mode restored
    counts = {int(m.init_count) for m in net.modules() if isinstance(m, q.LsqPlusQuantizer)}
    assert counts == {1, 4}  # weights once, activations over 4 batches
    assert initialise_quantizers(net, batches) == 0
    assert initialise_quantizers(compress_model(SingleNet(SMALL), 'binary:irnet:all'), batches) == 0
