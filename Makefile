# Two commands on a fresh machine (Python 3.11, pip, Debian):
#   make bench   set up .venv, then play `pytest bench -k libero_goal` on the embedded default
#   make test    set up .venv, then run the unit, property and small simulator tests on two workers
#   make openvla-venv  set up .venv-openvla: OpenVLA's own pins (transformers 4.40.1), for the tests of its real code
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup bench test test-browser bench-all clean openvla-venv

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

# The reports rendered in headless Chromium (Debian's chromium package; .ci/run installs it): fails without it
test-browser: setup
	$(BIN)/pytest tests/test_report_browser.py -m browser

# OpenVLA's own model code (openvla-local on a real checkpoint, deploy.py) loads only under its pins:
# transformers 4.40.1, tokenizers 0.19.1, timm 0.9.16. A venv of its own beside .venv, with the simulator
# (the tests play LIBERO episodes in it) and this project --no-deps. torch 2.14.1 + torchvision 0.29.1 (a CUDA
# build that runs on the CPU): PyPI's torchvision does not import beside the CPU torch 2.13.0 of .venv (its _C.so
# links libtorch_cuda.so), and the CPU wheels' index is not reachable here. Prints what it installed, its time and size.
OPENVLA_VENV := .venv-openvla
OPENVLA_STAMP := $(OPENVLA_VENV)/.installed

openvla-venv: $(OPENVLA_STAMP)

$(OPENVLA_STAMP): requirements-openvla.lock pyproject.toml
	@start=$$(date +%s); \
	test -x $(OPENVLA_VENV)/bin/python || $(PYTHON) -m venv $(OPENVLA_VENV); \
	$(OPENVLA_VENV)/bin/pip install --quiet --no-compile -r requirements-openvla.lock && \
	$(OPENVLA_VENV)/bin/pip install --quiet --no-compile --no-deps -e . && \
	$(OPENVLA_VENV)/bin/pip freeze && \
	$(OPENVLA_VENV)/bin/python -c "import torchvision, timm, transformers; print('transformers', transformers.__version__, 'timm', timm.__version__, 'torchvision', torchvision.__version__)" && \
	echo "$(OPENVLA_VENV): $$(( $$(date +%s) - start )) s, $$(du -sh $(OPENVLA_VENV) | cut -f1)" && \
	touch $@

clean:
	rm -rf $(VENV) $(OPENVLA_VENV)
