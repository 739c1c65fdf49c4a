"""The documentation site: ``make docs`` builds it offline and strictly, the API reference lists every
public class and module, a broken link fails the build, and (where Chromium is installed) the built
pages render in a real browser (``docs/check_site.py``, ``make docs-check``)."""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

# no network in the build: a proxy that refuses every connection makes any fetch fail loudly
OFFLINE = {"http_proxy": "http://127.0.0.1:9", "https_proxy": "http://127.0.0.1:9", "HTTP_PROXY": "http://127.0.0.1:9",
           "HTTPS_PROXY": "http://127.0.0.1:9", "no_proxy": "", "NO_PROXY": ""}


def make_docs(site: Path, cwd: Path = REPO, **env_extra: str) -> subprocess.CompletedProcess:
    """``make docs`` itself, with this interpreter's environment and the site in ``site``."""
    env = dict(os.environ, **OFFLINE, **env_extra)
    return subprocess.run(["make", "-s", "docs", f"BIN={BIN}", f"SITE={site}"], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def site(tmp_path_factory, worker_id) -> Path:
    """The site, built once per test session: xdist workers share one build (under a lock), since
    each build also writes the API pages into docs/api/."""
    from depthbins.files import exclusive_lock

    base = tmp_path_factory.getbasetemp()
    out = (base if worker_id == "master" else base.parent) / "docs_site"
    with exclusive_lock(out.with_suffix(".lock")):
        if not (out / "index.html").is_file():
            built = make_docs(out)
            assert built.returncode == 0, (built.stdout + built.stderr)[-4000:]
            assert f"built {out}/index.html" in built.stdout
    return out


def public_modules() -> list[str]:
    import depthbins

    names = ["depthbins"] + [m.name for m in pkgutil.walk_packages(depthbins.__path__, "depthbins.")]
    return sorted(n for n in names if not any(part.startswith("_") for part in n.split(".")))


def public_classes() -> list[str]:
    found = []
    for name in public_modules():
        module = importlib.import_module(name)
        for attr, obj in vars(module).items():
            if inspect.isclass(obj) and obj.__module__ == name and not attr.startswith("_"):
                found.append(f"{name}.{attr}")
    return found


def inventory(site: Path) -> dict[str, set[str]]:
    from sphinx.util.inventory import InventoryFile

    with open(site / "objects.inv", "rb") as f:
        inv = InventoryFile.load(f, "", lambda base, uri: uri)
    return {kind: set(entries) for kind, entries in inv.items()}


@pytest.mark.slow
def test_make_docs_builds_every_page_offline_and_the_api_lists_every_public_class_and_module(site):
    inv = inventory(site)
    classes = public_classes()
    assert len(classes) > 90  # the package's ~100 public classes, not an empty walk
    missing = [c for c in classes if c not in inv["py:class"] and c not in inv.get("py:exception", set())]
    assert not missing, f"public classes the API reference does not list: {missing}"
    assert set(public_modules()) <= inv["py:module"]
    for must in ("depthbins.discretization.adaptive.BinsGenerator", "depthbins.losses.objective.SelfSupervisedObjective",
                 "depthbins.metrics.eigen_metric.EigenDepthMetric", "depthbins.data.datamodule.KittiDataModule",
                 "depthbins.lightning.module.DepthModule"):
        assert must in inv["py:class"]
    # every guide of docs/ is a page, with its equations as MathJax input and MathJax itself local
    for page in sorted(p.stem for p in (REPO / "docs").glob("*.md")):
        assert (site / f"{page}.html").is_file(), page
    paper = (site / "paper.html").read_text()
    assert paper.count('class="math notranslate nohighlight"') >= 8  # Eqs. 1-4, 6, 7-9, 10, 11
    assert not re.search(r"""<script[^>]+src="https?://""", paper), "a page loads a script from the network"
    assert '<script defer="defer" src="_static/mathjax/tex-chtml.js">' in paper and (site / "_static" / "mathjax" / "tex-chtml.js").is_file()
    # a docstring's cross-reference became a link to its target
    adaptive = (site / "api" / "depthbins.discretization.adaptive.html").read_text()
    assert 'href="depthbins.discretization.base.html#depthbins.discretization.base.ProbabilityEstimator"' in adaptive


def test_every_page_of_docs_starts_with_the_command_a_user_runs():
    pages = sorted((REPO / "docs").glob("*.md"))
    assert len(pages) >= 12
    for page in pages:
        lines = [line for line in page.read_text().splitlines() if line.strip()]
        assert lines[0].startswith("# ") and lines[1] == "```bash", f"{page.name}: a title, then a bash block of its commands"


def test_a_broken_link_fails_the_strict_build(tmp_path):
    """The same configuration on a copy of one guide with a link to a page that does not exist (and the
    API reference cut to one module, via DEPTHBINS_DOCS_MODULES, to keep it quick)."""
    docs = tmp_path / "docs"
    docs.mkdir()
    shutil.copy(REPO / "docs" / "conf.py", docs / "conf.py")
    shutil.copytree(REPO / "docs" / "_static", docs / "_static")
    (docs / "index.md").write_text("# Home\n\n```{toctree}\nguide\napi/index\n```\n")
    (docs / "guide.md").write_text("# A guide\n\n```bash\ndepthbins-train\n```\n\nSee [the missing page](missing_page.md).\n")
    shutil.copy(REPO / "Makefile", tmp_path / "Makefile")
    built = make_docs(tmp_path / "site", cwd=tmp_path, DEPTHBINS_DOCS_MODULES="depthbins.errors")
    assert built.returncode != 0
    assert "missing_page.md" in built.stderr and "guide.md" in built.stderr
    (docs / "guide.md").write_text("# A guide\n\n```bash\ndepthbins-train\n```\n\nSee [the home page](index.md).\n")
    again = make_docs(tmp_path / "site", cwd=tmp_path, DEPTHBINS_DOCS_MODULES="depthbins.errors")
    assert again.returncode == 0, again.stderr[-3000:]


@pytest.mark.slow
def test_the_built_site_renders_in_headless_chromium(site):
    sys.path.insert(0, str(REPO / "docs"))
    try:
        import check_site
    finally:
        sys.path.remove(str(REPO / "docs"))
    executable = check_site.chromium()
    if executable is None:
        pytest.skip("no Chromium on this machine: `make chromium` installs Debian's (docs-check needs it)")
    pytest.importorskip("playwright", reason="playwright is in the docs extra: pip install -e '.[docs]'")
    assert check_site.check(site, executable) == []
    # the checks can fail: a page without its equations is reported
    broken = {"index.html": {"equation": "mjx-container"}}
    assert check_site.check(site, executable, pages=broken) == ["index.html: no equation (mjx-container)"]
