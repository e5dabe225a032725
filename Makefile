# dfm_jax: two commands on a fresh machine, `make train-dance` and `make test`; each creates .venv/ when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT ?= runs
# pytest-xdist workers for `make test`, each taking one test file at a time, so module fixtures stay shared. 2 matches
# CI's 2 cores, where it cut the suite from about 30 to 24 minutes (experiments/HISTORY.md, "Test suite").
TEST_WORKERS ?= 2
PYTEST = JAX_PLATFORMS=cpu $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

.PHONY: install system-deps notebooks test test-fast train-dance train-locomotion train-gaze bench motion demo clean \
	check-motions encode-motions train-dance-motions evaluate-motions

# Headless rendering (demo, notebooks, end-of-training GIFs) on CPU needs the OSMesa library: installed here when
# missing and we are root with apt-get (a fresh container), else the one line with the command to run.
OSMESA_FIX := apt-get install -y libosmesa6
define SYSTEM_DEPS
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then \
  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
    echo "installing libosmesa6 (headless rendering)"; \
    (apt-get update -qq && $(OSMESA_FIX) -qq) >/dev/null 2>&1 || echo "could not install libosmesa6; fix: $(OSMESA_FIX)"; \
  else \
    echo "rendering needs the OSMesa library, which is not installed; fix: sudo $(OSMESA_FIX)"; \
  fi; \
fi
endef

$(STAMP): pyproject.toml
	@$(SYSTEM_DEPS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP) system-deps  ## create .venv/ and install dfm_jax with its test extras (and libosmesa6, see above)

system-deps:  ## install libosmesa6 for headless rendering when missing (root with apt-get), else print the command
	@$(SYSTEM_DEPS)

notebooks: $(STAMP)  ## install Jupyter into .venv/ (the notebooks extra) and open experiments/notebooks/
	$(BIN)/pip install -q -e '.[test,notebooks]'
	$(BIN)/jupyter notebook experiments/notebooks

test: $(STAMP)  ## the whole CPU test suite (slow-marked tests included)
	$(PYTEST) --durations=15

test-fast: $(STAMP)  ## skip the tests marked slow
	$(PYTEST) -m "not slow"

motion: $(STAMP)  ## stage 1 only: export the 170 designed clips
	$(BIN)/python -m dfm_jax.motion export --out $(OUT)/motion

train-dance: $(STAMP)  ## the main job: train the DFM dance policy (small CPU config when no GPU is present)
	$(BIN)/python -m dfm_jax.experiments.train_dance --out $(OUT)/train-dance

# Your own motion set: MOTIONS is a folder (or files) of .npz/.csv clips; MOTION_FLAGS e.g. "--extend hold
# --csv-fps 60" for encode and train_dance, CHECK_FLAGS for check; ROBOT=mit_humanoid for the humanoid's clips.
MOTIONS ?=
MOTION_FLAGS ?=
CHECK_FLAGS ?=
ROBOT ?= aibo
MOTIONS_OUT = $(OUT)/motions

check-motions: $(STAMP)  ## check every clip of MOTIONS=DIR (CHECK_FLAGS e.g. "--fix-speed --out-dir fixed/")
	$(BIN)/python -m dfm_jax.motion check --robot $(ROBOT) $(MOTIONS) $(CHECK_FLAGS)

encode-motions: $(STAMP)  ## fine-tune the PAEs on MOTIONS=DIR plus the library; models in $(OUT)/motions/models
	$(BIN)/python -m dfm_jax.experiments.encode --robot $(ROBOT) --out $(MOTIONS_OUT)/encode --motions $(MOTIONS) --include-library \
		--finetune --save-models $(MOTIONS_OUT)/models $(MOTION_FLAGS)

train-dance-motions: $(STAMP)  ## imitate MOTIONS=DIR plus the library with the PAE from encode-motions
	$(BIN)/python -m dfm_jax.experiments.train_dance --robot $(ROBOT) --out $(MOTIONS_OUT)/train-dance --motions $(MOTIONS) \
		--include-library --models-dir $(MOTIONS_OUT)/models $(MOTION_FLAGS)

evaluate-motions: $(STAMP)  ## tracking MAE of the train-dance-motions policy on MOTIONS=DIR
	$(BIN)/python -m dfm_jax.experiments.evaluate --robot $(ROBOT) --policy $(MOTIONS_OUT)/train-dance/policy --motions $(MOTIONS) \
		--out $(MOTIONS_OUT)/evaluate $(MOTION_FLAGS)

train-locomotion: $(STAMP)  ## imitate -> locomotion curriculum -> evaluation (small CPU config when no GPU)
	$(BIN)/python -m dfm_jax.experiments.locomotion --out $(OUT)/locomotion

train-gaze: $(STAMP)  ## imitate -> gaze curriculum -> evaluation (small CPU config when no GPU)
	$(BIN)/python -m dfm_jax.experiments.gaze --out $(OUT)/gaze

bench: $(STAMP)  ## env, physics-option, encoder and PPO-iteration throughput (GPU figures in experiments/RESULTS.md); PPO speed: train-dance's summary
	$(BIN)/python -m dfm_jax.experiments.bench_env --out $(OUT)/bench/bench_env.json
	$(BIN)/python -m dfm_jax.experiments.bench_physics --out $(OUT)/bench/bench_physics.json
	$(BIN)/python -m dfm_jax.experiments.bench_encoder --out $(OUT)/bench/bench_encoder.json
	$(BIN)/python -m dfm_jax.experiments.bench_ppo --out $(OUT)/bench/bench_ppo.json --set ppo.num_envs=8192 ppo.batch_size=2048

demo: $(STAMP)  ## videos + paper-style figures from the committed models, on CPU (a few minutes; ROBOT=mit_humanoid)
	$(BIN)/python -m dfm_jax.experiments.demo --robot $(ROBOT) --out $(OUT)/demo

clean:
	rm -rf $(VENV) .cache
