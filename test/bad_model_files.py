"""Real model files made wrong on purpose, for the model-loading tests: a tiny seeded
checkpoint and its ONNX export, then edited as a careless or unlucky user would leave them
(a sibling .onnx whose largest weight was zeroed, metadata of another model, a config
too big to build, NaN weights). Each function writes files and returns the path to load."""

from __future__ import annotations

import json
from pathlib import Path

TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8, 'embed': 4}
SCALING = {'full_scale': 16.0, 'size': 80, 'window_us': 20000}


def tiny_checkpoint(folder: Path, name: str = 'evs', windows_stacked: int = 1,
                    seed: int = 0, onnx: bool = True) -> Path:
    """A seeded tiny events-only collision predictor (``name``.pt) and, with ``onnx``, its
    checked ONNX export beside it (``name``.onnx); returns the .pt path."""
    import torch

    from eva_ros.models.build import build_model
    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from eva_ros.models.config import ModelConfig, TargetNorm
    from eva_ros.models.export import export_onnx

    torch.manual_seed(seed)
    scaling = json.dumps({**SCALING, 'stack': windows_stacked}, sort_keys=True)
    cfg = ModelConfig(windows_stacked=windows_stacked, event_scaling=scaling, **TINY)
    path = folder / f'{name}.pt'
    save_checkpoint(path, build_model(cfg).eval(), cfg, TargetNorm())
    if onnx:
        export_onnx(load_checkpoint(path), path.with_suffix('.onnx'))
    return path


def shipped_pair(folder: Path, stem: str = 'evs') -> Path:
    """Copies of a shipped (trained) checkpoint and its ONNX export in ``folder``; returns
    the .pt path."""
    import shutil

    shipped = Path(__file__).resolve().parents[1] / 'eva_ros' / 'models' / 'shipped'
    for suffix in ('.pt', '.onnx'):
        shutil.copyfile(shipped / f'{stem}{suffix}', folder / f'{stem}{suffix}')
    return folder / f'{stem}.pt'


def zero_largest_weight(onnx_path: Path) -> str:
    """Zero the largest initializer (most values) of an ONNX file in place, its metadata
    (and so its stated weights digest) kept; returns the initializer's name."""
    import numpy as np
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(onnx_path))
    init = max(model.graph.initializer, key=lambda t: int(np.prod(t.dims)))
    zeros = np.zeros_like(numpy_helper.to_array(init))
    init.CopyFrom(numpy_helper.from_array(zeros, init.name))
    onnx.save(model, str(onnx_path))
    return init.name


def metadata_of_another_model(folder: Path) -> Path:
    """``evs-50Hz-claims-25Hz.onnx``: the graph of a 50 Hz model (input (B, 1, 80, 80))
    with the eva_ros metadata of a 25 Hz one (input (B, 2, 80, 80))."""
    import onnx

    g50 = onnx.load(str(tiny_checkpoint(folder, 'evs50').with_suffix('.onnx')))
    g25 = onnx.load(str(tiny_checkpoint(folder, 'evs25', windows_stacked=2)
                        .with_suffix('.onnx')))
    del g50.metadata_props[:]
    g50.metadata_props.extend(g25.metadata_props)
    out = folder / 'evs-50Hz-claims-25Hz.onnx'
    onnx.save(g50, str(out))
    return out


def rewrite_checkpoint(src: Path, dst: Path, config: dict | None = None,
                       state: dict | None = None) -> Path:
    """Copy checkpoint ``src`` to ``dst`` with config fields and tensors replaced, the
    weights digest recomputed (so that only the replaced values are wrong)."""
    import torch

    from eva_ros.models.checkpoint import weights_digest

    raw = torch.load(src, map_location='cpu', weights_only=True)
    raw['config'] = {**raw['config'], **(config or {})}
    raw['state_dict'] = {**raw['state_dict'], **(state or {})}
    raw['weights_sha256'] = weights_digest(raw['state_dict'])
    torch.save(raw, dst)
    return dst


def huge_config(folder: Path, hidden: int = 2**40) -> Path:
    """``huge.pt``: a tiny checkpoint whose config says ``hidden`` (building it would
    allocate petabytes)."""
    return rewrite_checkpoint(tiny_checkpoint(folder, 'small', onnx=False), folder / 'huge.pt',
                              config={'hidden': hidden})


def nan_weights(folder: Path, value: float = float('nan')) -> tuple[Path, str]:
    """(``nan.pt``, the tensor holding it): a tiny checkpoint with one ``value`` (NaN by
    default) in its second tensor (the first one stays finite)."""
    import torch

    src = tiny_checkpoint(folder, 'finite', onnx=False)
    state = torch.load(src, map_location='cpu', weights_only=True)['state_dict']
    name = [k for k, v in state.items() if v.is_floating_point()][1]
    bad = state[name].clone()
    bad.view(-1)[bad.numel() // 2] = value
    return rewrite_checkpoint(src, folder / 'nan.pt', state={name: bad}), name


def nan_onnx(folder: Path) -> Path:
    """``nan.onnx``: a tiny model's ONNX export (metadata kept) whose largest initializer
    is all NaN; it loads (an ONNX file has no checkpoint to check it against) and gives
    NaN for every input."""
    import numpy as np
    import onnx
    from onnx import numpy_helper

    path = tiny_checkpoint(folder, 'nan').with_suffix('.onnx')
    model = onnx.load(str(path))
    init = max(model.graph.initializer, key=lambda t: int(np.prod(t.dims)))
    nan = np.full_like(numpy_helper.to_array(init), np.nan)
    init.CopyFrom(numpy_helper.from_array(nan, init.name))
    onnx.save(model, str(path))
    return path
