# Two commands do all the set-up on a fresh Debian machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test setup system-deps clean

demo: $(STAMP)
	$(VENV)/bin/grasp-daemon demo

test: $(STAMP)
	$(VENV)/bin/python -m pytest

setup: $(STAMP)

# open3d needs libusb at import time; systemd-analyze checks the unit in tests.
system-deps:
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	fi

$(STAMP): pyproject.toml | system-deps
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) build *.egg-info
