"""Sphinx configuration of depthbins' documentation site (``make docs`` → ``site/``).

Sphinx rather than MkDocs: the package's docstrings are reStructuredText with Sphinx's own
cross-reference roles (``:class:`~depthbins.model.DepthPoseModel```, ``:func:`…```), which autodoc
renders and resolves as written, and its nitpicky mode (``-n -W``) fails the build on any reference
that does not resolve. The guides stay Markdown (MyST); the theme is PyData's, the one of the
libraries depthbins builds on. Everything is local: MathJax comes from ``sphinx-mathjax-offline``,
and no page loads a font, script or image from the network.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if (ROOT / "src" / "depthbins").is_dir():  # a checkout; an installed package is found as it is
    sys.path.insert(0, str(ROOT / "src"))

project = "depthbins"
author = "the depthbins developers"
copyright = "2026, the depthbins developers"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build"]

# --- Markdown pages (MyST): $…$ and $$…$$ maths, definition lists, heading anchors for [](#links)
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# --- the API reference: one page per module of the package, written by write_api_pages() below
# members defined in each module only (a re-export is documented where it is defined), documented or not
autodoc_default_options = {"members": True, "undoc-members": True, "ignore-module-all": True, "show-inheritance": True, "member-order": "bysource"}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# "Attributes:" sections as fields of their class, not as second descriptions of a dataclass's fields
napoleon_use_ivar = True
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
autoclass_content = "both"
# torch.nn.Module's own members (forward hooks, …) are not depthbins' API
autodoc_inherit_docstrings = False

# --- every reference into depthbins must resolve (``-n``); the libraries' own names have no
# inventory offline (no intersphinx), so references to them are not checked
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(torch|nn|F|lightning|L|pl|omegaconf|hydra|numpy|np|torchmetrics|kornia|cv2|PIL|matplotlib|plt|wandb|onnx|onnxruntime|submitit|optuna|pathlib|collections|typing|typing_extensions|abc|argparse|contextlib|dataclasses|enum|io|json|logging|os|signal|subprocess|threading|types|re|concurrent|multiprocessing|socket|fcntl|datetime|functools|itertools|random|math|numbers|warnings|tempfile|shutil|zipfile|builtins)(\..*)?"),
    (r"py:class", r"(Tensor|Path|DictConfig|ListConfig|Module|Callback|Trainer|LightningModule|LightningDataModule|Dataset|DataLoader|Sampler|Metric|ndarray|NDArray|Any|Callable|Iterable|Iterator|Sequence|Mapping|MutableMapping|Generator|Literal|Optional|Union|TypeVar|Self|T|K|V|np\.ndarray|Figure|Axes|Parameter|Optimizer|LRScheduler|Logger|Popen|Event|Thread|Lock|Namespace|Enum|ABC|TextIO|BinaryIO|IO|Protocol|NamedTuple|dtype|device|Size|Generator|Executor|Future)"),
    # a generic annotation the signature parser split (``dict[str, X]``) is not a reference
    (r"py:class", r".*\[.*"),
    (r"py:(class|obj|data)", r"(int|float|str|bool|bytes|dict|list|tuple|set|frozenset|object|type|None|Exception|ValueError|RuntimeError|KeyError|OSError|FileNotFoundError|TypeError|AssertionError)"),
]

# --- the site
html_theme = "pydata_sphinx_theme"
html_title = "depthbins"
html_static_path = ["_static"]
html_favicon = "_static/favicon.svg"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    "header_links_before_dropdown": 5,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
    # no version switcher, no icon links, nothing fetched from outside
    "icon_links": [],
}
html_context = {"default_mode": "light"}
html_show_sourcelink = False
html_copy_source = False


# --- API pages ------------------------------------------------------------------------------------
# One page per module, grouped by the package's layers (docs/architecture.md), written into docs/api/
# at every build from the package itself, so that a new module is in the reference without an edit
# here. (autosummary's recursive mode resolves ``depthbins.app.report.collect`` to the function the
# package re-exports, not to the module; walking the modules avoids that.)

API = Path(__file__).resolve().parent / "api"


def api_modules() -> list[str]:
    """Every public module of ``depthbins``, packages included, in import-path order
    (``DEPTHBINS_DOCS_MODULES=a,b`` keeps only those: a quick build while writing a page)."""
    import os
    import pkgutil

    import depthbins

    if os.environ.get("DEPTHBINS_DOCS_MODULES"):
        return sorted(os.environ["DEPTHBINS_DOCS_MODULES"].split(","))
    names = ["depthbins"]
    for info in pkgutil.walk_packages(depthbins.__path__, "depthbins."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def write_api_pages(app=None) -> None:
    API.mkdir(exist_ok=True)
    modules = api_modules()
    wanted = {f"{m}.rst" for m in modules} | {"index.rst"}
    for stale in API.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()
    for m in modules:
        _write(API / f"{m}.rst", f"{m}\n{'=' * len(m)}\n\n.. automodule:: {m}\n")
    groups: dict[str, list[str]] = {}
    for m in modules:
        top = m.split(".")[1] if m.count(".") else "depthbins"
        groups.setdefault(top, []).append(m)
    lines = ["API reference", "=============", "",
             "Every module of the package, generated from its docstrings; the layers and what each owns are "
             "in :doc:`../architecture`.", ""]
    for top, members in groups.items():
        title = "depthbins" if top == "depthbins" else f"depthbins.{top}"
        lines += [title, "-" * len(title), "", ".. toctree::", "   :maxdepth: 1", ""]
        lines += [f"   {m}" for m in members]
        lines.append("")
    _write(API / "index.rst", "\n".join(lines))


def _write(page: Path, text: str) -> None:
    """An unchanged page is left alone (it keeps Sphinx's cache); a changed one is replaced whole, so
    that two builds at once never read half a page."""
    import os

    if not page.is_file() or page.read_text() != text:
        tmp = page.with_name(f".{page.name}.{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, page)


def setup(app):
    app.connect("builder-inited", write_api_pages)
