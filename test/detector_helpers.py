"""Ball detectors for the tracker tests: tiny files (a checkpoint and its ONNX graph), and
a scripted detector whose outputs the test chooses window by window.

A tiny detector's output layer can be set so that it gives the same detection whatever
its input (weights 0, the bias the raw outputs of that detection): the node tests then
know what the tracker is fed without a trained network.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eva_ros.models.backend import Predictor
from eva_ros.models.config import ModelConfig, TargetNorm

SCALING = json.dumps({'full_scale': 16.0, 'size': 80, 'stack': 1, 'window_us': 20000},
                     sort_keys=True)
TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8, 'embed': 4}


def raw_outputs(p: float, u: float, v: float, r: float, sigma_u: float, sigma_v: float,
                sigma_r: float, width: int = 320, height: int = 320) -> list[float]:
    """The raw network outputs (DETECT_RAW order) that DetectionCoding(width, height)
    decodes to this detection (worked from its definition: logit, (2u + 1) / w - 1,
    ln r, ln(sigma_u / (w / 2)), ln(sigma_v / (h / 2)), ln(sigma_r / r))."""
    return [math.log(p / (1 - p)), (2 * u + 1) / width - 1, (2 * v + 1) / height - 1,
            math.log(r), math.log(sigma_u / (width / 2)), math.log(sigma_v / (height / 2)),
            math.log(sigma_r / r)]


def tiny_detector(folder: Path, modality: str = 'evs', raw: Sequence[float] | None = None,
                  seed: int = 0, name: str | None = None) -> Path:
    """A seeded tiny ball detector (``ModelConfig(task='detect')``) saved as a checkpoint
    with its ONNX export beside it; returns the .pt path. With ``raw`` (7 values), its
    output is those raw values whatever the input (see :func:`raw_outputs`)."""
    import torch

    from eva_ros.models.build import build_model
    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from eva_ros.models.export import export_onnx

    torch.manual_seed(seed)
    cfg = ModelConfig(modality=modality, task='detect', event_scaling=SCALING, **TINY)
    model = build_model(cfg).eval()
    if raw is not None:
        with torch.no_grad():
            model.out.weight.zero_()
            model.out.bias.copy_(torch.tensor(list(raw), dtype=torch.float32))
    path = folder / f'{name or modality + "_det"}.pt'
    save_checkpoint(path, model, cfg, TargetNorm())
    export_onnx(load_checkpoint(path), path.with_suffix('.onnx'))
    return path


class ScriptedDetector(Predictor):
    """An events-only 'detector' that returns ``script(call)`` (7 decoded outputs:
    p, u, v, r, sigma_u, sigma_v, sigma_r) on its call-th prediction (0, 1, ...): the
    engine predicts the windows in order, so with no window dropped, call k is the k-th
    window predicted."""

    backend = 'scripted'

    def __init__(self, script, **config) -> None:
        cfg = ModelConfig(task='detect', event_scaling=SCALING, **{**TINY, **config})
        super().__init__(cfg, TargetNorm(), 'script')
        self.script = script
        self.calls = 0
        self.warms = 0

    def warm(self) -> None:  # the engine's pre-warm: not a window, the script stays put
        self.warms += 1

    def _run(self) -> None:
        self._output[0] = np.asarray(self.script(self.calls), np.float32)
        self.calls += 1
