# robocal: `make demo` runs the two-stage calibration on the bundled data,
# `make test` runs the test suite. Both create .venv when it is missing.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-full bench bench-peers venv clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/robocal demo --overwrite --out results/demo   # a rerun replaces the last demo

# CI runs the reduced sizes (slow scenario tests run at their quick size).
test: $(STAMP)
	$(PY) -m pytest -q -n 2 -p no:cacheprovider

test-full: $(STAMP)
	ROBOCAL_FULL=1 $(PY) -m pytest -q -n 2

# Peer libraries (mealpy, pyswarms, roboticstoolbox-python, pybotics) pin other
# numpy versions, so they live in their own environments; the benchmarks drive
# them by subprocess and skip a peer, saying so, when it is missing.
bench-peers:
	sh bench/peers/setup.sh
	test -x .venv-kin-peers/bin/python || $(PYTHON) -m venv .venv-kin-peers
	.venv-kin-peers/bin/pip install -q roboticstoolbox-python pybotics pin example-robot-data pytorch-kinematics

bench: $(STAMP)
	mkdir -p bench/out
	for f in bench/*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) results .pytest_cache
