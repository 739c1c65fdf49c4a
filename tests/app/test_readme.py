"""The README's commands, run as written.

Every fenced ``bash`` block of the README that follows a ``<!-- runnable -->`` line is taken apart
into its commands, which run one after the other in a fresh working folder, at tiny sizes, the way a
newcomer would type them. What the test adds, and only this:

- **where the data are**: ``/data/…`` is a folder of the working directory, holding the session's
  tiny synthetic KITTI-format tree as ``kitti_raw`` and its split files as ``splits/eigen_zhou``
  (``splits/eigen``: the test list alone, for ``depthbins-export-gt`` to write ``gt_depths.npz``);
  ``drive.mp4`` and ``street.jpg`` are made from the tree's frames;
- **which run**: ``<run>`` / ``<sweep>`` is the newest run / sweep folder under ``logs/train``;
- **tiny sizes**: ``depthbins-train`` gets :data:`TINY_TRAIN` appended (2 steps at 64×192 on the CPU,
  the embedded data generated at a fifth of KITTI's size, no ImageNet download, no compiling).

The blocks without the marker are the install and test commands (what CI runs), the KITTI-scale
sweeps of the paper's tables, the trained-uncertainty commands (tests/app/test_trained_uncertainty.py
trains the same groups; its Boot line names checkpoints by placeholder) and the docs commands
(tests/test_docs.py builds the site).
"""

from __future__ import annotations

import re
import shlex
import shutil
import sys
from pathlib import Path

import cv2
import pytest

from tests.app import warm
from tests.app.helpers import BIN, env

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
RUNNABLE = re.compile(r"^<!-- runnable -->\n```bash\n(.*?)^```", re.M | re.S)

#: What ``depthbins-train`` gets appended here: a smoke run's 2 steps, small batches, no loader
#: processes, and the two things this machine cannot do in a test (download ImageNet weights,
#: compile for minutes).
TINY_TRAIN = ["trainer=smoke", "data.height=64", "data.width=192", "data.batch_size=2", "data.num_workers=0",
              "data.persistent_workers=false", "logger=csv", "callbacks.visualize.every_n_steps=0",
              "model.depth_net.pretrained=false", "accel.compile=false"]
#: … and with the embedded data (no ``data=``), a tiny synthetic tree instead of the 10 drives × 50 frames
TINY_SYNTH = ["data.synth.drives=3", "data.synth.frames=8", "data.synth.test_drives=2", "data.synth.image_scale=0.2",
              "data.synth.azimuth_step=1.0"]


def runnable_blocks(text: str) -> list[list[list[str]]]:
    """The runnable blocks of a README, each as its commands (argument lists, comments dropped)."""
    blocks = []
    for body in RUNNABLE.findall(text):
        joined = re.sub(r"\\\n\s*", " ", body)
        blocks.append([cmd for line in joined.splitlines() if (cmd := shlex.split(line, comments=True))])
    return blocks


def test_the_readme_fits_one_screen_of_decisions_and_its_links_resolve():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert len(links) > 10
    assert not [link for link in links if not link.startswith("http") and not (REPO / link).exists()]
    blocks = runnable_blocks(text)
    assert len(blocks) >= 4 and sum(len(b) for b in blocks) >= 12
    # a runnable block is plain commands: no shell syntax the test would have to interpret
    for block in blocks:
        for cmd in block:
            assert not set(cmd) & {"&&", "||", "|", ";", ">", "<"}, cmd
            assert cmd[0].startswith("depthbins-") or cmd[:2] == ["python", "examples/onnx_predict.py"], cmd


def test_runnable_blocks_are_found_only_behind_their_marker():
    text = "x\n<!-- runnable -->\n```bash\ndepthbins-train a=1 \\\n    b=2   # note\n\ndepthbins-eval c=3\n```\n```bash\nnot-this\n```\n"
    assert runnable_blocks(text) == [[["depthbins-train", "a=1", "b=2"], ["depthbins-eval", "c=3"]]]


def _street_video(frames: list[Path], path: Path) -> None:
    images = [cv2.imread(str(f)) for f in frames]
    h, w = images[0].shape[:2]
    images = [cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA) for image in images]  # the dates differ in size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (w, h))
    for image in images:
        writer.write(image)
    writer.release()
    assert path.stat().st_size > 0


def _newest(folder: Path) -> Path:
    runs = sorted((p for p in folder.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
    assert runs, f"no run in {folder}"
    return runs[-1]


def _as_run_here(cmd: list[str], work: Path) -> list[str]:
    out = []
    for arg in cmd:
        arg = arg.replace("=/data/", f"={work}/data/")
        if "<run>" in arg:
            arg = arg.replace("logs/train/runs/<run>", str(_newest(work / "logs" / "train" / "runs")))
        if "<sweep>" in arg:
            arg = arg.replace("logs/train/multiruns/<sweep>", str(_newest(work / "logs" / "train" / "multiruns")))
        out.append(arg)
    if out[0] == "python":
        return [sys.executable, *out[1:]]
    out[0] = str(BIN / out[0])
    if cmd[0] == "depthbins-train":
        out += TINY_TRAIN + ([] if any(a.startswith("data=") for a in cmd) else TINY_SYNTH)
    return out


@pytest.mark.slow
def test_every_runnable_block_of_the_readme_runs_as_written(kitti_tree, tmp_path):
    root, split_dir = kitti_tree
    work = tmp_path / "work"
    (work / "data" / "splits" / "eigen").mkdir(parents=True)
    (work / "data" / "kitti_raw").symlink_to(root)
    (work / "data" / "splits" / "eigen_zhou").symlink_to(split_dir)
    shutil.copy(split_dir / "test_files.txt", work / "data" / "splits" / "eigen" / "test_files.txt")
    (work / "examples").symlink_to(REPO / "examples")
    frames = sorted(root.glob("*/*_sync/image_02/data/*.jpg"))
    _street_video(frames, work / "drive.mp4")
    shutil.copy(frames[0], work / "street.jpg")
    run_env = dict(env(), PROJECT_ROOT=str(work))

    ran = []
    for block in runnable_blocks(README.read_text()):
        for cmd in block:
            argv = _as_run_here(cmd, work)
            done = warm.run(argv, env=run_env, cwd=work, timeout=600)
            assert done.returncode == 0, f"README: {shlex.join(cmd)}\n$ {shlex.join(argv)}\n{(done.stdout + done.stderr)[-4000:]}"
            ran.append(cmd[0])
    # what the commands made is where the README says it is
    assert (work / "data" / "splits" / "eigen" / "gt_depths.npz").is_file()
    assert (work / "data" / "synthetic_kitti" / "splits" / "train_files.txt").is_file()  # the main job's own data
    assert (work / "data" / "mine").is_dir() and (work / "model.onnx").is_file()
    assert cv2.imread(str(work / "street_disp.png")) is not None
    sweeps = list((work / "logs" / "train" / "multiruns").iterdir())
    assert len(sweeps) == 1 and (sweeps[0] / "report.md").is_file()
    assert {"depthbins-train", "depthbins-eval", "depthbins-check-data", "depthbins-export-gt", "depthbins-prepare-video",
            "depthbins-export", "depthbins-report", "depthbins-predict", "python"} <= set(ran)
