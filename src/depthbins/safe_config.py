"""A config that came from a file is data: it never chooses code.

A checkpoint carries the config it was trained with (``depthbins_config``) and a run directory its
``.hydra/config.yaml``; ``depthbins-eval``, ``-predict``, ``-eval-pose``, the notebooks and
``resume=`` rebuild the model and data from them with ``hydra.utils.instantiate``, which calls
whatever ``_target_`` it finds. A shared checkpoint could name ``torch.load``, ``os.system`` or
``subprocess.run`` there, and :func:`torch.load`'s ``weights_only=True`` cannot see it: the danger
is in the config, not the pickle.

:func:`checked` resolves such a config and walks every node; each ``_target_`` must be

- one that depthbins' own config groups use (every ``_target_`` in the installed ``conf/``:
  the package's classes, ``torch.optim.Adam``, Lightning's trainer and callbacks, …), or
- a class defined in the ``depthbins`` package itself (its callbacks and heads), or
- named in ``$DEPTHBINS_TRUSTED_TARGETS`` (comma-separated), for a user's own classes — a choice
  made by the person running the command, never by the file.

Anything else is refused with a :class:`~depthbins.config.ConfigError` naming the key, before
anything is built. The resolved, checked config is what the caller instantiates, so nothing can
resolve differently afterwards.
"""

from __future__ import annotations

import functools
import importlib
import os
import re
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from depthbins.config import ConfigError

TRUSTED_ENV = "DEPTHBINS_TRUSTED_TARGETS"
_TARGET_LINE = re.compile(r"^\s*_target_:\s*([A-Za-z_][\w.]*)\s*(?:#.*)?$", re.MULTILINE)


def find_config_dir() -> Path:
    """Where the configs are: ``$DEPTHBINS_CONFIG_DIR``; else the repository's top-level ``conf/``
    (a source checkout or an editable install, where it is the source); else the copy a wheel
    ships as package data (``depthbins/conf``, read through ``importlib.resources``)."""
    if os.environ.get("DEPTHBINS_CONFIG_DIR"):
        return Path(os.environ["DEPTHBINS_CONFIG_DIR"]).resolve()
    checkout = Path(__file__).resolve().parents[2] / "conf"
    if (checkout / "train.yaml").is_file():
        return checkout
    from importlib.resources import files

    packaged = Path(str(files("depthbins").joinpath("conf")))  # an installed wheel is unzipped on disk
    return packaged.resolve() if (packaged / "train.yaml").is_file() else checkout


@functools.lru_cache(maxsize=4)
def _config_targets(conf_dir: str) -> frozenset[str]:
    found: set[str] = set()
    for path in Path(conf_dir).rglob("*.yaml"):
        found.update(_TARGET_LINE.findall(path.read_text(errors="replace")))
    return frozenset(found)


def trusted_targets() -> frozenset[str]:
    """The ``_target_`` values of the installed config groups and of ``$DEPTHBINS_TRUSTED_TARGETS``."""
    extra = {t.strip() for t in os.environ.get(TRUSTED_ENV, "").split(",") if t.strip()}
    return _config_targets(str(find_config_dir())) | extra


def _is_package_class(target: str) -> bool:
    """A class defined in the depthbins package (importing a depthbins module runs only our code)."""
    if not target.startswith("depthbins."):
        return False
    module_name, _, name = target.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError):
        return False
    return isinstance(obj, type) and getattr(obj, "__module__", "").split(".")[0] == "depthbins"


def target_problems(node: Any, where: str = "") -> list[str]:
    """``key: why`` for every ``_target_`` in a plain (resolved) container that is not trusted."""
    trusted = trusted_targets()
    problems: list[str] = []

    def walk(value: Any, path: str) -> None:
        if isinstance(value, dict):
            for key, child in value.items():
                here = f"{path}.{key}" if path else str(key)
                if key == "_target_":
                    if not isinstance(child, str):
                        problems.append(f"{here}={child!r} is not a class name")
                    elif child not in trusted and not _is_package_class(child):
                        problems.append(f"{here}={child!r} is not one of depthbins' own classes or the targets its configs use")
                else:
                    walk(child, here)
        elif isinstance(value, (list, tuple)):
            for i, child in enumerate(value):
                walk(child, f"{path}[{i}]")

    walk(node, where)
    return problems


def checked(cfg: DictConfig | dict | Any, source: str, prefix: str = "") -> DictConfig:
    """``cfg`` resolved and checked (see the module docstring), as a new DictConfig to instantiate.

    Args:
        cfg: a config read from a file (a checkpoint's ``depthbins_config``, a run's saved config).
        source: what it came from, for the message (``"…/last.ckpt"``, ``"resume=…"``).
        prefix: the key path of ``cfg`` inside the full config (``"model"``), for the message.

    Raises:
        ConfigError: an untrusted ``_target_`` (every one is named) or a config that cannot be resolved.
    """
    try:
        plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, (DictConfig, ListConfig)) else OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)
    except Exception as err:  # an interpolation that does not resolve, a missing value
        raise ConfigError(f"{source}: its config cannot be read as plain values ({type(err).__name__}: {str(err).splitlines()[0]})") from None
    problems = target_problems(plain, prefix)
    if problems:
        raise ConfigError(
            f"{source}: refused to build from this config: " + "; ".join(problems) + ". A config read from a checkpoint or a run "
            f"directory is data and never chooses the code that runs; nothing was built. If the class is your own, trust it "
            f"explicitly with {TRUSTED_ENV}=<module.Class>[,…]."
        )
    return OmegaConf.create(plain)
