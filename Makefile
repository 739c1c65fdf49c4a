# depthbins — set up, test, benchmark, train.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# Tests run on the CPU with offline trackers; xdist spreads them over the two cores (worksteal: an idle
# worker takes tests from the other's queue; tests/conftest.py starts the longest modules first).
TEST_ENV := WANDB_MODE=offline WANDB_SILENT=true CUDA_VISIBLE_DEVICES= OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: install test test-fast bench train mini-core mini-tables docs docs-check chromium clean

install: $(BIN)/depthbins-train

# editable_mode=compat puts src/ on the path, so that Hydra finds depthbins' launchers in its plugin namespace
# (hydra_plugins.depthbins_launcher); the default editable mode hides namespace packages from its scan
$(BIN)/depthbins-train: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]' --config-settings editable_mode=compat
	@touch $@

test: install
	$(TEST_ENV) $(BIN)/python -m pytest -n 2 --dist worksteal --durations=15

test-fast: install
	$(TEST_ENV) $(BIN)/python -m pytest -n 2 --dist worksteal -m "not slow"

bench: install
	$(BIN)/python bench/train_step.py
	$(BIN)/python bench/head_ratio.py
	$(BIN)/python bench/peak_memory.py
	$(BIN)/python bench/flops.py
	$(BIN)/python bench/loader.py
	$(BIN)/python bench/folder_step.py
	$(BIN)/python bench/evaluation.py
	$(BIN)/python bench/eval_e2e.py
	$(BIN)/python bench/uncertainty_eval.py

train: install
	WANDB_MODE=$${WANDB_MODE:-offline} $(BIN)/depthbins-train

# The CPU-scale Tables 1 and 2 over 3 seeds (docs/results.md; not part of `make test`).
# mini-core: Table 1's 32-bin rows, ~7 CPU minutes per job on 2 cores (12 jobs);
# mini-tables: every mini_* row of both tables (~18 rows x 3 seeds, several CPU hours).
MINI_CORE := mini_t1_monodepth2,mini_t1_ud32,mini_t1_sid32,mini_t1_addv32
mini-core: install
	$(BIN)/python -m studies.mini_tables --rows $(MINI_CORE) --seeds 0,1,2 --parallel 2

mini-tables: install
	$(BIN)/python -m studies.mini_tables --rows 'glob(mini_*)' --seeds 0,1,2 --parallel 2 --out docs/results_all.md

# The documentation site (docs/conf.py says why Sphinx): the guides in docs/ and an API reference from
# every module's docstrings, into site/. Strict: a warning (a broken link, a missing page, a docstring
# reference that does not resolve) fails the build. Offline: nothing is fetched, MathJax is local.
SITE ?= site
docs:
	$(BIN)/python -m sphinx -b html -n -W --keep-going -q -d $(SITE)/.doctrees docs $(SITE)
	@echo "built $(SITE)/index.html"

# The built site opened in headless Chromium: navigation, an equation and a code block render on the
# index, a guide and an API page, with no console errors (docs/check_site.py; the suite runs it too).
docs-check: docs
	$(BIN)/python docs/check_site.py $(SITE)

# Debian's Chromium for docs-check (root; the browser Playwright drives, no download of its own)
chromium:
	command -v chromium >/dev/null || DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null || (DEBIAN_FRONTEND=noninteractive apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium)

clean:
	rm -rf $(VENV) .pytest_cache $(SITE) docs/api
