"""No file from outside runs code; results are written atomically; a full disk says so; a
non-finite checkpoint is never written."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from depthbins.data.errors import DataError
from depthbins.files import UnsafeFileError, WriteError, atomic_write_text, load_torch_file


class Payload:
    """What an attacker pickles: unpickling it runs a shell command that creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path
    assert not path.exists(), "a loaded file ran its payload"


def _evil_checkpoint(path: Path, marker: Path) -> Path:
    torch.save({"state_dict": {}, "depthbins_config": {"bins": 8}, "x": Payload(marker)}, path)
    return path


def test_a_torch_file_with_a_payload_is_refused_naming_it(tmp_path, marker):
    path = _evil_checkpoint(tmp_path / "evil.ckpt", marker)
    with pytest.raises(UnsafeFileError, match=r"evil.ckpt: refused to load this checkpoint.*\(posix.system\)"):
        load_torch_file(path)


def test_eval_predict_and_notebooks_load_modules_safely(tmp_path, marker):
    from depthbins.config import ConfigError
    from depthbins.stack import load_module

    path = _evil_checkpoint(tmp_path / "evil.ckpt", marker)
    with pytest.raises(ConfigError, match="refused to load"):
        load_module(path)


def test_monodepth2_weight_files_are_loaded_safely(tmp_path, marker):
    from depthbins.networks.monodepth2_weights import load_monodepth2

    for name in ("encoder.pth", "depth.pth", "pose_encoder.pth", "pose.pth"):
        torch.save({"height": 192, "evil": Payload(marker)}, tmp_path / name)
    with pytest.raises(UnsafeFileError, match="encoder.pth: refused to load this Monodepth2 weight file"):
        load_monodepth2(object(), tmp_path)


def test_truncated_and_foreign_files_are_data_errors(tmp_path):
    good = tmp_path / "good.ckpt"
    torch.save({"a": torch.ones(1000)}, good)
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(good.read_bytes()[:1500])
    with pytest.raises(DataError, match="cut.ckpt: cannot read the checkpoint.*truncated"):
        load_torch_file(cut)
    (tmp_path / "text.ckpt").write_text("hello")
    with pytest.raises(DataError, match="text.ckpt: cannot read"):
        load_torch_file(tmp_path / "text.ckpt")
    with pytest.raises(DataError, match="does not exist"):
        load_torch_file(tmp_path / "nope.ckpt")


# ------------------------------------------------------------------ gt_depths.npz
def _maps():
    rng = np.random.default_rng(0)
    return [rng.random((5, 7)).astype(np.float32), rng.random((4, 9)).astype(np.float32)]


def test_ground_truth_round_trips_without_pickles(tmp_path):
    from depthbins.data.kitti.ground_truth import load_gt_depths, save_gt_depths

    path = save_gt_depths(_maps(), tmp_path / "gt_depths.npz")
    with np.load(path, allow_pickle=False) as f:  # plain arrays only
        assert sorted(f.keys()) == ["depths", "format", "shapes"]
    for a, b in zip(load_gt_depths(path), _maps()):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(FileExistsError):
        save_gt_depths(_maps(), path)


def test_monodepth2_object_array_files_still_load(tmp_path):
    from depthbins.data.kitti.ground_truth import load_gt_depths

    data = np.empty(2, dtype=object)
    data[:] = _maps()
    np.savez_compressed(tmp_path / "md2.npz", data=data)  # what export_gt_depth.py writes
    for a, b in zip(load_gt_depths(tmp_path / "md2.npz"), _maps()):
        np.testing.assert_array_equal(a, b)
    np.savez_compressed(tmp_path / "same_size.npz", data=np.stack([_maps()[0]] * 3))
    assert len(load_gt_depths(tmp_path / "same_size.npz")) == 3


def test_a_ground_truth_file_with_a_payload_is_refused_everywhere(kitti_copy, marker):
    from depthbins.data.check import check_dataset
    from depthbins.data.kitti.ground_truth import load_gt_depths

    root, split_dir = kitti_copy
    gt = split_dir / "gt_depths.npz"
    data = np.empty(2, dtype=object)
    data[:] = [_maps()[0], Payload(marker)]
    np.savez_compressed(gt, data=data)
    with pytest.raises(UnsafeFileError, match=r"gt_depths.npz\[data\]: refused to load: its pickle names posix.system"):
        load_gt_depths(gt)
    problems = [str(p) for p in check_dataset(root, split_dir, workers=1, decode=False)]  # depthbins-check-data
    assert any("gt_depths.npz" in p and "refused to load" in p for p in problems)
    from depthbins.data.datamodule import KittiDataModule

    dm = KittiDataModule(str(root), str(split_dir), 64, 192)
    dm.setup("test")
    with pytest.raises(UnsafeFileError):
        dm.gt_depths


def test_a_ground_truth_array_of_non_arrays_is_refused(tmp_path):
    from depthbins.data.kitti.ground_truth import load_gt_depths

    data = np.empty(2, dtype=object)
    data[:] = [_maps()[0], "not a map"]
    np.savez_compressed(tmp_path / "odd.npz", data=data)
    with pytest.raises(DataError, match=r"entry 1 is not a 2-D numeric depth map"):
        load_gt_depths(tmp_path / "odd.npz")


@pytest.mark.slow
def test_the_command_line_paths_refuse_payloads(kitti_tree, tmp_path, marker):
    """depthbins-eval, depthbins-train ckpt_path=… and depthbins-check-data, as a user runs them."""
    import shutil

    from tests.app.helpers import BIN, data_args, env

    evil = _evil_checkpoint(tmp_path / "evil.ckpt", marker)
    from tests.app import warm

    run = lambda *a: warm.run([str(BIN / a[0]), *a[1:]], env=env(), timeout=300)  # noqa: E731
    out = run("depthbins-eval", f"ckpt_path={evil}")
    assert out.returncode != 0 and "refused to load" in out.stderr
    out = run("depthbins-train", *data_args(kitti_tree), "debug=fast", f"ckpt_path={evil}", f"hydra.run.dir={tmp_path / 'run'}")
    assert out.returncode != 0 and "refused to load" in out.stdout + out.stderr
    root, split_dir = kitti_tree
    copy = tmp_path / "splits"
    shutil.copytree(split_dir, copy)
    data = np.empty(1, dtype=object)
    data[:] = [Payload(marker)]
    np.savez_compressed(copy / "gt_depths.npz", data=data)
    out = run("depthbins-check-data", "data=kitti", f"data.root={root}", f"data.split_dir={copy}", "decode=false")
    assert out.returncode == 1 and "refused to load" in out.stdout


# ------------------------------------------------------------------ atomic writes, full disk
def test_atomic_write_replaces_whole_files_and_keeps_the_old_one_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "status.json"
    atomic_write_text(target, json.dumps({"status": "running"}))
    assert json.loads(target.read_text()) == {"status": "running"}
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    # a full disk: the temporary file sits on /dev/full, whose writes fail with ENOSPC
    import tempfile

    def on_dev_full(prefix, suffix, dir):
        return os.open("/dev/full", os.O_WRONLY), str(Path(dir) / f"{prefix}x{suffix}")

    monkeypatch.setattr(tempfile, "mkstemp", on_dev_full)
    with pytest.raises(WriteError, match="no space left on the device for .*status.json"):
        atomic_write_text(target, json.dumps({"status": "completed", "pad": "x" * 100_000}))
    assert json.loads(target.read_text()) == {"status": "running"}  # intact, not truncated
    assert sorted(p.name for p in tmp_path.iterdir()) == ["status.json"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_full_disk_while_checkpointing_is_reported_and_keeps_the_previous_file(tmp_path):
    from depthbins.lightning.checkpointing import AtomicCheckpointIO

    io = AtomicCheckpointIO()
    path = tmp_path / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "global_step": 1}, path)
    before = path.read_bytes()
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.symlink_to("/dev/full")  # the checkpoint's temporary file lands on a full device
    with pytest.raises(WriteError, match=r"no space left on the device for .*last.ckpt .*it needs about"):
        io.save_checkpoint({"state_dict": {"w": torch.zeros(2**20)}, "global_step": 2}, path)
    assert path.read_bytes() == before and not tmp.is_symlink()


def test_a_non_finite_checkpoint_is_never_written(tmp_path):
    from depthbins.lightning.checkpointing import AtomicCheckpointIO, NonFiniteCheckpoint

    io = AtomicCheckpointIO()
    path = tmp_path / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "global_step": 1}, path)
    before = path.read_bytes()
    bad = {"state_dict": {"w": torch.ones(3), "v": torch.tensor([1.0, float("nan")])}, "optimizer_states": [{"state": {0: {"exp_avg": torch.tensor([float("inf")])}}}], "global_step": 7}
    with pytest.raises(NonFiniteCheckpoint, match=r"refused to write .*last.ckpt at step 7: 2 of 3 tensors hold NaN/Inf \(first: state_dict.v\)"):
        io.save_checkpoint(bad, path)
    assert path.read_bytes() == before


def test_a_partial_checkpoint_left_by_a_killed_save_is_removed_by_the_next_save(tmp_path):
    import subprocess
    import sys

    from depthbins.lightning.checkpointing import AtomicCheckpointIO, remove_stale_temporaries

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".last.ckpt.tmp-{dead}"
    stale.write_bytes(b"\0" * 1024)  # what SIGKILL during torch.save leaves
    mine = tmp_path / f".other.ckpt.tmp-{os.getpid()}"
    mine.write_bytes(b"")  # this process's own temporary is never touched
    notes = tmp_path / ".notes.tmp-x"
    notes.write_text("keep")  # not a pid: not ours to judge
    AtomicCheckpointIO().save_checkpoint({"state_dict": {"w": torch.ones(3)}, "global_step": 1}, tmp_path / "last.ckpt")
    assert not stale.exists() and mine.exists() and notes.exists() and (tmp_path / "last.ckpt").is_file()
    assert remove_stale_temporaries(tmp_path) == []


def test_a_run_without_room_for_one_checkpoint_is_refused_before_its_first_step(tmp_path, monkeypatch, caplog):
    import depthbins.lightning.checkpointing as ckpt

    model = torch.nn.Sequential(torch.nn.Conv2d(3, 64, 3), torch.nn.BatchNorm2d(64), torch.nn.Conv2d(64, 512, 3))  # ~3 MB
    optimizer = torch.optim.Adam(model.parameters())
    model(torch.rand(2, 3, 8, 8)).mean().backward()
    optimizer.step()  # Adam's two moments now exist, as in every checkpoint after the first step
    saved = tmp_path / "state.pt"
    torch.save({"state_dict": model.state_dict(), "optimizer_states": [optimizer.state_dict()]}, saved)
    needed = ckpt.state_bytes(model)
    assert 0.9 < needed / saved.stat().st_size < 1.1  # the estimate made before any step

    callback = ckpt.LastCheckpoint(str(tmp_path / "checkpoints"))
    monkeypatch.setattr(ckpt, "free_bytes", lambda folder: needed - 1)
    with pytest.raises(WriteError, match=rf"no room for a checkpoint in {tmp_path / 'checkpoints'}: one is about 3 MB, and 3 MB is free there; free some space"):
        callback.on_fit_start(None, model)
    monkeypatch.setattr(ckpt, "free_bytes", lambda folder: 2 * needed)
    with caplog.at_level("WARNING", logger="depthbins"):
        callback.on_fit_start(None, model)
    assert "has room for 2 checkpoint(s)" in caplog.text and "the run keeps up to 4" in caplog.text
    caplog.clear()
    monkeypatch.setattr(ckpt, "free_bytes", lambda folder: ckpt.KEPT * needed)
    with caplog.at_level("WARNING", logger="depthbins"):
        callback.on_fit_start(None, model)
    assert caplog.text == ""
