"""The package's layers (docs/architecture.md): no module imports one from a layer above its own."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "depthbins"

#: Bottom to top, as docs/architecture.md draws them (a top-level module or sub-package per name).
LAYERS = [
    {"errors", "files", "precision", "compiling", "layers"},
    {"geometry"},
    {"discretization", "uncertainty"},
    {"config", "safe_config"},
    {"losses", "networks", "metrics", "data"},
    {"model", "staging", "plots"},
    {"lightning"},
    {"stack", "notebook_utils"},
    {"app"},
    {"cli"},
]
LEVEL = {name: k for k, names in enumerate(LAYERS) for name in names}


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno


def test_every_module_has_a_layer_and_imports_only_from_its_own_or_lower_ones():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts == ("__init__",):
            continue
        own = parts[0]
        assert own in LEVEL, f"{path}: {own} has no layer in docs/architecture.md (and LAYERS here)"
        for module, line in _imports(path):
            if not module.startswith("depthbins."):
                continue
            other = module.split(".")[1]
            if other != own and LEVEL.get(other, -1) > LEVEL[own]:
                upward.append(f"{path.relative_to(PACKAGE)}:{line} ({own}, layer {LEVEL[own]}) imports {module} (layer {LEVEL[other]})")
    assert not upward, "\n".join(upward)


def test_the_layers_are_the_documented_ones():
    doc = (PACKAGE.parents[1] / "docs" / "architecture.md").read_text()
    for names in LAYERS:
        for name in names:
            assert f"`{name}`" in doc, f"docs/architecture.md does not name {name}"


#: What a quoted timing looks like: "1.3 s a step", "25 ms", "3× faster", "10–25 % of a step", a
#: bootstrap interval "[0.98, 1.05]". Figures belong in bench/records/, not in the code or its configs.
TIMING = re.compile(r"\d(?:\.\d+)? ?(?:ms|s a step|s per step)\b|\d(?:\.\d+)? ?[×x] (?:faster|slower)|\d ?% (?:faster|slower|of a)"
                    r"|\[\d\.\d{2,}, \d\.\d{2,}\]")


def test_no_module_or_config_quotes_a_timing():
    root = PACKAGE.parents[1]
    found = [f"{path.relative_to(root)}:{n}: {line.strip()[:100]}"
             for path in sorted([*PACKAGE.rglob("*.py"), *(root / "conf").rglob("*.yaml")])
             for n, line in enumerate(path.read_text().splitlines(), 1) if TIMING.search(line)]
    assert not found, "\n".join(found)
