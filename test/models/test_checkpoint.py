"""Checkpoints: atomic save, strict and code-free load, one test per error message."""

import os
import zipfile

import pytest
import torch

from eva_ros.errors import ModelLoadError
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import (
    FORMAT_VERSION,
    atomic_torch_save,
    load_checkpoint,
    load_model,
    save_checkpoint,
)
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.models.nets import Denormalised

TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8}


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    cfg = ModelConfig(modality='fusion', **TINY)
    model = build_model(cfg)
    norm = TargetNorm(low=(-1.0, -1.0, 0.0), high=(1.0, 1.0, 2.0))
    path = save_checkpoint(tmp_path / 'm.pt', model, cfg, norm, data_manifest='abc123',
                           metrics={'val_pos_m': 0.1}, info={'command': 'test'})
    return path, model, cfg, norm


def _raw(path):
    return torch.load(path, weights_only=True)


def test_round_trip_is_exact(saved):
    path, model, cfg, norm = saved
    loaded, ckpt = load_model(path)
    assert ckpt.config == cfg and ckpt.norm == norm
    assert ckpt.data_manifest == 'abc123' and ckpt.metrics == {'val_pos_m': 0.1}
    assert ckpt.info['command'] == 'test' and 'eva_ros_version' in ckpt.info
    assert not loaded.training
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k])


def test_outputs_are_denormalised_to_metres_and_seconds(saved):
    path, _, _, norm = saved
    model, ckpt = load_model(path)
    inputs = (torch.zeros(2, 1, 80, 80), torch.zeros(2, 3, 80, 80))
    with torch.no_grad():
        raw = model(*inputs)
        phys = Denormalised(model, ckpt.norm)(*inputs)
    # low..high maps from -1..1: y = raw * 1, ttc = raw * 1 + 1
    torch.testing.assert_close(phys, raw * torch.tensor([1.0, 1.0, 1.0]) +
                               torch.tensor([0.0, 0.0, 1.0]))
    torch.testing.assert_close(phys, norm.denormalise(raw))


def test_save_is_atomic_and_leaves_no_temporary(tmp_path):
    path = tmp_path / 'x.pt'
    atomic_torch_save({'a': 1}, path)
    path.write_bytes(path.read_bytes())

    class Boom:
        def __reduce__(self):
            raise RuntimeError('boom')

    with pytest.raises(RuntimeError, match='boom'):
        atomic_torch_save({'a': Boom()}, path)
    assert _raw(path) == {'a': 1}  # the old file is untouched
    assert sorted(os.listdir(tmp_path)) == ['x.pt']
    atomic_torch_save({'a': 2}, path)
    assert path.stat().st_mode & 0o044 == 0o044  # readable by all, not mkstemp's 0600


def test_missing_file(tmp_path):
    with pytest.raises(ModelLoadError, match="checkpoint '.*nope.pt' does not exist"):
        load_checkpoint(tmp_path / 'nope.pt')


def test_directory(tmp_path):
    with pytest.raises(ModelLoadError, match='is a directory, not a file'):
        load_checkpoint(tmp_path)


def test_truncated_file(saved):
    path = saved[0]
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelLoadError, match=r'is corrupt or not a torch file \(not a zip'):
        load_checkpoint(path)


def test_flipped_weight_byte_is_caught_by_the_digest(saved):
    path = saved[0]
    with zipfile.ZipFile(path) as z:
        names = [n for n in z.namelist() if '/data/' in n]
        info = max((z.getinfo(n) for n in names), key=lambda i: i.file_size)
    data = bytearray(path.read_bytes())
    head = info.header_offset  # local file header: name and extra lengths at 26 and 28
    name_len = int.from_bytes(data[head + 26:head + 28], 'little')
    extra_len = int.from_bytes(data[head + 28:head + 30], 'little')
    offset = head + 30 + name_len + extra_len
    data[offset + 8] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(ModelLoadError, match='is corrupt: weights digest .* differs'):
        load_checkpoint(path)


def test_pickled_code_is_refused_not_run(tmp_path):
    ran = []

    class Evil:
        def __reduce__(self):
            return (ran.append, ('pwned',))

    path = tmp_path / 'evil.pt'
    torch.save({'format': 'eva_ros.checkpoint', 'x': Evil()}, path)
    with pytest.raises(ModelLoadError, match="holds a '.*' object, not only tensors"):
        load_checkpoint(path)
    assert ran == []


def test_not_an_eva_checkpoint(tmp_path):
    path = tmp_path / 'other.pt'
    torch.save({'model': {}}, path)
    with pytest.raises(ModelLoadError, match='is not an eva_ros checkpoint'):
        load_checkpoint(path)


def test_newer_format_version(saved):
    path = saved[0]
    raw = _raw(path)
    raw['format_version'] = FORMAT_VERSION + 1
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match=f'has format version {FORMAT_VERSION + 1}'):
        load_checkpoint(path)


def test_missing_field(saved):
    path = saved[0]
    raw = _raw(path)
    del raw['normalisation']
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match=r"lacks fields \['normalisation'\]"):
        load_checkpoint(path)


def test_invalid_config(saved):
    path = saved[0]
    raw = _raw(path)
    raw['config']['modality'] = 'thermal'
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match="invalid config: unknown modality 'thermal'"):
        load_checkpoint(path)


def test_weights_that_do_not_fit_the_config(saved):
    path = saved[0]
    raw = _raw(path)
    raw['config']['modality'] = 'evs'  # fusion weights, EVS config: strict load refuses
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match=r'does not match its config \(evs-50Hz\): missing '
                       r'keys encoder.features.0.weight.*unexpected keys event_encoder'):
        load_checkpoint(path)


def test_weights_of_another_shape(saved):
    path = saved[0]
    raw = _raw(path)
    raw['config']['channels'] = [5, 4, 4, 4, 4, 4]
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match=r'shape mismatch event_encoder.features.0.weight '
                       r'\(4, 1, 3, 3\) != \(5, 1, 3, 3\)'):
        load_checkpoint(path)


def test_bad_state_dict(saved):
    path = saved[0]
    raw = _raw(path)
    raw['state_dict'] = {'a': 3}
    torch.save(raw, path)
    with pytest.raises(ModelLoadError, match='has no valid state_dict'):
        load_checkpoint(path)


def test_expectation_mismatch(saved):
    path = saved[0]
    with pytest.raises(ModelLoadError, match="has windows_stacked=1, expected 2"):
        load_checkpoint(path, expect={'windows_stacked': 2})
    with pytest.raises(ModelLoadError, match="unknown config field 'colour'"):
        load_checkpoint(path, expect={'colour': 'red'})
    assert load_checkpoint(path, expect={'modality': 'fusion'}).config.modality == 'fusion'


def test_wrapped_models_are_unwrapped(tmp_path):
    cfg = ModelConfig(**TINY)
    swa = torch.optim.swa_utils.AveragedModel(build_model(cfg))
    path = save_checkpoint(tmp_path / 's.pt', swa, cfg, TargetNorm())
    assert load_checkpoint(path).config == cfg
