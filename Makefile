# puma-gym: every target sets itself up on a fresh machine (creates .venv and installs into it).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install sysdeps test test-all leaderboard leaderboard-full bench lint typecheck clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# CPU build of torch first (offline wheel on this machine); never a CUDA build.
	$(PY) -m pip install --quiet -c constraints.txt "torch==2.13.0"
	# ray: the leaderboard's and agents.sweep's --executor ray are tested against a local Ray
	# instance; clients: rl_zoo3 and torchrl, the third-party clients tests/clients runs
	$(PY) -m pip install --quiet -c constraints.txt -e ".[rl,stats,dev,ray,clients]"
	# compile and cache the numba kernels once (about 25 s of CPU) instead of in every test
	$(PY) -m puma_gym.fast
	touch $(STAMP)

install: $(STAMP)

# System packages for headless rendering (Mesa EGL) and the browser test (Chromium).
sysdeps:
	@if ! command -v chromium >/dev/null 2>&1 || ! ldconfig -p | grep -q libEGL_mesa; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null; \
	  else echo "sysdeps: run as root (or install chromium and Mesa EGL yourself)"; fi; \
	fi

test: $(STAMP) sysdeps
	$(PY) -m pytest -m "not slow" -n 2 -q

test-all: $(STAMP) sysdeps
	$(PY) -m pytest -q

# The main job (plan "thesis", leaderboard/plans.py; MuJoCo plant): the 28 thesis baselines and
# the trivial references on the thesis scenario, the shipped learned residual agents and their
# references (zero/random self-motion, repulsive velocity) on the position-task scenario
# thesis-position; tables, figures, web page and the published copy leaderboard/LEADERBOARD.md.
# The full sweep over the evaluation scenario set is `make leaderboard-full`.
leaderboard: $(STAMP)
	$(PY) -m leaderboard --plan tiers --publish

leaderboard-full: $(STAMP)
	$(PY) -m leaderboard

bench: $(STAMP)
	$(PY) -m benchmarks

lint: $(STAMP)
	$(PY) -m ruff check .

typecheck: $(STAMP)
	$(PY) -m mypy puma_gym baselines leaderboard agents

clean:
	rm -rf $(VENV) results .pytest_cache .mypy_cache .ruff_cache
