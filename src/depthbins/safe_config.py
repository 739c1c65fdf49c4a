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
anything is built.

A config from a file is data *all the way down*: :func:`checked` resolves it once and refuses any
string that still holds ``${`` afterwards (an escaped ``\${…}`` in the file becomes a live
interpolation after one pass, and ``hydra.utils.instantiate`` resolves what it is given a second
time, so an ``oc.create`` made on that pass would never be checked). A checkpoint's config is
stored resolved, so there ``${`` is refused before any resolution (``interpolations=False``); a run
folder's ``.hydra/config.yaml`` is Hydra's unresolved record of the run and is resolved once. What
the caller instantiates therefore holds no interpolation at all.

Paths that *write* are never taken from a file: :func:`for_evaluation` keeps only the keys that
rebuilding a model and its data needs and drops the data's cache folder and synthetic-data
generator (the command line may name its own), and :func:`confine_writes` refuses a resumed run's
checkpoint, logger or trainer folder that lies outside the run directory.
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


def interpolation_problems(node: Any, where: str = "") -> list[str]:
    """``key=value`` for every string in a plain container that holds ``${`` (an interpolation,
    live or one resolution away from it)."""
    problems: list[str] = []

    def walk(value: Any, path: str) -> None:
        if isinstance(value, dict):
            for key, child in value.items():
                walk(child, f"{path}.{key}" if path else str(key))
        elif isinstance(value, (list, tuple)):
            for i, child in enumerate(value):
                walk(child, f"{path}[{i}]")
        elif isinstance(value, str) and "${" in value:
            problems.append(f"{path}={value[:80]!r}")

    walk(node, where)
    return problems


def _plain(cfg: Any, resolve: bool) -> Any:
    node = cfg if isinstance(cfg, (DictConfig, ListConfig)) else OmegaConf.create(cfg)
    return OmegaConf.to_container(node, resolve=resolve)


def checked(cfg: DictConfig | dict | Any, source: str, prefix: str = "", *, interpolations: bool = True) -> DictConfig:
    """``cfg`` resolved and checked (see the module docstring), as a new DictConfig to instantiate.

    Args:
        cfg: a config read from a file (a checkpoint's ``depthbins_config``, a run's saved config).
        source: what it came from, for the message (``"…/last.ckpt"``, ``"resume=…"``).
        prefix: the key path of ``cfg`` inside the full config (``"model"``), for the message.
        interpolations: whether ``cfg`` may hold interpolations to resolve (a run folder's Hydra
            record does); ``False`` refuses any ``${`` before resolving (a checkpoint's config is
            stored resolved).

    Raises:
        ConfigError: an untrusted ``_target_`` or an interpolation left after resolving (every one
            is named), or a config that cannot be resolved.
    """
    if not interpolations:
        try:
            raw = _plain(cfg, resolve=False)
        except Exception as err:
            raise ConfigError(f"{source}: its config cannot be read as plain values ({type(err).__name__}: {str(err).splitlines()[0]})") from None
        problems = interpolation_problems(raw, prefix)
        if problems:
            raise ConfigError(f"{source}: refused to build from this config: " + "; ".join(problems) + " holds an interpolation, "
                              "and a checkpoint's config is stored resolved; nothing was built. A config read from a file is data.")
    try:
        plain = _plain(cfg, resolve=True)
    except Exception as err:  # an interpolation that does not resolve, a missing value
        raise ConfigError(f"{source}: its config cannot be read as plain values ({type(err).__name__}: {str(err).splitlines()[0]})") from None
    left = interpolation_problems(plain, prefix)
    if left:
        raise ConfigError(f"{source}: refused to build from this config: " + "; ".join(left) + " is still an interpolation after "
                          "resolving it once (an escaped ${…} in the file); a config read from a file is data and never resolves twice. "
                          "Nothing was built.")
    problems = target_problems(plain, prefix)
    if problems:
        raise ConfigError(
            f"{source}: refused to build from this config: " + "; ".join(problems) + ". A config read from a checkpoint or a run "
            f"directory is data and never chooses the code that runs; nothing was built. If the class is your own, trust it "
            f"explicitly with {TRUSTED_ENV}=<module.Class>[,…]."
        )
    return OmegaConf.create(plain)


#: The parts of a checkpoint's config that rebuilding its model and data needs (besides its top-level values).
EVALUATION_KEYS = ("model", "data", "discretization")
#: Data keys that write files or choose where to — never taken from a file.
DATA_WRITE_KEYS = ("cache_dir", "synth")


def for_evaluation(cfg: DictConfig) -> DictConfig:
    """The part of a checked checkpoint config that ``depthbins-eval``/``-predict``/``-eval-pose``/
    ``-export`` and the notebooks rebuild from: ``model``, ``data`` and ``discretization`` and the
    top-level values (``bins``, ``min_depth``, …); no callbacks, loggers, trainer or paths. The data's
    ``cache_dir`` and ``synth`` are dropped (``None``): a folder a file names is never written; a
    ``data.cache_dir=…`` on the command line still applies."""
    kept = {k: v for k, v in OmegaConf.to_container(cfg).items() if k in EVALUATION_KEYS or not isinstance(v, (dict, list))}
    if isinstance(kept.get("data"), dict):
        for key in DATA_WRITE_KEYS:
            if key in kept["data"]:
                kept["data"][key] = None
    return OmegaConf.create(kept)


#: Keys of callbacks, loggers and the trainer that name a folder they write to.
WRITE_DIR_KEYS = ("dirpath", "save_dir", "dir", "default_root_dir", "log_dir", "root_dir")
#: Keys that name a file or sub-folder below such a folder.
WRITE_NAME_KEYS = ("name", "version", "filename", "sub_dir", "prefix")


def write_problems(cfg: DictConfig, run_dir: Path, sections: tuple[str, ...] = ("callbacks", "logger", "trainer")) -> list[str]:
    """``key=value`` for every folder that the ``sections`` of a resolved config would write to
    outside ``run_dir`` (an absolute or ``..`` path, or a name that climbs out of its folder)."""
    root = Path(run_dir).resolve()
    problems: list[str] = []

    def walk(value: Any, path: str) -> None:
        if isinstance(value, dict):
            for key, child in value.items():
                here = f"{path}.{key}"
                if key in WRITE_DIR_KEYS and isinstance(child, (str, Path)):
                    if not Path(child).expanduser().resolve().is_relative_to(root):
                        problems.append(f"{here}={str(child)!r}")
                elif key in WRITE_NAME_KEYS and isinstance(child, str) and (Path(child).is_absolute() or ".." in Path(child).parts):
                    problems.append(f"{here}={child!r}")
                else:
                    walk(child, here)
        elif isinstance(value, list):
            for i, child in enumerate(value):
                walk(child, f"{path}[{i}]")

    plain = OmegaConf.to_container(cfg, resolve=True)
    for section in sections:
        if section in plain:
            walk(plain[section], section)
    return problems


def confine_writes(cfg: DictConfig, run_dir: Path, source: str) -> None:
    """Refuse a resumed run whose saved config would write checkpoints, logs or trainer files
    outside its run directory (:func:`write_problems`), naming every key.

    Raises:
        ConfigError: a folder outside ``run_dir``.
    """
    problems = write_problems(cfg, run_dir)
    if problems:
        raise ConfigError(f"{source}: refused: " + "; ".join(problems) + f" would write outside the run directory {run_dir}. "
                          "A resumed run writes only inside its own directory; nothing was started.")
