"""The frozen-prefix feature cache: content-keyed, shared across objects, equal to running the network."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from PIL import Image
from torch import nn

from cov2pose.engine.training.feature_cache import FeatureCache, ImageListDataset, weights_digest


def _write_images(folder, count=3, seed=0):
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        path = folder / f"{i:06d}.png"
        Image.fromarray(rng.integers(0, 255, (8, 10, 3), dtype=np.uint8)).save(path)
        paths.append(path)
    return paths


def _to_tensor(sample):
    image = torch.from_numpy(sample["image"]).permute(2, 0, 1).float() / 255.0
    return {"image": image}


class _Counter:
    """``compute`` for FeatureCache that runs a 1x1 convolution and counts its calls."""

    def __init__(self, net):
        self.net, self.calls = net, 0

    def __call__(self, paths):
        self.calls += 1
        images = ImageListDataset(paths, _to_tensor)
        with torch.no_grad():
            return torch.cat([self.net(images[i]["image"][None]) for i in range(len(images))])


@pytest.fixture
def net():
    torch.manual_seed(0)
    return nn.Conv2d(3, 4, 1)


def test_rows_are_the_network_output_of_each_image(tmp_path, net):
    paths = _write_images(tmp_path / "rgb")
    compute = _Counter(net)
    features, rows = FeatureCache(tmp_path / "cache", {"size": 8}, [net]).features(paths[::-1], compute)
    assert features.dtype == torch.float16 and compute.calls == 1
    for path in paths:
        image = torch.from_numpy(np.asarray(Image.open(path))).permute(2, 0, 1).float()[None] / 255.0
        expected = net(image)[0]
        got = features[rows[str(path.resolve())]].float()
        torch.testing.assert_close(got, expected.detach(), rtol=2e-3, atol=2e-3)  # float16 storage


def test_a_second_user_of_the_same_images_and_network_reads_the_stored_file(tmp_path, net):
    paths = _write_images(tmp_path / "rgb")
    first, second = _Counter(net), _Counter(net)
    a, _ = FeatureCache(tmp_path / "cache", {"size": 8}, [net]).features(paths, first)
    b, _ = FeatureCache(tmp_path / "cache", {"size": 8}, [net]).features(paths, second)
    assert (first.calls, second.calls) == (1, 0)
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_an_edited_image_is_never_served_from_the_old_features(tmp_path, net):
    paths = _write_images(tmp_path / "rgb")
    cache = FeatureCache(tmp_path / "cache", {"size": 8}, [net])
    compute = _Counter(net)
    before, rows = cache.features(paths, compute)
    Image.fromarray(np.zeros((8, 10, 3), dtype=np.uint8)).save(paths[1])
    stat = os.stat(paths[1])
    os.utime(paths[1], ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # even within one clock tick
    after, _ = cache.features(paths, compute)
    assert compute.calls == 2
    row = rows[str(paths[1].resolve())]
    assert not torch.equal(before[row], after[row])
    torch.testing.assert_close(
        after[row].float(), net.bias.detach()[:, None, None].expand(4, 8, 10), rtol=2e-3, atol=2e-3
    )  # a black image gives the bias alone


def test_other_weights_or_settings_make_another_cache(tmp_path, net):
    paths = _write_images(tmp_path / "rgb")
    base = FeatureCache(tmp_path / "cache", {"size": 8}, [net])
    other_size = FeatureCache(tmp_path / "cache", {"size": 16}, [net])
    digest = weights_digest([net])
    with torch.no_grad():
        net.weight[0, 0, 0, 0] += 1e-3
    assert weights_digest([net]) != digest
    other_weights = FeatureCache(tmp_path / "cache", {"size": 8}, [net])
    assert len({base.path(paths), other_size.path(paths), other_weights.path(paths)}) == 3


def test_the_objects_of_one_run_share_one_cache(tmp_path, tiny_cfg, small_synth):
    """Two objects' models train from one feature file (one computation of the frozen prefix)."""
    from cov2pose.engine.config import apply_overrides
    from cov2pose.engine.training.run import train

    root = small_synth("two", ["duck", "mug"])
    cfg = apply_overrides(
        tiny_cfg("trainer.max_epochs=1", "model.trainable_stages=1", "data.cache_features=true"),
        [f"data.root={root}", "data.objects=[1,2]"],
    )
    results = train(cfg)
    assert [r.status for r in results] == ["finished", "finished"]
    files = list((tmp_path / "run" / "feature_cache").glob("features_*.safetensors"))
    assert len(files) == 1


def test_the_prefix_runs_at_data_cache_batch_size_with_the_same_rows(
    tmp_path, tiny_cfg, small_synth, monkeypatch
):
    """data.cache_batch_size sets the extraction batch (not the training batch); the rows do not depend
    on it (the frozen prefix is in eval mode: each image's features are its own)."""
    import cov2pose.models.features as features_module
    from cov2pose.engine.config import apply_overrides
    from cov2pose.engine.training.run import train

    real, batches, outputs = features_module.extract_features, [], []

    def recording(extractor, dataset, batch_size=16, **kwargs):
        batches.append(batch_size)
        outputs.append(real(extractor, dataset, batch_size, **kwargs))
        outputs.append(real(extractor, dataset, 1, **kwargs))
        return outputs[-2]

    monkeypatch.setattr(features_module, "extract_features", recording)
    root = small_synth("one", ["duck"])
    base = tiny_cfg("trainer.max_epochs=1", "model.trainable_stages=1", "data.cache_features=true")
    cfg = apply_overrides(base, [f"data.root={root}", "data.cache_batch_size=3", "trainer.batch_size=4"])
    train(cfg)
    assert batches == [3]
    torch.testing.assert_close(outputs[0], outputs[1], rtol=1e-3, atol=1e-4)  # far below float16 storage
