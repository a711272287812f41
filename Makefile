# camnet: two commands for a new user, `make demo` and `make test` (and `make test-fast` while editing).
# Each creates .venv and installs what it needs when it is missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.camnet-installed
# The metric's kernels compiled ahead of time (one-shot `clusterhead select` without numba's 0.9 s
# start; clusterhead/kernels_aot.py): rebuilt when a kernel file changes, ~1 min.
KERNELS := clusterhead/core/_aot_kernels.json
KERNEL_SOURCES := $(addprefix clusterhead/core/,kernels.py occlusion.py metric.py geometry.py selection.py)
OUT    ?= out

export PYTHONDONTWRITEBYTECODE := 1

.PHONY: demo test test-fast lint bench venv kernels clean recordings check-recordings

venv: $(STAMP) $(KERNELS)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@# GenICam (Aravis) support needs PyGObject, which builds against Debian's
	@# gobject-introspection; install it when those headers are present.
	@if pkg-config --exists gobject-introspection-1.0 cairo 2>/dev/null; then \
	  $(PY) -m pip install -q -e '.[dev,genicam]'; \
	else echo "note: GenICam support skipped (apt-get install libgirepository1.0-dev libcairo2-dev gir1.2-aravis-0.8)"; fi
	@$(VENV)/bin/rerun analytics disable >/dev/null 2>&1 || true
	@touch $@

kernels: $(KERNELS)

$(KERNELS): $(STAMP) $(KERNEL_SOURCES) clusterhead/kernels_aot.py
	$(PY) -m clusterhead.kernels_aot

# Rerun's usage analytics stay off for everything camnet runs.
ANALYTICS_OFF = $(VENV)/bin/rerun analytics disable >/dev/null 2>&1 || true

demo: $(STAMP)
	@$(ANALYTICS_OFF)
	$(PY) -m clusterhead.demo --out $(OUT)

# Every test (what CI runs, ~10 min); test-fast only the tier that starts no process and opens no
# socket, in under a minute (tests/support/tiers.py says which test is in which).
test: $(STAMP)
	@$(ANALYTICS_OFF)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

test-fast: $(STAMP)
	@$(ANALYTICS_OFF)
	$(PY) -m ruff check .
	$(PY) -m pytest -q -m "not process and not slow"

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP) $(KERNELS)
	@$(ANALYTICS_OFF)
	$(PY) -m benchmarks

# Regenerate the bundled sessions from their recipes (docs/recordings.md); the check (~3 min)
# rebuilds them in a temporary folder and compares them byte for byte.
recordings: $(STAMP)
	$(PY) -m recordings.build all

check-recordings: $(STAMP)
	$(PY) -m recordings.build all --check

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis clusterhead/core/_aot_kernels*
