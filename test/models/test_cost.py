"""Cost accounting on a small network worked out by hand, and the ``eva_ros cost`` command."""

import json

import pytest
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from eva_ros.errors import ConfigError
from eva_ros.models.compress.models import compress_model
from eva_ros.models.cost import main, model_cost

# Conv2d(1, 2, 3) on 1x5x5 -> 2x3x3: 18 outputs x 9 MACs = 162 MACs
# Linear(18, 4): 72 MACs;  Linear(4, 1): 4 MACs
INPUT = (torch.zeros(1, 1, 5, 5),)


def tiny():
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(1, 2, 3), nn.BatchNorm2d(2), nn.LeakyReLU(0.1), nn.Flatten(),
                         nn.Linear(18, 4), nn.LeakyReLU(0.1), nn.Linear(4, 1))


def test_float_network():
    cost = model_cost(tiny(), INPUT)
    assert [lc.macs for lc in cost.layers] == [162, 72, 4]
    assert cost.flops == 2 * (162 + 72 + 4) == 476
    assert (cost.int8_ops, cost.int4_ops, cost.bops) == (0, 0, 0)
    assert cost.ops == 476
    # parameters: conv 18 + 2, BN 2 + 2, linear 72 + 4, linear 4 + 1
    assert cost.params == 105
    # memory, all 32-bit: the 105 parameters + BN running mean and var (2 + 2)
    assert cost.memory_bytes == 4 * 109
    with FlopCounterMode(display=False) as counter:
        tiny()(*INPUT)
    assert counter.get_total_flops() == cost.flops


def test_lsq_4bit_keeps_first_and_last_at_8():
    cost = model_cost(compress_model(tiny(), 'lsq+:4'), INPUT)
    assert [lc.bits for lc in cost.layers] == [8, 4, 8]
    assert cost.int8_ops == 2 * (162 + 4) == 332
    assert cost.int4_ops == 2 * 72 == 144
    assert (cost.flops, cost.bops) == (0, 0)
    assert cost.ops == 332 / 4 + 144 / 8 == 101
    # + 3 quantizer parameters per layer (weight s; activation s and beta)
    assert cost.params == 105 + 9
    # conv: 18 weights x 8 bit = 18 B, bias 8 B, quantizers 12 B; BN 8 floats = 32 B
    # linear 18->4: 72 x 4 bit = 36 B, bias 16 B, quantizers 12 B
    # linear 4->1: 4 x 8 bit = 4 B, bias 4 B, quantizers 12 B
    assert cost.memory_bytes == 18 + 8 + 12 + 32 + 36 + 16 + 12 + 4 + 4 + 12 == 154


def test_all_layers_at_2_bits_are_binary_ops():
    cost = model_cost(compress_model(tiny(), 'lsq+:2:all'), INPUT)
    assert [lc.bits for lc in cost.layers] == [2, 2, 2]
    assert cost.bops == 2 * 238 * 2 * 2 == 1904  # a 2-bit MAC is four binary MACs
    assert cost.ops == 1904 / 64


def test_binary_irnet():
    cost = model_cost(compress_model(tiny(), 'binary:irnet'), INPUT)
    assert [lc.bits for lc in cost.layers] == [8, 1, 8]
    assert cost.bops == 2 * 72
    assert cost.int8_ops == 332
    assert cost.ops == 144 / 64 + 332 / 4 == 85.25
    assert cost.params == 105 + 6  # IR-Net layers have no learned quantizer parameters
    # conv and last linear as above (38 + 20 B), BN 32 B;
    # binary linear: 72 bits = 9 B, bias 16 B, 4 per-channel scales 16 B
    assert cost.memory_bytes == 38 + 32 + 9 + 16 + 16 + 20 == 131


def test_binary_reactnet_counts_rsign_and_rprelu():
    cost = model_cost(compress_model(tiny(), 'binary:reactnet'), INPUT)
    # RSign alpha on the 18 inputs of the binary linear; RPReLU (3 x channels) replaces
    # both LeakyReLUs: 3 x 2 after the conv, 3 x 4 after the linear
    assert cost.params == 105 + 3 + 18 + 3 + 6 + 12
    assert cost.memory_bytes == 131 + 4 * (18 + 6 + 12)


def test_no_layer_error():
    with pytest.raises(ConfigError, match='ReLU has no Conv2d or Linear layer to count'):
        model_cost(nn.ReLU(), INPUT)


def test_command_prints_table_and_json(capsys):
    assert main(['--spec', '', '--spec', 'binary:irnet']) == 0
    out = capsys.readouterr().out
    assert 'float' in out and 'binary:irnet' in out
    assert main(['--spec', 'lsq+:4', '--json']) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row['label'] == 'lsq+:4'
    assert row['ops'] == row['int8_ops'] / 4 + row['int4_ops'] / 8


def test_command_error_is_one_line(capsys):
    assert main(['--spec', 'lsq+:9']) == 2
    assert capsys.readouterr().err == 'eva_ros cost: bits must be 1 or 2 to 8, got 9\n'
