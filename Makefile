# Every target creates (or reuses) .venv from pyproject.toml.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# pytest-xdist workers: one per core of the 2-core CI machine
TEST_WORKERS ?= 2

.PHONY: run test lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,plots]'
	touch $(STAMP)

# The main job, sized for a 2-core CPU: GAIL (lambda_cvar=0) on Reacher from the shipped
# demonstrations, 64 envs of one 50-step episode an iteration (3,200 pairs; the default batch is
# 50,000, for a GPU); RAIL at Table 1's lambda_cvar: python -m rail_jax.train env=reacher.
run: $(STAMP)
	$(BIN)/python -m rail_jax.train env=reacher lambda_cvar=0 num_envs=64 segment_steps=50 iterations=200

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal --durations=40

lint: $(STAMP)
	$(BIN)/ruff check rail_jax tests experiments

clean:
	rm -rf $(VENV) runs
