# make demo: set up a fresh Debian machine, then run the main job on its embedded default.
# make test: set up, then run the test suite.
# Set-up (idempotent): gfortran and GSL from apt-get where missing (as root), a virtual
# environment in .venv, the package built with meson-python and installed with its test extras.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# meson and ninja are installed into the venv; meson-python finds them on PATH
export PATH := $(abspath $(VENV))/bin:$(PATH)
STAMP := $(VENV)/.installed
# fast local build (-march=native); wheels keep the portable default
BUILD_ARGS ?= -Csetup-args=-Dnative=true
SOURCES := $(wildcard fortran/*.f90) fortran/f2cmap meson.build meson.options pyproject.toml $(wildcard pyexp/*.py) pyexp/_build_info.py.in catalog/observed_shapes.csv

.PHONY: demo test setup system-packages verify bench clean

demo: setup
	$(VENV)/bin/pyexp demo

test: setup
	$(VENV)/bin/pytest -q

verify: setup
	$(VENV)/bin/pyexp verify

bench: setup
	$(VENV)/bin/pyexp bench

setup: $(STAMP)

system-packages:
	@if ! command -v gfortran >/dev/null 2>&1 || ! [ -e /usr/include/gsl/gsl_version.h ]; then \
	  echo "installing gfortran and GSL with apt-get"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq gfortran libgsl-dev; \
	fi

$(STAMP): $(SOURCES) | system-packages
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q meson-python meson ninja numpy
	$(PY) -m pip install -q --no-build-isolation $(BUILD_ARGS) '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) build
