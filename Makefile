# Two commands do all the set-up on a fresh Debian machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed
# The core alone (no simulator extra) on another Python: `make test-core CORE_PYTHON=python3.12`.
CORE_PYTHON ?= python3.12
CORE_VENV := .venv-core
CORE_STAMP := $(CORE_VENV)/.installed

.PHONY: demo test test-core setup system-deps clean

# The sorting demo (a mixed table of cups, bowls, plates, bottles and boxes cleared into bins):
# change this one line to DEMO_CONFIG ?= config/sorting.yaml (or run make demo DEMO_CONFIG=config/sorting.yaml).
DEMO_CONFIG ?= config/default.yaml

demo: $(STAMP)
	$(VENV)/bin/grasp-daemon demo --config $(DEMO_CONFIG)

test: $(STAMP)
	$(VENV)/bin/python -m pytest

# Simulator tests skip themselves there (pybullet is not installed); the wheel test already
# ran under `make test`, which builds its own Python 3.12 venv.
test-core: $(CORE_STAMP)
	$(CORE_VENV)/bin/python -m pytest --ignore=tests/test_install.py

setup: $(STAMP)

# open3d needs libusb at import time; the service tests run systemd-analyze,
# whose verify checks that ExecReload's /bin/kill (procps) exists.
system-deps:
	@missing=""; \
	ldconfig -p | grep -q libusb-1.0.so.0 || missing="$$missing libusb-1.0-0"; \
	command -v systemd-analyze >/dev/null || missing="$$missing systemd"; \
	test -x /bin/kill || missing="$$missing procps"; \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages:$$missing"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi

$(STAMP): pyproject.toml | system-deps
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[sim,test]'
	touch $(STAMP)

$(CORE_STAMP): pyproject.toml | system-deps
	test -x $(CORE_VENV)/bin/python || $(CORE_PYTHON) -m venv $(CORE_VENV)
	$(CORE_VENV)/bin/pip install -q --upgrade pip
	$(CORE_VENV)/bin/pip install -q -e '.[test]'
	touch $(CORE_STAMP)

clean:
	rm -rf $(VENV) $(CORE_VENV) build dist *.egg-info
