"""Locating ``conf/`` and running Hydra apps."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable

import hydra
from omegaconf import OmegaConf

import depthbins.app.rundir  # noqa: F401  (registers ${depthbins_run_token:} before composition)
from depthbins.safe_config import find_config_dir  # user config folders add to it (--config-dir, hydra.searchpath)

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
