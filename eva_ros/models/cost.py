"""``eva_ros cost``: parameters, memory, FLOPs, INT8/INT4 OPs, BOPs and OPs of models.

The paper's figure of merit: OPs = BOPs/64 + INT4_OPs/8 + INT8_OPs/4 + FLOPs.

Counting rules (batch 1, one forward pass):

- Only the multiply-accumulates of convolutions and linear layers are counted, as
  ``torch.utils.flop_counter`` and the paper's FLOP figures do (batch norm, activations,
  pooling, quantizer arithmetic are not).
- Every count is 2 operations per MAC (a multiply and an add; for a binary layer an
  XNOR and a popcount-accumulate), so that FLOPs match ``eva_ros model-info`` and a
  binary MAC costs 1/64 of a float MAC in OPs, as the formula intends. A layer with
  weights and activations at b bits goes to: FLOPs (float, 32 bits), INT8_OPs (5 to
  8 bits: runs on 8-bit integer units), INT4_OPs (3 or 4 bits), BOPs (1 or 2 bits:
  2 * MACs * b_w * b_a, a 2-bit MAC being four binary ones).
- Memory (bytes) = sum over inference tensors of elements * bit width / 8: conv and
  linear weights at their bit width; biases, batch-norm parameters and running
  statistics, quantizer scales and offsets, RSign/RPReLU parameters and the binary
  weight scales (one per output channel; one per tensor for DoReFa) at 32 bits.
  Training-only buffers (initialisation counters and ranges) are not counted.
- Parameters: trainable parameters, quantizer parameters included.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.models.config import ModelConfig
from eva_ros.models.spec import parse_compression

if TYPE_CHECKING:
    import torch
    from torch import nn

DEFAULT_SPECS = ('', 'lsq+:8', 'lsq+:6', 'lsq+:4', 'lsq+:3', 'lsq+:2', 'binary:dorefa',
                 'binary:irnet', 'binary:irnet*', 'binary:reactnet')
TRAINING_BUFFERS = ('num_batches_tracked', 'init_count', 'seen_min', 'seen_max')


@dataclass(frozen=True)
class LayerCost:
    """One convolution or linear layer: MACs at batch 1 and its bit width (32: float)."""

    name: str
    macs: int
    bits: int

    @property
    def bucket(self) -> str:
        """'flops', 'int8_ops', 'int4_ops' or 'bops'."""
        if self.bits > 8:
            return 'flops'
        if self.bits >= 5:
            return 'int8_ops'
        if self.bits >= 3:
            return 'int4_ops'
        return 'bops'

    @property
    def ops(self) -> int:
        """Operations in this layer's bucket: 2 per MAC (times b_w b_a for BOPs)."""
        return 2 * self.macs * (self.bits * self.bits if self.bucket == 'bops' else 1)


@dataclass(frozen=True)
class ModelCost:
    """Cost of one model (see the module docstring for the rules)."""

    label: str
    params: int
    memory_bytes: float
    flops: int = 0
    int8_ops: int = 0
    int4_ops: int = 0
    bops: int = 0
    layers: tuple[LayerCost, ...] = field(default=(), repr=False)

    @property
    def ops(self) -> float:
        """OPs = BOPs/64 + INT4_OPs/8 + INT8_OPs/4 + FLOPs."""
        return self.bops / 64 + self.int4_ops / 8 + self.int8_ops / 4 + self.flops

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d['ops'] = self.ops
        d['layers'] = [{'name': lc.name, 'macs': lc.macs, 'bits': lc.bits} for lc in self.layers]
        return d


def layer_costs(model: nn.Module, inputs: tuple[torch.Tensor, ...]) -> list[LayerCost]:
    """MACs and bit width of every Conv2d / Linear of ``model`` for one call on ``inputs``.

    Raises:
        ConfigError: ``model`` has no Conv2d or Linear layer.
    """
    import torch
    from torch import nn

    from eva_ros.models.compress.layers import layer_bits

    found: list[LayerCost] = []

    def hook(name: str) -> Callable[[nn.Module, object, torch.Tensor], None]:
        def record(module: nn.Module, args: object, out: torch.Tensor) -> None:
            if isinstance(module, nn.Conv2d):
                per_out = module.in_channels // module.groups * module.kernel_size[0] * \
                    module.kernel_size[1]
            elif isinstance(module, nn.Linear):
                per_out = module.in_features
            else:  # hooked on Conv2d and Linear only
                return
            found.append(LayerCost(name, int(out.numel()) * per_out, layer_bits(module)))
        return record

    handles = [m.register_forward_hook(hook(name)) for name, m in model.named_modules()
               if isinstance(m, nn.Conv2d | nn.Linear)]
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(*inputs)
    finally:
        model.train(was_training)
        for h in handles:
            h.remove()
    if not found:
        raise ConfigError(f'{type(model).__name__} has no Conv2d or Linear layer to count')
    return found


def memory_bytes(model: nn.Module) -> float:
    """Bytes of the inference tensors of ``model`` at their real bit widths."""
    from torch import nn

    from eva_ros.models.compress import quantizers as q
    from eva_ros.models.compress.layers import layer_bits

    bits = 0
    for module in model.modules():
        own = [*module.named_parameters(recurse=False), *module.named_buffers(recurse=False)]
        for name, tensor in own:
            if name in TRAINING_BUFFERS:
                continue
            width = layer_bits(module) if (name == 'weight' and isinstance(
                module, nn.Conv2d | nn.Linear)) else 32
            bits += tensor.numel() * width
        quant = getattr(module, 'weight_quant', None)
        if isinstance(quant, q.IrNetWeight | q.ReActWeight):
            out_channels = module.get_parameter('weight').shape[0]
            bits += out_channels * 32  # per-channel scale of the binary weights
        elif isinstance(quant, q.DoReFaWeight) and quant.bits == 1:
            bits += 32
    return bits / 8


def model_cost(model: nn.Module, inputs: tuple[torch.Tensor, ...],
               label: str = '') -> ModelCost:
    """The :class:`ModelCost` of ``model`` called on ``inputs`` (batch 1)."""
    layers = layer_costs(model, inputs)
    sums = {'flops': 0, 'int8_ops': 0, 'int4_ops': 0, 'bops': 0}
    for lc in layers:
        sums[lc.bucket] += lc.ops
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return ModelCost(label or type(model).__name__, params, memory_bytes(model),
                     layers=tuple(layers), **sums)


def config_cost(cfg: ModelConfig, spec: str = '', label: str = '') -> ModelCost:
    """Cost of the network of ``cfg`` compressed by ``spec`` ('' = as the config says)."""
    from eva_ros.models.build import build_model
    from eva_ros.models.compress.models import compress_model
    from eva_ros.models.nets import example_inputs

    model = build_model(cfg)
    if spec:
        model = compress_model(model, spec)
    return model_cost(model, example_inputs(cfg), label or spec or 'float')


def format_table(costs: list[ModelCost]) -> str:
    """A fixed-width text table (M = 1e6, KB = 1e3 bytes)."""
    w = max([18, *(len(c.label) for c in costs)])
    head = (f'{"model":<{w}} {"params":>8} {"mem KB":>8} {"MFLOPs":>8} {"M INT8":>8} '
            f'{"M INT4":>8} {"M BOPs":>8} {"M OPs":>8} {"OPs/float":>9}')
    rows = [head]
    base = next((c.ops for c in costs if c.flops and not (c.int8_ops or c.int4_ops or c.bops)),
                None)
    for c in costs:
        rel = f'{c.ops / base:.3f}' if base else ''
        rows.append(f'{c.label:<{w}} {c.params:>8,} {c.memory_bytes / 1e3:>8.1f} '
                    f'{c.flops / 1e6:>8.2f} {c.int8_ops / 1e6:>8.2f} {c.int4_ops / 1e6:>8.2f} '
                    f'{c.bops / 1e6:>8.2f} {c.ops / 1e6:>8.2f} {rel:>9}')
    return '\n'.join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros cost', description=__doc__.split('\n')[0])
    parser.add_argument('checkpoints', nargs='*', help='checkpoint files (.pt); default: the '
                        'EVS model at every compression of --spec')
    parser.add_argument('--spec', action='append', default=None, metavar='COMPRESSION',
                        help="compression to cost ('lsq+:4', 'binary:irnet', 'lsq+:4:all'; "
                        "'' = float); repeatable; default: float, LSQ+ 8/6/4/3/2, the binaries")
    parser.add_argument('--modality', default='evs', choices=('evs', 'rgb'))
    parser.add_argument('--windows', type=int, default=1, choices=(1, 2),
                        help='stacked 20 ms windows (1: 50 Hz, 2: 25 Hz)')
    parser.add_argument('--json', action='store_true', help='print JSON instead of a table')
    args = parser.parse_args(argv)
    try:
        if args.checkpoints:
            from eva_ros.models.checkpoint import load_checkpoint
            from eva_ros.models.nets import example_inputs

            costs = []
            for path in args.checkpoints:
                ckpt = load_checkpoint(path)
                costs.append(model_cost(ckpt.build(), example_inputs(ckpt.config), path))
        else:
            cfg = ModelConfig(modality=args.modality, windows_stacked=args.windows)
            specs = DEFAULT_SPECS if args.spec is None else args.spec
            costs = []
            for text in specs:
                spec = parse_compression(text)
                costs.append(config_cost(cfg, str(spec) if spec else ''))
        if args.json:
            print(json.dumps([c.to_dict() for c in costs], indent=1))
        else:
            print(format_table(costs))
    except EvaError as exc:
        return user_error('eva_ros cost', exc)
    return 0
