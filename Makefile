# Every target creates what it needs on first use from nothing but python3.11 (and python3.13
# for `make test-next`).
PYTHON ?= python3.11
# Blender 5.1+ runs Python 3.13. The first interpreter below that really is 3.13 (a pyenv shim
# named python3.13 exists even when pyenv would refuse to run it, so each is tried, not just
# looked up); override with `make test-next PYTHON_NEXT=/path/to/python3.13`.
ifndef PYTHON_NEXT
NEXT_CANDIDATES := python3.13 $(wildcard $(HOME)/.pyenv/versions/3.13*/bin/python3.13) \
	/root/.pyenv/versions/3.13.0/bin/python3.13
IS_313 = $(shell $(1) -c "import sys; sys.exit(sys.version_info[:2] != (3, 13))" \
	>/dev/null 2>&1 && echo $(1))
PYTHON_NEXT := $(firstword $(foreach p,$(NEXT_CANDIDATES),$(call IS_313,$(p))))
endif
VENV := .venv
PY := $(VENV)/bin/python
LTS_VENV := .venv-lts
LTS_PY := $(LTS_VENV)/bin/python
NEXT_VENV := .venv-next
NEXT_PY := $(NEXT_VENV)/bin/python

.PHONY: demo test check build test-lts test-next print-python-next bench bench-full fuzz venv venv-lts venv-next clean

# The editable install maps the repository root to `constrained_unwrap` (see pyproject.toml);
# --no-deps because the pinned requirements are installed first and must not be replaced.
$(VENV)/.installed: requirements-dev.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $@

$(LTS_VENV)/.installed: requirements-lts.txt pyproject.toml
	$(PYTHON) -m venv $(LTS_VENV)
	$(LTS_PY) -m pip install --quiet --upgrade pip
	$(LTS_PY) -m pip install --quiet -r requirements-lts.txt
	$(LTS_PY) -m pip install --quiet --no-deps -e .
	touch $@

$(NEXT_VENV)/.installed: requirements-next.txt pyproject.toml
	@test -n "$(PYTHON_NEXT)" || { echo "make test-next needs Python 3.13 (Blender 5.1+):" \
		"none of $(NEXT_CANDIDATES) runs; pass PYTHON_NEXT=/path/to/python3.13"; exit 1; }
	$(PYTHON_NEXT) -m venv $(NEXT_VENV)
	$(NEXT_PY) -m pip install --quiet --upgrade pip
	$(NEXT_PY) -m pip install --quiet -r requirements-next.txt
	$(NEXT_PY) -m pip install --quiet --no-deps -e .
	touch $@

venv: $(VENV)/.installed

venv-lts: $(LTS_VENV)/.installed

venv-next: $(NEXT_VENV)/.installed

demo: $(VENV)/.installed
	$(TEST_ENV) $(PY) tools/demo.py

# Tests and the demo run with one BLAS thread: OpenBLAS's threads only contend on two cores (a generated
# LSCM case took 8.8 s wall and 14 s of CPU with them, 4.8 s and 4.5 s without), and the
# fuzz oracle's hang limit is CPU time.
TEST_ENV := OPENBLAS_NUM_THREADS=1

test: $(VENV)/.installed
	$(TEST_ENV) $(PY) -m pytest -q

# The fast set for feedback while editing, under 2 minutes on two cores: every test not
# marked `slow` (about 1.5 s or more each; `make test` runs those too).
check: $(VENV)/.installed
	$(TEST_ENV) $(PY) -m pytest -q -m "not slow"

# Thousands of generated cases (tests/fuzz_strategies.py) judged by an independent oracle
# (tests/fuzz_oracle.py): a table of outcomes per family, fuzz_out/summary.json with every
# failing case. Seeded: `$(PY) tools/fuzz.py --seed S --replay FAMILY:INDEX` rebuilds one.
FUZZ_SEED ?= 0
FUZZ_CASES ?= 4200
fuzz: $(VENV)/.installed
	$(TEST_ENV) $(PY) tools/fuzz.py --seed $(FUZZ_SEED) --cases $(FUZZ_CASES) --out fuzz_out

# Downloads the scipy/xatlas wheels into wheels/, checks them against the manifest and
# builds + validates dist/constrained_unwrap-<version>.zip with Blender's own builder.
build: $(VENV)/.installed
	$(PY) tools/build_extension.py

# Blender-facing tests (marker `blender`) on bpy 4.2 LTS, the oldest supported Blender.
test-lts: $(LTS_VENV)/.installed
	$(TEST_ENV) $(LTS_PY) -m pytest -q -m blender

# The whole suite on the newest bpy (Python 3.13, numpy 2.x, scipy 1.17 like Blender 5.1+),
# not only `-m blender` as test-lts: numpy and scipy differ from the dev venv here, so the
# solver tests are not repeats. The extension-build test installs the zip's cp313 wheels into
# this bpy.
# The Python 3.13 test-next would use (empty when none runs): lets .ci/run decide.
print-python-next:
	@echo $(PYTHON_NEXT)

test-next: $(NEXT_VENV)/.installed
	$(TEST_ENV) $(NEXT_PY) -m pytest -q

# Benchmark-only peers (libigl) go into the same venv on first `make bench`; `make test` never
# installs or needs them.
$(VENV)/.bench-installed: requirements-bench.txt $(VENV)/.installed
	$(PY) -m pip install --quiet -r requirements-bench.txt
	touch $@

bench: $(VENV)/.bench-installed
	$(PY) benchmarks/run.py
	$(PY) benchmarks/arap_bench.py
	$(PY) benchmarks/abf_bench.py
	$(PY) benchmarks/deform_bench.py
	$(PY) benchmarks/handles_frame.py

bench-full: $(VENV)/.bench-installed
	$(PY) benchmarks/run.py --full
	$(PY) benchmarks/arap_bench.py --full
	$(PY) benchmarks/abf_bench.py --full
	$(PY) benchmarks/deform_bench.py
	$(PY) benchmarks/handles_frame.py

clean:
	rm -rf dist build
