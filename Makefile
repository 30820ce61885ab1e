# The two set-up commands of the README: `make run` and `make test`.
# Each bootstraps its own virtual environment in .venv on first use.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out/paper_1996

.PHONY: run test lint bench figures clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,dev,dask]'
	touch $(STAMP)

run: $(STAMP)  ## plan the built-in paper scenario; writes $(OUT)/plan.json, plan.png, coverage.png, report.md
	$(BIN)/baseloc run --out $(OUT)

test: $(STAMP)  ## the whole test suite
	$(BIN)/python -m pytest

lint: $(STAMP)  ## ruff and mypy on src/
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy src

bench: $(STAMP)  ## the benchmark suite; writes benchmarks/results/*.json and results.md
	$(BIN)/python benchmarks/run.py

figures: $(STAMP)  ## re-draw the figures of README.md and docs/ from fresh runs, and the ablation table
	$(BIN)/baseloc run --quiet --out out/paper_1996
	$(BIN)/baseloc run examples/paper_1996_free.yaml --quiet --out out/paper_1996_free
	mkdir -p docs/figures
	for s in paper_1996 paper_1996_free; do \
	  cp out/$$s/plan.png docs/figures/$${s}_plan.png; \
	  cp out/$$s/coverage.png docs/figures/$${s}_coverage.png; \
	done
	cp out/paper_1996/joints.png docs/figures/paper_1996_joints.png
	$(BIN)/python benchmarks/ablation.py > /dev/null  # the obstacle ablation table of docs/paper_scenario.md

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
