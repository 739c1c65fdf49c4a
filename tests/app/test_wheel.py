"""A wheel carries its configs: built from the repository, installed into a clean venv (no editable
finder, no repository on the path), run from another folder, it composes train, eval and predict."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def _tracked_copy(dst: Path) -> Path:
    """The repository's tracked files in ``dst``: setuptools builds in ``<source>/build``, which
    must not be the checkout (a stale ``build/lib`` there would leak deleted modules into wheels)."""
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, timeout=60)
    names = [n for n in listed.stdout.decode().split("\0") if n] if listed.returncode == 0 else []
    if names:
        for name in names:
            if (ROOT / name).is_file():
                (dst / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(ROOT / name, dst / name)
    else:  # not a git checkout (an sdist): everything but what builds and runs leave behind
        shutil.copytree(ROOT, dst, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".venv", ".git", "build", "logs", "data", "*.egg-info", "__pycache__"))
    return dst


def test_the_wheel_composes_train_eval_and_predict_configs(tmp_path):
    wheels = tmp_path / "wheels"
    source = _tracked_copy(tmp_path / "source")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("depthbins-*.whl")
    with zipfile.ZipFile(wheel) as zf:  # exactly the package's modules: nothing stale, nothing missing
        packaged = {n for n in zf.namelist() if n.startswith("depthbins/") and n.endswith(".py")}
    assert packaged == {str(p.relative_to(ROOT / "src")) for p in (ROOT / "src" / "depthbins").rglob("*.py")}
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True, check=True).stdout.strip()
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", site, str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-2000:]
    assert (Path(site) / "depthbins" / "conf" / "train.yaml").is_file()
    # the dependencies come from this environment's site-packages, as a plain path entry: its .pth
    # files (the editable install's finder among them) are not processed
    env = dict(os.environ, PYTHONPATH=sysconfig.get_paths()["purelib"], WANDB_MODE="offline", HYDRA_FULL_ERROR="1")
    env.pop("DEPTHBINS_CONFIG_DIR", None)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run([str(python), "-c", "import depthbins, depthbins.cli._hydra as h; print(depthbins.__file__); print(h.CONFIG_DIR)"],
                           capture_output=True, text=True, env=env, cwd=elsewhere, timeout=300)
    assert where.returncode == 0, where.stderr[-2000:]
    module_file, config_dir = where.stdout.split()
    assert module_file.startswith(site) and config_dir == str(Path(site) / "depthbins" / "conf")
    # depthbins' launchers ship in Hydra's plugin namespace, where Hydra finds them
    found = subprocess.run([str(python), "-c", "from hydra.core.plugins import Plugins; import hydra_plugins.depthbins_launcher as m; "
                            "print(m.__file__); print(sorted(c for c in Plugins.instance().class_name_to_class if 'depthbins' in c))"],
                           capture_output=True, text=True, env=env, cwd=elsewhere, timeout=300)
    assert found.returncode == 0, found.stderr[-2000:]
    assert found.stdout.split("\n")[0].startswith(site)
    assert "'hydra_plugins.depthbins_launcher.LocalLauncher', 'hydra_plugins.depthbins_launcher.SlurmLauncher'" in found.stdout, found.stdout
    for app, args, expect in (("train", [], "_target_: depthbins.lightning.module.DepthModule"),
                              ("eval", ["ckpt_path=x.ckpt"], "ckpt_path: x.ckpt"),
                              ("predict", ["ckpt_path=x.ckpt", "input=a.png"], "input: a.png")):
        out = subprocess.run([str(python), "-m", f"depthbins.cli.{app}", *args, "--cfg", "job"], capture_output=True, text=True, env=env, cwd=elsewhere, timeout=300)
        assert out.returncode == 0, (app, out.stderr[-2000:])
        assert expect in out.stdout, (app, out.stdout[-1000:])
    # a user's config folder still adds to the packaged one
    mine = tmp_path / "myconf" / "experiment"
    mine.mkdir(parents=True)
    (mine / "mine.yaml").write_text("# @package _global_\nbins: 77\n")
    out = subprocess.run([str(python), "-m", "depthbins.cli.train", f"hydra.searchpath=[file://{tmp_path / 'myconf'}]", "experiment=mine", "--cfg", "job"],
                         capture_output=True, text=True, env=env, cwd=elsewhere, timeout=300)
    assert out.returncode == 0 and "bins: 77" in out.stdout, out.stderr[-2000:]
