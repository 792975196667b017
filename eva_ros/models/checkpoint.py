"""Self-describing checkpoints: saved atomically, loaded strictly, never executed.

A checkpoint is a ``torch.save`` file holding only tensors and plain data (so that
``torch.load(..., weights_only=True)`` reads it without running any code from it):

==================  ==========================================================
``format``          ``'eva_ros.checkpoint'``
``format_version``  :data:`FORMAT_VERSION` (files from a newer eva_ros are refused)
``config``          :class:`ModelConfig` as a dict (architecture, modality, window
                    length and count, sensor geometry, input scaling)
``normalisation``   :class:`TargetNorm` as a dict (target ranges, y/z m, ttc s)
``state_dict``      the network's weights (loaded with ``strict=True``)
``weights_sha256``  digest of the weights, checked on load (catches corruption)
``data_manifest``   hash of the training data cache manifest ('' if unknown)
``metrics``         dict of str -> float (e.g. validation errors in m and s)
``info``            dict of str -> str/int/float (eva_ros version, time, command)
``train_state``     optional: optimizer, scheduler, epoch... for ``--resume``
==================  ==========================================================

torch is imported by the functions that read or write tensors, not by this module:
the ONNX path (:mod:`eva_ros.models.export`, :mod:`eva_ros.models.backend`) uses the
format constants and :func:`atomic_write` without it.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import re
import tempfile
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models.config import ModelConfig, TargetNorm

if TYPE_CHECKING:
    import torch

FORMAT = 'eva_ros.checkpoint'
FORMAT_VERSION = 1
REQUIRED = ('format', 'format_version', 'config', 'normalisation', 'state_dict',
            'weights_sha256', 'data_manifest', 'metrics', 'info')


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over names, dtypes, shapes and bytes of ``state_dict`` (order independent)."""
    import torch

    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f'{name}|{t.dtype}|{tuple(t.shape)}|'.encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def check_finite(state_dict: Mapping[str, torch.Tensor], where: str) -> None:
    """Raise ModelLoadError naming the first floating-point tensor (in ``state_dict``
    order) that holds a NaN or an infinity: such a model never gives a usable output (a
    diverged training run, a damaged file with a recomputed digest)."""
    import torch

    for name, t in state_dict.items():
        if not (t.is_floating_point() or t.is_complex()):
            continue
        bad = int(t.numel() - torch.isfinite(t).sum())
        if bad:
            raise ModelLoadError(f'checkpoint {where!r} has non-finite weights: {name} holds '
                                 f'{bad} NaN or inf value{"s" if bad > 1 else ""} (of '
                                 f'{t.numel()})')


@dataclass(frozen=True)
class Checkpoint:
    """A loaded (verified) checkpoint."""

    config: ModelConfig
    norm: TargetNorm
    state_dict: dict[str, torch.Tensor]
    weights_sha256: str
    data_manifest: str = ''
    metrics: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    train_state: dict[str, Any] | None = None
    path: str = ''

    def build(self) -> torch.nn.Module:
        """The network with these weights, in eval mode (strict: every key must match).

        Raises:
            ModelLoadError: when the weights do not fit the architecture of the config.
        """
        from eva_ros.models.build import build_model

        model = build_model(self.config)
        problems = _state_mismatch(model.state_dict(), self.state_dict)
        if problems:
            raise ModelLoadError(f'checkpoint {self.path!r} does not match its config '
                                 f'({self.config.name}): {problems}')
        model.load_state_dict(self.state_dict, strict=True)
        return model.eval()


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, config: ModelConfig,
                    norm: TargetNorm, *, data_manifest: str = '',
                    metrics: Mapping[str, float] | None = None,
                    info: Mapping[str, Any] | None = None,
                    train_state: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically (temporary file in the same folder, then rename).

    ``model`` may be wrapped (DDP, SWA's AveragedModel): its ``module`` is saved.
    Returns the path written.
    """
    import torch

    from eva_ros import __version__

    inner = getattr(model, 'module', None)
    while isinstance(inner, torch.nn.Module):
        model, inner = inner, getattr(inner, 'module', None)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    payload: dict[str, Any] = {
        'format': FORMAT,
        'format_version': FORMAT_VERSION,
        'config': config.to_dict(),
        'normalisation': norm.to_dict(),
        'state_dict': state,
        'weights_sha256': weights_digest(state),
        'data_manifest': str(data_manifest),
        'metrics': {str(k): float(v) for k, v in (metrics or {}).items()},
        'info': {'eva_ros_version': __version__, **(info or {})},
    }
    if train_state is not None:
        payload['train_state'] = train_state
    return atomic_torch_save(payload, path)


def atomic_torch_save(obj: object, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temporary file beside ``path``, fsync, then rename over it."""
    import torch

    return atomic_write(path, lambda f: torch.save(obj, f))


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], object]) -> Path:
    """Call ``write(binary file)`` on a temporary file beside ``path``, fsync it, give it
    the usual file mode (mkstemp's 0600 would hide a model file from other users) and
    rename it over ``path``; on any failure the temporary file is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def load_checkpoint(path: str | os.PathLike,
                    expect: Mapping[str, object] | None = None) -> Checkpoint:
    """Load and verify a checkpoint; ``expect`` maps config fields to required values.

    Nothing in the file is executed (``weights_only=True``). The config is checked
    (types and sizes: :class:`ModelConfig`) before anything is built; the weights against
    their digest, for NaN and inf (:func:`check_finite`) and, strictly, against the
    architecture of the stored config.

    Raises:
        ModelLoadError: the file is missing, corrupt, not an eva_ros checkpoint, from
            a newer format, has an invalid or too large config, non-finite weights, is
            inconsistent with its config, or differs from ``expect``.
    """
    import torch

    p = Path(path)
    where = str(p)
    if not p.exists():
        raise ModelLoadError(f'checkpoint {where!r} does not exist')
    if p.is_dir():
        raise ModelLoadError(f'checkpoint {where!r} is a directory, not a file')
    if not zipfile.is_zipfile(p):  # torch.save writes a zip archive since torch 1.6
        raise ModelLoadError(f'checkpoint {where!r} is corrupt or not a torch file '
                             '(not a zip archive)')
    try:
        raw = torch.load(p, map_location='cpu', weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r'Unsupported global: GLOBAL (\S+)', str(exc))
        if found is None:
            raise ModelLoadError(f'checkpoint {where!r} is corrupt (unreadable pickle)') from None
        # weights_only refuses any global that is not a tensor or plain data
        raise ModelLoadError(f'checkpoint {where!r} holds a {found.group(1)!r} object, not only '
                             'tensors and plain data; refusing to load it') from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ModelLoadError(f'checkpoint {where!r} is corrupt or not a torch file '
                             f'({type(exc).__name__}: {_first_lines(exc, 1)[:120]})') from None
    if not isinstance(raw, dict) or raw.get('format') != FORMAT:
        raise ModelLoadError(f'{where!r} is not an eva_ros checkpoint (no format {FORMAT!r})')
    version = raw.get('format_version')
    if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
        raise ModelLoadError(f'checkpoint {where!r} has format version {version!r}; this '
                             f'eva_ros reads versions 1 to {FORMAT_VERSION}')
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise ModelLoadError(f'checkpoint {where!r} lacks fields {missing}')
    try:
        config = ModelConfig.from_dict(raw['config'])
        norm = TargetNorm.from_dict(raw['normalisation'])
    except (ConfigError, TypeError) as exc:
        raise ModelLoadError(f'checkpoint {where!r} has an invalid config: {exc}') from None
    state = raw['state_dict']
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelLoadError(f'checkpoint {where!r} has no valid state_dict')
    digest = weights_digest(state)
    if digest != raw['weights_sha256']:
        raise ModelLoadError(f'checkpoint {where!r} is corrupt: weights digest {digest[:12]} '
                             f'differs from the stored {str(raw["weights_sha256"])[:12]}')
    check_finite(state, where)
    for key, want in (expect or {}).items():
        if not hasattr(config, key):
            raise ModelLoadError(f'cannot check unknown config field {key!r}')
        have = getattr(config, key)
        if have != want:
            raise ModelLoadError(f'checkpoint {where!r} has {key}={have!r}, expected {want!r}')
    ckpt = Checkpoint(config=config, norm=norm, state_dict=state, weights_sha256=digest,
                      data_manifest=str(raw['data_manifest']), metrics=dict(raw['metrics']),
                      info=dict(raw['info']), train_state=raw.get('train_state'), path=where)
    ckpt.build()  # strict architecture check now, not at first use
    return ckpt


def load_model(path: str | os.PathLike,
               expect: Mapping[str, object] | None = None) -> tuple[torch.nn.Module, Checkpoint]:
    """(model in eval mode, :class:`Checkpoint`) from a checkpoint file.

    Raises:
        ModelLoadError: see :func:`load_checkpoint`.
    """
    ckpt = load_checkpoint(path, expect)
    return ckpt.build(), ckpt


def _state_mismatch(want: Mapping[str, torch.Tensor], have: Mapping[str, torch.Tensor]) -> str:
    """'' if ``have`` fits ``want`` exactly (keys and shapes), else a short description."""

    def listed(keys: list[str]) -> str:
        return ', '.join(keys[:3]) + (f' and {len(keys) - 3} more' if len(keys) > 3 else '')

    missing = [k for k in want if k not in have]
    unexpected = [k for k in have if k not in want]
    shapes = [f'{k} {tuple(have[k].shape)} != {tuple(want[k].shape)}' for k in want
              if k in have and have[k].shape != want[k].shape]
    parts = []
    if missing:
        parts.append(f'missing keys {listed(missing)}')
    if unexpected:
        parts.append(f'unexpected keys {listed(unexpected)}')
    if shapes:
        parts.append(f'shape mismatch {listed(shapes)}')
    return '; '.join(parts)


def _first_lines(exc: BaseException, n: int = 3) -> str:
    text = ' '.join(str(exc).strip().splitlines()[:n]).strip()
    return text[:300]
