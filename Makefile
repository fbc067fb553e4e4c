# bsl-workbench: `make demo` and `make test` set up .venv from nothing and run.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench clean llvm

$(STAMP): pyproject.toml
	@./.ci/install_llvm.sh || true
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/bsl demo

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m tests.benchmarks.run_all

clean:
	rm -rf $(VENV) build *.egg-info out
