# Fresh-machine entry points: `make demo` and `make test` (see README.md).
PYTHON ?= python3
VENV := .venv
ORACLE := .venv-oracle
STAMP := $(VENV)/.installed
ORACLE_STAMP := $(ORACLE)/.installed

.PHONY: setup oracle demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@ldconfig -p | grep -q 'libusb-1.0.so.0' || { echo "installing Debian's libusb-1.0-0 (needed by open3d)"; \
		apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null; }
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q -e '.[test]'
	@touch $@

# nuscenes-devkit pins numpy<2, so it lives in its own environment and is only called by tests, in a subprocess.
oracle: $(ORACLE_STAMP)

$(ORACLE_STAMP):
	@test -x $(ORACLE)/bin/python || $(PYTHON) -m venv $(ORACLE)
	$(ORACLE)/bin/python -m pip install -q nuscenes-devkit==1.2.0
	@touch $@

demo: setup
	$(VENV)/bin/python -m fusion.demo --out demo-output

test: setup oracle
	$(VENV)/bin/python -m pytest -q

bench: setup
	$(VENV)/bin/python bench/cameras.py
	$(VENV)/bin/python bench/extrinsics.py
	$(VENV)/bin/python bench/convert.py
	$(VENV)/bin/python bench/synth.py
	$(VENV)/bin/python bench/eval_vs_devkit.py

clean:
	rm -rf demo-output .pytest_cache
