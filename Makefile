# EgoTraj: `make test` runs the suite, `make demo` the end-to-end job on the embedded synthetic world.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.egotraj-installed

export HF_HUB_OFFLINE := 1
export HF_DATASETS_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1
export HF_HUB_DISABLE_TELEMETRY := 1

.PHONY: venv test lint bench clean sysdeps

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# Open3D 0.20 needs Debian's libusb-1.0-0 to import.
sysdeps:
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  (apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null || \
	  echo "warning: could not apt-get libusb-1.0-0; open3d may fail to import"; \
	fi

# torch is pinned here (not in the package metadata): on these machines 2.13.0 is the local CPU build,
# an unpinned torch would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e ".[dev]"
	touch $(STAMP)

venv: sysdeps $(STAMP)

test: venv
	$(PY) -m pytest -q

lint: venv
	$(VENV)/bin/ruff check egotraj_data builders models tests benchmarks

bench: venv
	$(PY) benchmarks/tokenizer.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
