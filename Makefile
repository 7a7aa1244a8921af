# Two commands on a fresh machine (Python 3.11, pip, Debian):
#   make bench   set up .venv, then play `pytest bench -k libero_goal` on the embedded default
#   make test    set up .venv, then run the unit, property and small simulator tests on two workers
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup bench test bench-all clean

setup: $(STAMP)

# Idempotent: reinstalls only when the pinned requirements or the project change.
$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# --no-compile: bytecode is written on first import instead, for the modules that are imported
	# (compiling all of torch and transformers up front took about a minute of set-up)
	$(BIN)/pip install --quiet --no-compile -r requirements.lock
	# openpi's client: --no-deps because its metadata pins numpy<2, which its code does not need
	$(BIN)/pip install --quiet --no-compile --no-deps openpi-client==0.1.2
	# inspect-ai (the `inspect` extra: `bridgelang export --format inspect`), its dependencies in the lock:
	# --no-deps because its metadata caps fsspec<=2026.6.0 (the lock has 2026.9.0, for huggingface_hub and
	# torch) and wants aiobotocore, which caps python-dateutil<3 (the lock has 4.0.0). Writing and reading logs
	# work without aiobotocore and s3fs (logs on S3 need them); `inspect view` imports them, so browse the logs
	# from an environment of its own: pip install inspect-ai==0.3.297
	$(BIN)/pip install --quiet --no-compile --no-deps inspect-ai==0.3.297
	$(BIN)/pip install --quiet --no-compile --no-deps -e .
	touch $(STAMP)

bench: setup
	MUJOCO_GL=egl $(BIN)/pytest bench -k libero_goal -n 2

# -n 2: the tests on two xdist workers, one BLAS thread each (conftest.py), not pinned to cores (the tests that
# start a bench of their own need both); about 10 minutes on 2 cores
test: setup
	MUJOCO_GL=egl $(BIN)/pytest tests -n 2

clean:
	rm -rf $(VENV)
