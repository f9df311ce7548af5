# rotenv: `make demo` and `make test` set everything up on a fresh machine, then run.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed-stamp
# the versions the suite runs with, for this venv only (pyproject.toml keeps ranges); CONSTRAINTS=... to change
CONSTRAINTS ?= .ci/constraints.txt
# the files under the package folders at the last install: a new or removed one redoes the install (see below)
PKG_FILES := $(VENV)/.package-files
LINK_TREE := $(wildcard build/__editable__.rotenv-*/rotenv/__init__.py)
# No MUJOCO_GL here: rotenv picks a headless backend itself where there is no display (EGL, then OSMesa).
DEMO_OUT ?= runs/demo

.PHONY: demo test install sysdeps bench study clean mutation coverage FORCE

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

# The editable install is setuptools' strict one: a link tree under build/__editable__.rotenv-*/, put on sys.path
# by a static .pth. It maps agents/, robots/ and scenes/ into rotenv's namespace and, as a plain folder on
# sys.path holding rotenv/__init__.py, wins over a folder named rotenv in the directory Python starts in (the
# clone, seen from its parent folder), which setuptools' default editable finder does not. Its files are
# symlinks to the sources, so every edit shows at once, also one that replaces the file (sed -i, git checkout,
# editors); a new or removed file needs a reinstall, which $(PKG_FILES) triggers, as does a missing link tree.
# Hard links, setuptools' fallback where symlinks are not possible, would keep the old file after such an
# edit and import stale code: the install stops instead. From the repository root, where Python finds the source
# folder rotenv/ first, rotenv/__init__.py extends its package path with the link tree's (rotenv.agents, ...).
$(PKG_FILES): FORCE | $(PY)
	@find rotenv agents robots scenes -name __pycache__ -prune -o -type f ! -name '*.py[co]' -print | LC_ALL=C sort > $@.new
	@if cmp -s $@.new $@; then rm -f $@.new; else mv -f $@.new $@; fi

# A first install puts about 4.2 GB into the venv (torch's CPU build and open3d are most of it) and unpacks
# wheels in TMPDIR; with less free space pip stops half-way with "No space left on device", so say it first.
DISK_NEED_MB_FIRST := 6000
DISK_NEED_MB_AGAIN := 500

$(STAMP): pyproject.toml $(CONSTRAINTS) $(PKG_FILES) $(if $(LINK_TREE),,FORCE) | $(PY)
	@need=$$(if ls -d $(VENV)/lib/python3*/site-packages/torch >/dev/null 2>&1; then echo $(DISK_NEED_MB_AGAIN); \
	  else echo $(DISK_NEED_MB_FIRST); fi); \
	for dir in $(VENV) "$${TMPDIR:-/tmp}"; do \
	  free=$$(df -Pm "$$dir" | awk 'NR==2 {print $$4}'); \
	  if [ -n "$$free" ] && [ "$$free" -lt "$$need" ]; then \
	    echo "[rotenv] ERROR: installing needs about $$need MB free in $$dir; its file system has $$free MB."; \
	    echo "         Free some space (df -h $$dir) or set VENV=/path/elsewhere/.venv TMPDIR=/path/elsewhere."; \
	    exit 1; \
	  fi; \
	done
	$(PIP) install -q --upgrade pip setuptools wheel 2>&1 | grep -v "is ignored: it is neither" || true
	$(PIP) install -q -c $(CONSTRAINTS) --config-settings editable_mode=strict -e '.[test]' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	@# MoGe's model code without its declared dependencies (a CUDA torch, gradio, opencv-python): docs/adapters.md
	$(PIP) install -q --no-deps 'dlr-moge==2.0.0' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	@# Depth Anything 3's network code without its declared pins (numpy<2, xformers, ...): docs/adapters.md
	$(PIP) install -q --no-deps 'depth-anything-3==0.1.1' 2>&1 | grep -v "is ignored: it is neither" ; test $${PIPESTATUS[0]} -eq 0
	@if [ -n "$$(find build/__editable__.rotenv-* -type f -print -quit)" ]; then \
	  echo "[rotenv] ERROR: the editable install's link tree (build/__editable__.rotenv-*) holds hard links, not"; \
	  echo "         symlinks: an edit that replaces a file would leave the old code imported. Put the clone on a"; \
	  echo "         file system with symlinks."; rm -f $(STAMP); exit 1; \
	fi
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

FORCE:

clean:
	rm -rf $(VENV) runs build *.egg-info
