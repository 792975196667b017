"""``eva_ros model-info``: parameters, FLOPs and weight memory of the models.

Without arguments it prints the paper's three models at 50 Hz and 25 Hz; with
checkpoint paths it prints the models those checkpoints describe.
"""

from __future__ import annotations

import argparse
from typing import Any

from eva_ros.errors import EvaError, user_error
from eva_ros.models.config import MODALITIES, ModelConfig


def model_rows(configs: list[tuple[str, ModelConfig]]) -> list[dict[str, Any]]:
    """One row per (label, config): parameters, FLOPs (batch 1), float32 weight bytes."""
    from eva_ros.models.build import build_model
    from eva_ros.models.nets import count_flops, count_parameters

    rows: list[dict[str, Any]] = []
    base_flops: dict[int, int] = {}  # EVS FLOPs per window count, the paper's reference
    for label, cfg in configs:
        model = build_model(cfg)
        params = count_parameters(model)
        flops = count_flops(model, cfg)
        if cfg.modality == 'evs':
            base_flops.setdefault(cfg.windows_stacked, flops)
        rows.append({'model': label, 'modality': cfg.modality, 'windows': cfg.windows_stacked,
                     'params': params, 'flops': flops, 'weight_bytes': 4 * params})
    for row in rows:
        base = base_flops.get(row['windows'])
        row['flops_vs_evs'] = row['flops'] / base - 1.0 if base else None
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    """:func:`model_rows` as a fixed-width text table (GFLOP = 1e9, MB = 1e6 bytes)."""
    lines = [f'{"model":<28} {"windows":>7} {"params":>9} {"GFLOP":>7} {"vs EVS":>7} {"MB f32":>7}']
    for r in rows:
        vs = '' if r['flops_vs_evs'] is None else f'{100 * r["flops_vs_evs"]:+.0f}%'
        lines.append(f'{r["model"]:<28} {r["windows"]:>7} {r["params"]:>9,} '
                     f'{r["flops"] / 1e9:>7.3f} {vs:>7} {r["weight_bytes"] / 1e6:>7.2f}')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command ``eva_ros model-info``; returns the exit code."""
    parser = argparse.ArgumentParser(prog='eva_ros model-info', description=__doc__.split('\n')[0])
    parser.add_argument('checkpoints', nargs='*', help='checkpoint files (.pt); default: '
                        'the paper models')
    args = parser.parse_args(argv)
    try:
        if args.checkpoints:
            from eva_ros.models.checkpoint import load_checkpoint

            configs = [(p, load_checkpoint(p).config) for p in args.checkpoints]
        else:
            paper = [ModelConfig(modality=m, windows_stacked=k) for k in (1, 2) for m in MODALITIES]
            configs = [(cfg.name, cfg) for cfg in paper]
        print(format_rows(model_rows(configs)))
    except EvaError as exc:
        return user_error('eva_ros model-info', exc)
    return 0
