# Quick start: `make demo` and `make test`; both set up .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench bench-fast clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[test,game]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/treemocap demo --out demo_out

test: $(STAMP)
	$(BIN)/pytest

bench: $(STAMP)
	$(BIN)/treemocap bench --out report --tree-seeds 3

bench-fast: $(STAMP)
	$(BIN)/pytest benchmarks --benchmark-enable --benchmark-only -o addopts=""

clean:
	rm -rf $(VENV) demo_out report
