# rink_sim developer commands. `make test` and `make demo` create .venv if it is missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: help venv test demo bench lint mutation faults clean

help:
	@echo "make demo   - install into .venv and render the finland scene to renders/finland.mp4"
	@echo "make test   - install into .venv and run the test suite"
	@echo "make bench  - run the benchmarks under benchmarks/"
	@echo "make lint   - ruff and mypy"
	@echo "make mutation - mutation testing (mutmut), a 3-in-10 sample; MUTATION_SAMPLE=10 for all"
	@echo "make faults - does any wiring test notice when the code ignores a parameter?"

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

# numba's compiled kernels (the safety QP's) are cached inside .venv while testing, not beside the
# sources: the suite writes nothing into the tree
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE=1 NUMBA_CACHE_DIR=$(abspath $(VENV))/numba-cache $(PY) -m pytest -q

demo: $(STAMP)
	$(PY) -m rink_sim run --scene finland

bench: $(STAMP)
	$(PY) benchmarks/bench_run.py
	$(PY) benchmarks/bench_controller.py
	$(PY) benchmarks/bench_render.py

lint: $(STAMP)
	$(VENV)/bin/ruff check rink_sim controllers tests benchmarks tools
	$(VENV)/bin/mypy

# slow, not part of CI (docs/testing.md)
MUTATION_SAMPLE ?= 3
mutation: $(STAMP)
	test -x $(VENV)/bin/mutmut || $(PY) -m pip install --quiet -e '.[mutation]'
	$(PY) tools/mutation.py all --sample $(MUTATION_SAMPLE) --max-children 2

faults: $(STAMP)
	$(PY) tools/param_faults.py

clean:
	rm -rf $(VENV) build *.egg-info
