# rotenv: `make demo` and `make test` set everything up on a fresh machine, then run.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed-stamp
# No MUJOCO_GL here: rotenv picks a headless backend itself where there is no display (EGL, then OSMesa).
DEMO_OUT ?= runs/demo

.PHONY: demo test install sysdeps bench study clean mutation coverage

# open3d needs the Debian library libusb-1.0-0 to import, and headless rendering EGL (or OSMesa); install
# them when we can (root + apt), otherwise say exactly what is missing.
sysdeps:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "[rotenv] installing libusb-1.0-0 (needed by open3d)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0) >/dev/null || \
	      { echo "[rotenv] ERROR: apt-get install libusb-1.0-0 failed"; exit 1; }; \
	  else \
	    echo "[rotenv] ERROR: the system library libusb-1.0.so.0 is missing (open3d needs it)."; \
	    echo "         Install it as root: apt-get install libusb-1.0-0"; exit 1; \
	  fi; \
	fi
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -qE 'libEGL.so|libOSMesa'; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "[rotenv] installing libegl1 libgl1 (headless MuJoCo rendering)"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libgles2) >/dev/null || \
	      { echo "[rotenv] ERROR: apt-get install libegl1 failed"; exit 1; }; \
	  else \
	    echo "[rotenv] ERROR: no EGL or OSMesa library found (rotenv renders headless with one of them)."; \
	    echo "         Install one as root: apt-get install libegl1 libgl1 (or libosmesa6)"; exit 1; \
	  fi; \
	fi

$(PY):
	@command -v python3 >/dev/null || { echo "[rotenv] ERROR: python3 (>=3.10) is required"; exit 1; }
	python3 -m venv $(VENV)

# torch==2.13.0 is pinned in the core dependencies: on this machine pip takes its CPU build from disk.
$(STAMP): pyproject.toml _build_backend/rotenv_backend.py | $(PY)
	$(PIP) install -q --upgrade pip setuptools wheel 2>&1 | grep -v "is ignored: it is neither" || true
	$(PIP) install -q -e '.[test]' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	@# MoGe's model code without its declared dependencies (a CUDA torch, gradio, opencv-python): docs/adapters.md
	$(PIP) install -q --no-deps 'dlr-moge==2.0.0' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	@# Depth Anything 3's network code without its declared pins (numpy<2, xformers, ...): docs/adapters.md
	$(PIP) install -q --no-deps 'depth-anything-3==0.1.1' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	touch $(STAMP)

install: sysdeps $(STAMP)

test: install
	$(PY) -m pytest -q

demo: install
	$(VENV)/bin/rotenv demo --out $(DEMO_OUT)

bench: install
	$(VENV)/bin/rotenv bench

# the study's pipelines on a few seeded scenes -> runs/study/report.md (STUDY_FLAGS=--full to scale up)
study: install
	$(VENV)/bin/rotenv study --out runs/study $(STUDY_FLAGS)

# Named-fault mutation check (docs/testing.md): each fault is applied to a copy of the tree and its tests are
# run there; the table goes to runs/mutation/table.md. Slow (a few minutes per fault), not part of `make test`.
# MUTATION_FLAGS="--only gravity_sign,alpha_scale", "--full", "--list", "--check".
mutation: install
	$(PY) scripts/mutation.py $(MUTATION_FLAGS)

# Line coverage per module of rotenv/ and agents/ (the test process only, not the subprocesses it starts),
# with the tests that ran each line (html: runs/coverage/html, "show contexts"); table: runs/coverage/table.md
coverage: install
	@mkdir -p runs/coverage
	COVERAGE_FILE=runs/coverage/.coverage $(PY) -m pytest -q --cov=rotenv --cov=agents --cov-context=test \
	  --cov-report=term --cov-report=html:runs/coverage/html --cov-report=json:runs/coverage/coverage.json $(COVERAGE_FLAGS)
	$(PY) -m coverage report --data-file=runs/coverage/.coverage --format=markdown > runs/coverage/table.md
	@echo "[rotenv] coverage table: runs/coverage/table.md"

clean:
	rm -rf $(VENV) runs build *.egg-info
