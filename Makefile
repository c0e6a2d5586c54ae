# navsuite: every target creates .venv and installs what it needs when it is missing.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TASK ?= follow_line
TASKS ?= reach_flag follow_line reach_correct_object eat_all_disks
SAMPLES ?= 20000
TEST_SAMPLES ?= $(SAMPLES)
NET ?= fast
EPOCHS ?= 8
EPISODES ?= 200
FRAME_STACK ?= 1
QUERY ?= entropy
ROUNDS ?= 1
SEED ?= 0
BUDGET ?= smoke
export MUJOCO_GL ?= egl
# A Ray cluster for every parallel target (auto, local or HOST:PORT; docs/cluster.md); unset: local pools.
export NAVSUITE_RAY

.PHONY: help sysdeps venv ray-extra test test-ray bench teacher video train demos eval paper clean

help:
	@echo "make test                 run the test suite (sets up .venv first)"
	@echo "make test-ray             the Ray tests on a two-node cluster on this machine (installs the [ray] extra)"
	@echo "make train TASK=follow_line  the main job: demos -> imitation -> evaluation -> video (see README)"
	@echo "make demos [SAMPLES=20000] teacher demonstrations for the four MuJoCo tasks -> data/"
	@echo "make eval TASK=... CHECKPOINT=runs/...  evaluate a trained policy over EPISODES rounds"
	@echo "make teacher TASK=...     evaluate the privileged teacher"
	@echo "make video TASK=...       one teacher episode to runs/videos/TASK.mp4"
	@echo "make paper BUDGET=smoke|standard|full  every experiment of the paper, in order -> paper.md (docs/paper.md)"
	@echo "make bench                speed benchmarks (env, grid, imitation, TCP, DQN vs SB3, A3C, Ray) -> experiments/results/"
	@echo "NAVSUITE_RAY=auto|HOST:PORT  with demos, eval, train, paper: spread the work over a Ray cluster (docs/cluster.md)"

# Headless OpenGL: EGL through Mesa is normally present; OSMesa is installed only when missing.
sysdeps:
	@if ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libOSMesa.so'; then \
		echo "sysdeps: EGL and OSMesa present"; \
	else \
		echo "sysdeps: installing headless GL libraries"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libosmesa6 >/dev/null; \
	fi

# Exact versions of the reproducible path (CPU torch, MuJoCo ...) come from constraints.txt.
# Byte-compiled at install (pip's default): with PYTHONDONTWRITEBYTECODE set, as on our CI machines,
# an install without .pyc files recompiles torch in every process that imports it.
PIP_INSTALL := $(BIN)/pip install -q -c constraints.txt

$(STAMP): pyproject.toml constraints.txt
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(PIP_INSTALL) -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

# Ray is an optional extra: installed when a target needs it (NAVSUITE_RAY set, test-ray, bench).
ray-extra: $(STAMP)
	@$(BIN)/python -c "import ray" 2>/dev/null || $(PIP_INSTALL) -e '.[ray]'

RAY_EXTRA := $(if $(NAVSUITE_RAY),ray-extra)

# The cluster tests start Ray nodes of their own: they run in test-ray, on one pytest worker.
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder -q -m "not cluster"

test-ray: ray-extra
	$(BIN)/python -m pytest -q -m cluster -p no:xdist

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_env.py --out experiments/results/bench_env.json
	$(BIN)/python benchmarks/bench_grid.py --out experiments/results/bench_grid.json
	$(BIN)/python benchmarks/bench_learn.py --out experiments/results/bench_learn.json
	$(BIN)/python benchmarks/bench_remote.py --out experiments/results/bench_remote.json
	$(BIN)/python benchmarks/bench_a3c.py --out experiments/results/bench_a3c.json
	@$(BIN)/python -c "import stable_baselines3" 2>/dev/null || $(PIP_INSTALL) -e '.[bench]'
	$(BIN)/python benchmarks/bench_experience.py --out experiments/results/bench_experience.json
	@$(MAKE) --no-print-directory ray-extra
	$(BIN)/python benchmarks/bench_ray.py --out experiments/results/bench_ray.json

teacher: $(STAMP) $(RAY_EXTRA)
	$(BIN)/python -m navsuite teacher --task $(TASK) --episodes $(EPISODES)

video: $(STAMP)
	$(BIN)/python -m navsuite video --task $(TASK) $(if $(CHECKPOINT),--checkpoint $(CHECKPOINT),--policy teacher) \
		--out runs/videos/$(TASK).mp4

train: $(STAMP) $(RAY_EXTRA)
	$(BIN)/python -m navsuite pipeline --task $(TASK) --samples $(SAMPLES) --test-samples $(TEST_SAMPLES) \
		--net $(NET) --epochs $(EPOCHS) --episodes $(EPISODES) --seed $(SEED) --frame-stack $(FRAME_STACK) \
		--active-query $(QUERY) --active-rounds $(ROUNDS)

demos: $(STAMP) $(RAY_EXTRA)
	@for task in $(TASKS); do \
		$(BIN)/python -m navsuite demos --task $$task --samples $(SAMPLES) --test-samples $(TEST_SAMPLES) || exit 1; \
	done

eval: $(STAMP) $(RAY_EXTRA)
	@test -n "$(CHECKPOINT)" || { echo "make eval needs CHECKPOINT=path/to/last.pt or a run directory" >&2; exit 2; }
	$(BIN)/python -m navsuite eval --task $(TASK) --checkpoint $(CHECKPOINT) --episodes $(EPISODES)

# Every experiment behind the paper's tables and figures, in dependency order; resumes, and skips
# the stages finished with the same code and settings (docs/paper.md).
paper: $(STAMP) $(RAY_EXTRA)
	$(BIN)/python experiments/paper.py --budget $(BUDGET)

clean:
	rm -rf $(VENV) *.egg-info
