# navsuite: every target creates .venv and installs what it needs when it is missing.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TASK ?= follow_line
EPISODES ?= 200
SEED ?= 0
export MUJOCO_GL ?= egl

.PHONY: help sysdeps venv test bench teacher video train demos clean

help:
	@echo "make test                 run the test suite (sets up .venv first)"
	@echo "make train TASK=follow_line  the main job (see README)"
	@echo "make teacher TASK=...     evaluate the privileged teacher"
	@echo "make video TASK=...       one teacher episode to runs/videos/TASK.mp4"
	@echo "make bench                environment speed benchmarks -> experiments/results/"

# Headless OpenGL: EGL through Mesa is normally present; OSMesa is installed only when missing.
sysdeps:
	@if ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libOSMesa.so'; then \
		echo "sysdeps: EGL and OSMesa present"; \
	else \
		echo "sysdeps: installing headless GL libraries"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libosmesa6 >/dev/null; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_env.py --out experiments/results/bench_env.json
	$(BIN)/python benchmarks/bench_grid.py --out experiments/results/bench_grid.json

teacher: $(STAMP)
	$(BIN)/python -m navsuite teacher --task $(TASK) --episodes $(EPISODES) --seed $(SEED)

video: $(STAMP)
	$(BIN)/python -m navsuite video --task $(TASK) --policy teacher --seed $(SEED) --out runs/videos/$(TASK).mp4

train:
	@echo "make train: the imitation pipeline (issue 4) has not landed yet; see README.md" >&2; exit 2

clean:
	rm -rf $(VENV) *.egg-info
