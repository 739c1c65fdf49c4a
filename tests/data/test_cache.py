"""The resized-image cache (data.cache_dir): identical samples, real hits, invalidation, robustness."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
import torch

from depthbins.data import resample
from depthbins.data.cache import PyramidCache
from depthbins.data.datamodule import KittiDataModule
from depthbins.data.kitti.raw_dataset import KittiRawDataset, KittiTestDataset
from depthbins.data.kitti.splits import read_split_file

H, W = 64, 192


def _train_set(root, split_dir, cache_dir=None, **kw):
    entries = read_split_file(split_dir / "train_files.txt")[:4]
    return KittiRawDataset(root, entries, H, W, is_train=True, cache_dir=cache_dir, **kw)


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], list):
            assert len(a[key]) == len(b[key]) and all(torch.equal(x, y) for x, y in zip(a[key], b[key])), key
        elif isinstance(a[key], torch.Tensor):
            assert torch.equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


@pytest.mark.parametrize("resampler", ["exact", "fast"])
@pytest.mark.parametrize("source_scales", [(0,), (0, 1, 2, 3)])
def test_cached_samples_equal_uncached_ones_and_hits_skip_decoding(kitti_tree, tmp_path, monkeypatch, resampler, source_scales):
    root, split_dir = kitti_tree
    plain = _train_set(root, split_dir, resampler=resampler, source_scales=source_scales)
    cached = _train_set(root, split_dir, tmp_path / "cache", resampler=resampler, source_scales=source_scales)
    indices = [0, 1, 2, 3, 4 + 0, 4 + 1]  # epoch 1 repeats lines 0, 1 with new flips
    first = [cached[i] for i in indices]  # misses: decoded, then stored
    assert any(f["flip"] for f in first) and not all(f["flip"] for f in first)
    assert len(list((tmp_path / "cache").rglob("*.npy"))) > 0
    for i, sample in zip(indices, first):
        _assert_same(sample, plain[i])

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded although cached")

    monkeypatch.setattr(resample, "decode_image", no_decoding)
    for i, sample in zip(indices, first):
        _assert_same(cached[i], sample)  # hits: read back bit for bit, nothing decoded


def test_test_set_cache_and_a_changed_image_is_decoded_again(kitti_copy, tmp_path):
    root, split_dir = kitti_copy
    entries = read_split_file(split_dir / "test_files.txt")[:2]
    cache_dir = tmp_path / "cache"
    ds = KittiTestDataset(root, entries, H, W, cache_dir=cache_dir)
    before = ds[0]["image"]
    assert torch.equal(before, KittiTestDataset(root, entries, H, W)[0]["image"])
    e = entries[0]
    path = root / e.folder / "image_02" / "data" / f"{e.frame:010d}.jpg"
    img = cv2.imread(str(path))
    cv2.imwrite(str(path), 255 - img)  # new content, new size/mtime: a new key
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    after = ds[0]["image"]
    assert not torch.equal(after, before)
    assert torch.equal(after, KittiTestDataset(root, entries, H, W)[0]["image"])


def test_unreadable_cache_files_are_misses_and_get_rewritten(tmp_path):
    image = tmp_path / "img.png"
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 255, (40, 60, 3), dtype=np.uint8))
    cache = PyramidCache(tmp_path / "cache")
    sizes = [(20, 30), (10, 15)]
    compute = lambda: resample.load_pyramid(image, sizes, "exact")  # noqa: E731
    expected = compute()
    first = cache.get(image, sizes, "exact", False, compute)
    file = cache.file(cache.key(image, sizes, "exact", False))
    for bad in (b"", b"garbage", None):
        if bad is None:  # a valid array of the wrong length
            np.save(file, np.zeros(7, np.uint8))
        else:
            file.write_bytes(bad)
        again = cache.get(image, sizes, "exact", False, compute)
        assert all(np.array_equal(a, b) for a, b in zip(again, expected))
        assert np.load(file).size == sum(a.size for a in expected)  # rewritten
    assert all(np.array_equal(a, b) for a, b in zip(first, expected))
    assert cache.key(image, sizes, "exact", True) != cache.key(image, sizes, "exact", False) != cache.key(image, sizes[:1], "exact", False)


def test_unwritable_cache_warns_once_and_loads_anyway(tmp_path):
    image = tmp_path / "img.png"
    cv2.imwrite(str(image), np.full((40, 60, 3), 7, np.uint8))
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    cache = PyramidCache(blocker)
    sizes = [(20, 30)]
    with pytest.warns(UserWarning, match="cannot write the image cache"):
        out = cache.get(image, sizes, "fast", False, lambda: resample.load_pyramid(image, sizes, "fast"))
    assert out[0].shape == (20, 30, 3)
    cache.get(image, sizes, "fast", False, lambda: resample.load_pyramid(image, sizes, "fast"))  # no second warning


def test_cache_dir_inside_the_dataset_is_refused(kitti_tree):
    root, split_dir = kitti_tree
    with pytest.raises(ValueError, match=r"data.cache_dir=.* is inside data.root; the cache never writes into the dataset"):
        KittiDataModule(root=root, split_dir=split_dir, cache_dir=str(root / "cache"))
