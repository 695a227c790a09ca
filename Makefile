# Two commands matter: `make demo` and `make test`. Both set up .venv (and the system
# packages) on a fresh machine first. See README.md.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
APT_PKGS := libusb-1.0-0 chromium

.PHONY: demo test bench proto check-consumers setup sysdeps clean

setup: sysdeps $(STAMP)

# The viewer's WebXR page: three.js (and iwer, for its tests) pinned by viewer/xr/package-lock.json.
XR_STAMP := viewer/xr/node_modules/.installed
setup: $(XR_STAMP)
$(XR_STAMP): viewer/xr/package.json viewer/xr/package-lock.json
	@if command -v npm >/dev/null 2>&1; then cd viewer/xr && npm ci --no-audit --no-fund --silent && touch node_modules/.installed; \
	else echo "npm not found: the viewer's XR page (rocksupport view --xr-port) will be unavailable" >&2; fi

# System packages: open3d needs libusb; browser tests drive Debian's chromium.
sysdeps:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || python3.11 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24"
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

# Two pytest-xdist workers, one test file each at a time (module fixtures are built once;
# tests/conftest.py puts the browser and slow files first). pytest exits 5 when it
# collected nothing: that is a failure, said so plainly.
TEST_WORKERS ?= 2
test: setup
	@$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; exit $$rc

demo: setup
	$(PY) -m compute.demo

bench: setup
	$(PY) -m compute.cli bench

# Regenerate the committed gRPC stubs from proto/ (tests check they are current).
proto: setup
	$(PY) -m compute.service.codegen

# Headless Blender opens scene.usdc (separate venv: bpy is ~370 MB; not part of `make test`).
check-consumers: setup
	$(PY) -m usd_export.check_consumers

clean:
	rm -rf $(VENV) build *.egg-info
