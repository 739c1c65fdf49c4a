"""Locating ``conf/`` and running Hydra apps."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path

import hydra
from omegaconf import OmegaConf

import depthbins.app.rundir  # noqa: F401  (registers ${depthbins_run_token:} before composition)

def find_config_dir() -> Path:
    """Where the configs are: ``$DEPTHBINS_CONFIG_DIR``; else the repository's top-level ``conf/``
    (a source checkout or an editable install, where it is the source); else the copy a wheel
    ships as package data (``depthbins/conf``, read through ``importlib.resources``). User config
    folders add to it as usual (``--config-dir``, ``hydra.searchpath``)."""
    if os.environ.get("DEPTHBINS_CONFIG_DIR"):
        return Path(os.environ["DEPTHBINS_CONFIG_DIR"]).resolve()
    checkout = Path(__file__).resolve().parents[3] / "conf"
    if (checkout / "train.yaml").is_file():
        return checkout
    from importlib.resources import files

    packaged = Path(str(files("depthbins").joinpath("conf")))  # an installed wheel is unzipped on disk
    return packaged.resolve() if (packaged / "train.yaml").is_file() else checkout


#: The config folder the entry points compose from (see :func:`find_config_dir`).
CONFIG_DIR = find_config_dir()


def _config_subdir(resume) -> str:
    """``.hydra`` for a new run; ``.hydra/resumed_<time>`` when resuming, so the original is kept."""
    if resume in (None, "None", "null", ""):
        return ".hydra"
    import time

    return f".hydra/resumed_{time.strftime('%Y-%m-%d_%H-%M-%S')}"


def _unless_null(value, default):
    """``value`` unless it is null/empty, else ``default`` (``oc.select`` keeps a present null)."""
    return default if value in (None, "None", "null", "") else value


if not OmegaConf.has_resolver("depthbins_config_subdir"):
    OmegaConf.register_new_resolver("depthbins_config_subdir", _config_subdir)
if not OmegaConf.has_resolver("depthbins_unless_null"):
    OmegaConf.register_new_resolver("depthbins_unless_null", _unless_null)


def hydra_app(config_name: str) -> Callable:
    """``@hydra.main`` over :data:`CONFIG_DIR`, with ``PROJECT_ROOT`` set to the folder holding it."""

    def decorate(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def main() -> None:
            if not (CONFIG_DIR / f"{config_name}.yaml").is_file():
                sys.exit(f"depthbins: cannot find {CONFIG_DIR / (config_name + '.yaml')}: this installation has no configs "
                         "(a wheel ships them as depthbins/conf); reinstall depthbins, or point DEPTHBINS_CONFIG_DIR at a conf/ folder")
            # logs/ and data/ go under the repository of a checkout, else under the working directory
            os.environ.setdefault("PROJECT_ROOT", str(CONFIG_DIR.parent) if (CONFIG_DIR.parent / "pyproject.toml").is_file() else os.getcwd())
            from depthbins.app.perf import tune_allocator

            tune_allocator()
            hydra.main(config_path=str(CONFIG_DIR), config_name=config_name, version_base="1.3")(fn)()

        return main

    return decorate
