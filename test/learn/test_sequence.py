"""The learned sequence model (eva_ros.learn.sequence): its features, training, causality,
checks on load, and its column in `eva_ros evaluate` (tiny synthetic caches; the shipped
evs.pt and evs_det.pt give the features; no bags here, so detections are not refined)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.errors import ModelLoadError
from eva_ros.learn import sequence
from eva_ros.learn.dataset import Cache
from eva_ros.learn.evaluate import evaluate


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    folder = tmp_path_factory.mktemp('seq') / 'cache'
    make_cache(folder, splits=('train',) * 4 + ('val', 'test1'), n=12)
    return Cache(folder)


@pytest.fixture(scope='module')
def trained(cache):
    rows = np.concatenate(sequence.recordings_of(cache, np.arange(len(cache))))
    feats = sequence.window_features(cache, rows, refine=False)
    return sequence.train(cache, feats, rows, epochs=40, hidden=8, log=lambda _l: None), \
        rows, feats


def test_features_embedding_and_detection(cache, trained):
    _, rows, feats = trained
    assert feats.shape == (len(rows), 16 + sequence.DETECTION_FEATURES)
    assert feats.dtype == np.float32 and np.isfinite(feats).all()
    det = feats[:, 16]
    assert set(np.unique(det)) <= {0.0, 1.0}
    assert (feats[det == 0, 17:] == 0).all()  # no detection: zeros


def test_predictions_are_causal(cache, trained):
    ckpt, rows, feats = trained
    seq = sequence.recordings_of(cache, rows)[0]
    where = {int(r): i for i, r in enumerate(rows)}
    before = sequence.predict(ckpt, cache, seq, features=feats[[where[int(r)] for r in rows]])
    changed = feats.copy()
    changed[[where[int(r)] for r in seq[6:]]] += 5.0  # the recording's later windows
    after = sequence.predict(ckpt, cache, seq, features=changed)
    np.testing.assert_allclose(after[:6], before[:6], atol=1e-6)
    assert np.abs(after[6:] - before[6:]).max() > 1e-3


def test_save_load_and_refusals(tmp_path, trained):
    ckpt, _, _ = trained
    path = tmp_path / 'seq.pt'
    sequence.save(ckpt, str(path))
    assert sequence.load(str(path))['best_epoch'] == ckpt['best_epoch']
    other = dict(ckpt, detector_features_sha256='0' * 64)
    torch.save(other, tmp_path / 'other.pt')
    with pytest.raises(ModelLoadError, match=r'trained on other features \(eva_ros/models/'
                       r'shipped/evs_det.pt has changed since\): retrain it'):
        sequence.load(str(tmp_path / 'other.pt'))
    # a checkpoint of the previous format names the feature models' files by digest
    old = {k: v for k, v in ckpt.items() if not k.endswith('_features_sha256')}
    old.update(embed_model_sha256=sequence._digest(sequence.EMBED_MODEL),
               detector_sha256=sequence._digest(sequence.DETECTOR))
    torch.save(old, tmp_path / 'old.pt')
    assert sequence.load(str(tmp_path / 'old.pt'))['best_epoch'] == ckpt['best_epoch']
    torch.save(dict(old, detector_sha256='0' * 64), tmp_path / 'old_other.pt')
    with pytest.raises(ModelLoadError, match='trained on other features'):
        sequence.load(str(tmp_path / 'old_other.pt'))
    torch.save({'format': 'x'}, tmp_path / 'x.pt')
    with pytest.raises(ModelLoadError, match='not an eva_ros sequence checkpoint'):
        sequence.load(str(tmp_path / 'x.pt'))
    with pytest.raises(ModelLoadError, match='does not exist'):
        sequence.load(str(tmp_path / 'missing.pt'))


def test_a_column_of_evaluate(tmp_path, cache, trained):
    ckpt, _, _ = trained
    path = tmp_path / 'seq.pt'
    sequence.save(ckpt, str(path))
    rows = evaluate(str(cache.folder), 'test1', [], True, str(tmp_path / 'out'), 'e',
                    log=lambda _l: None, refine=False, sequences=[('Seq', str(path))])
    assert {r['model'] for r in rows} >= {'Seq', 'Baseline'}
    md = (tmp_path / 'out' / 'e.md').read_text()
    assert 'Seq = `seq.pt` (eva_ros.learn.sequence' in md


def test_the_features_digest_follows_weights_and_normalisation_not_metadata(tmp_path):
    # the shipped detector got its training camera written in later, same weights: the
    # GRU trained on its outputs still holds; other weights or targets do not
    raw = torch.load(sequence.DETECTOR, map_location='cpu', weights_only=True)
    shipped = sequence._features_digest(sequence.DETECTOR)
    meta = dict(raw, info={**raw['info'], 'note': 'camera recorded later'})
    torch.save(meta, tmp_path / 'meta.pt')
    assert sequence._features_digest(str(tmp_path / 'meta.pt')) == shipped
    norm = dict(raw, normalisation={**raw['normalisation'], 'high': [2.0, 2.0, 3.0]})
    torch.save(norm, tmp_path / 'norm.pt')
    assert sequence._features_digest(str(tmp_path / 'norm.pt')) != shipped
