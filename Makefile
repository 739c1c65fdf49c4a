# depthbins — set up, test, benchmark, train.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# Tests run on the CPU with offline trackers; xdist spreads them over the two cores.
TEST_ENV := WANDB_MODE=offline WANDB_SILENT=true CUDA_VISIBLE_DEVICES= OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: install test test-fast bench train clean

install: $(BIN)/depthbins-train

$(BIN)/depthbins-train: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

test: install
	$(TEST_ENV) $(BIN)/python -m pytest -n 2 --durations=15

test-fast: install
	$(TEST_ENV) $(BIN)/python -m pytest -n 2 -m "not slow"

bench: install
	$(BIN)/python bench/train_step.py
	$(BIN)/python bench/loader.py
	$(BIN)/python bench/evaluation.py
	$(BIN)/python bench/eval_e2e.py

train: install
	WANDB_MODE=$${WANDB_MODE:-offline} $(BIN)/depthbins-train

clean:
	rm -rf $(VENV) .pytest_cache
