# Every target that needs Python first makes sure .venv exists and holds the project with its
# test extras; the stamp file is rebuilt whenever pyproject.toml changes, so targets stay idempotent.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
ARGS   ?=

.PHONY: run test lint bench clean firmware

$(PY):
	python3 -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/hexapod serve $(ARGS)

test: $(STAMP)
	@# tests/firmware builds the firmware and runs its cmocka unit tests (make -C firmware test) among the rest;
	@# they skip, naming the Debian package, where gcc or libcmocka-dev is missing.
	$(PY) -m pytest $(ARGS)

# The host build, the STM32F103 and QEMU images (see firmware/Makefile).
firmware:
	$(MAKE) -C firmware all

lint: $(STAMP)
	$(VENV)/bin/ruff check kinematics protocol service tests bench
	$(VENV)/bin/mypy --strict kinematics protocol
	@# The control core, the daemon, the REST API's channel, the commands and the calibration are held to the same
	@# standard as the pure packages.
	$(VENV)/bin/mypy --strict service/core service/controller.py service/link.py service/api service/calibrate \
		service/daemon service/commands.py service/threads.py service/bus

bench: $(STAMP)
	@# -P: bench/ must not come first on sys.path, where bench/kinematics.py and bench/protocol.py would shadow
	@# the packages they measure.
	@for b in bench/*.py; do echo "== $$b"; $(PY) -P $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis build *.egg-info firmware/build
