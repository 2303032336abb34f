# One command to set up and run the simulated stack, one to run the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
MISSION ?= mission_files/paper_exp1_dynamic_formation.yaml

.PHONY: demo demo-fly evaluate test setup lint bench clean clean-numba

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

setup: $(VENV)/.installed

demo: setup  ## the simulated stack in real time: station, SITL (NatNet mocap), companions; drive it
	$(VENV)/bin/groundstation sim $(MISSION)

demo-fly: setup  ## the same, flying the mission once unattended, then stopping
	$(VENV)/bin/groundstation sim $(MISSION) --fly

evaluate: setup  ## the same mission in fast time: table, metrics.json and plots in out/
	$(VENV)/bin/groundstation evaluate $(MISSION) --out out/$(notdir $(basename $(MISSION)))

test: setup  ## the test command CI runs (fast subset; slow/soak/bench markers excluded)
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check groundstation tests bench examples
	$(VENV)/bin/ruff format --check groundstation tests bench examples

bench: setup  ## benchmarks (not part of pass/fail)
	for b in bench/bench_*.py; do $(PY) $$b; done

clean:
	rm -rf out .pytest_cache .ruff_cache

clean-numba:  ## drop numba's compiled-kernel cache (after editing a kernel that others call)
	find groundstation -name '*.nbi' -delete -o -name '*.nbc' -delete
