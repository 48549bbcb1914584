# seqdeepipc: every target creates the virtual environment (.venv) first if it is missing.
PY      := .venv/bin/python
PIP     := .venv/bin/pip
DATA    ?= data/synthetic
ROUTES  ?= 16,5,5
STAMP   := .venv/.install-stamp

.PHONY: help install test test-full test-oldest lint format data data-study pretrain demo learn sweep study study-equal-frames study-closed-loop study-test-sets compare export runtime-check ui bench clean
PROFILE ?= paper
ARGS    ?=
# the registry's study models (python -m seqdeepipc.nets lists them all; the same-input baselines are opt-in)
MODELS  ?= $(shell $(PY) -m seqdeepipc.nets names=true study=true)
SEQS    ?= 1,2,3
SEEDS   ?= 0,1,2
PORT    ?= 5000

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(STAMP): pyproject.toml constraints/tested.txt
	test -x $(PY) || python3 -m venv .venv
	$(PIP) install --disable-pip-version-check -q -c constraints/tested.txt -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)  ## create .venv and install the package with its dev extras

# One worker per core (at most 4), each test file on one worker: its module fixtures are built once.
XDIST   := -n auto --maxprocesses 4 --dist loadfile

test: $(STAMP)  ## the fast test suite (CI runs this)
	$(PY) -m pytest -q $(XDIST)

test-full: $(STAMP)  ## every test, slow ones included
	$(PY) -m pytest -q -m '' $(XDIST)

# A second venv at the lower bounds of pyproject.toml's ranges (constraints/oldest.txt). It downloads
# (torch 2.5.1's CUDA wheels, a few GB), so CI does not run it.
OLDEST_STAMP := .venv-oldest/.install-stamp
$(OLDEST_STAMP): pyproject.toml constraints/oldest.txt
	test -x .venv-oldest/bin/python || python3 -m venv .venv-oldest
	.venv-oldest/bin/pip install --disable-pip-version-check -q -c constraints/oldest.txt -e '.[dev]'
	touch $(OLDEST_STAMP)

test-oldest: $(OLDEST_STAMP)  ## the fast test suite at the oldest supported versions (.venv-oldest; downloads)
	.venv-oldest/bin/python -m pytest -q -p no:cacheprovider

lint: $(STAMP)  ## ruff
	$(PY) -m ruff check src tests
	$(PY) -m ruff format --check src tests
	.venv/bin/lint-imports

format: $(STAMP)  ## ruff format + autofix
	$(PY) -m ruff format src tests
	$(PY) -m ruff check --fix src tests

# REALISM="none depth_holes=on": none / all for every sensor effect, EFFECT=on|off and EFFECT.FIELD=VALUE for one
# (as realism=none effects.depth_holes.enabled=on: an effect switched and given fields both takes .enabled)
REALISM_OPTIONS = $(foreach o,$(REALISM),$(if $(filter none all,$(o)),realism=$(o),effects.$(if $(findstring .,$(firstword $(subst =, ,$(o)))),$(o),$(subst =,.enabled=,$(o)))))
data: $(STAMP)  ## write the synthetic dataset (ROUTES=train,val,test; the paper's 16,5,5; REALISM="none"|"EFFECT=off ...") to $(DATA) and check it
	$(PY) -m seqdeepipc.synthetic out=$(DATA) routes=$(ROUTES) $(REALISM_OPTIONS)
	$(PY) -m seqdeepipc.data.check root=$(DATA)

# The study's data: 48 training routes (the learning check found 16 too few for K > 1), 5 + 5 held out.
STUDY_DATA   ?= data/study
# 16 test routes, not the paper's 5: a paired test over R routes cannot reach p < 2/2^R (0.0625 for 5)
STUDY_ROUTES ?= 48,8,16
data-study: $(STAMP)  ## the study's synthetic dataset: ROUTES=48,8,16 to data/study (STUDY_DATA=...), sensor realism on
	$(MAKE) --no-print-directory data DATA=$(STUDY_DATA) ROUTES=$(STUDY_ROUTES)

# The pretraining stage (docs/learning_check.md): each RGB encoder the authors start from ImageNet, trained on
# the study's training frames for segmentation and depth, to weights/pretrained/ (model.net.pretrained=<file>).
PRETRAIN_MODELS ?= $(subst $(comma), ,$(shell $(PY) -m seqdeepipc.nets names=true study=true rgb_encoder=true))
pretrain: $(STAMP)  ## pretrain the RGB encoders on $(STUDY_DATA)'s training frames (PRETRAIN_MODELS=..., ARGS=pretrain.steps=...)
	@test -f $(STUDY_DATA)/dataset.yml || $(MAKE) --no-print-directory data-study
	for m in $(PRETRAIN_MODELS); do $(PY) -m seqdeepipc.pretrain model=$$m data.root=$(abspath $(STUDY_DATA)) $(ARGS) || exit 1; done

demo: $(STAMP)  ## the main job: synthetic data if missing, train Seq-DeepIPC K=3 (quick), test, MLflow, export
	@test -f $(DATA)/dataset.yml || $(MAKE) --no-print-directory data
	$(PY) -m seqdeepipc.demo $(ARGS)

learn: $(STAMP)  ## learning check: every model (K=1, profile=quick, 20 epochs, two at a time) vs trivial baselines
	@test -f $(DATA)/dataset.yml || $(MAKE) --no-print-directory data
	$(PY) -m seqdeepipc.learning_check jobs=2 $(ARGS)

# LAUNCHER=gpus [JOBS_PER_GPU=4] [GPUS=n]: several jobs per GPU, one GPU per job (docs/sweeps.md);
# RESUME=logs/sweeps/<id>: run only what that sweep is missing, with the overrides it recorded.
DATA_ROOT = $(if $(filter-out data/synthetic,$(DATA)),data.root=$(abspath $(DATA)))
SWEEP_LAUNCH = $(if $(LAUNCHER),hydra/launcher=$(LAUNCHER)) $(if $(JOBS_PER_GPU),jobs_per_gpu=$(JOBS_PER_GPU)) $(if $(GPUS),gpus=$(GPUS))
sweep: $(STAMP)  ## MODELS x K=SEQS x SEEDS (PROFILE=paper|quick, LAUNCHER=gpus, ARGS=...), then the tables; RESUME=<sweep dir>
	@test -n "$(RESUME)" || test -f $(DATA)/dataset.yml || $(MAKE) --no-print-directory data
	$(PY) -m seqdeepipc.sweep $(if $(RESUME),resume=$(RESUME),model=$(MODELS) seq=$(SEQS) seed=$(SEEDS) profile=$(PROFILE) $(DATA_ROOT)) $(SWEEP_LAUNCH) $(ARGS)

# The study on the study data (docs/results.md), every model beside the blind net (its camera gain), the
# encoders from the pretraining stage (made first where missing; encoders=imagenet on a machine with
# internet). STUDY=cpu is the 2-core answer: the DeepIPC family, cheapest model first (a study stopped part
# way has whole models), K=1,3, 3 seeds, the quick profile, two jobs at a time on one thread each, the fixes
# named in results.md (sigmoid heads, route points in units of 10 m). STUDY=gpu: the 4 study models and the
# blind net, K=1,2,3, 3 seeds (45 jobs), the quick profile, the paper's nets, several jobs per GPU.
STUDY ?= cpu
# cpu: the models the fixes below apply to (the DeepIPC family and the blind net), cheapest first
STUDY_MODELS_cpu = $(shell $(PY) -m seqdeepipc.nets names=true option=route_point_scale by_cost=true)
NO_CAMERA_MODELS = $(shell $(PY) -m seqdeepipc.nets names=true camera=false)
STUDY_MODELS_gpu = $(NO_CAMERA_MODELS),$(MODELS)
# MODELS= on the command line picks the study's models (MODELS always has the sweep's default otherwise)
STUDY_PICK = $(if $(filter command line environment,$(origin MODELS)),$(MODELS),$(STUDY_MODELS_$(STUDY)))
STUDY_FIXES ?= model.net.control_activation=sigmoid model.net.route_point_scale=10
# a resume (RESUME=) takes the grid and overrides its sweep recorded; only the launcher is passed again
STUDY_cpu = MODELS=$(STUDY_PICK) SEQS=1,3 SEEDS=0,1,2 PROFILE=quick LAUNCHER=parallel ARGS="$(STUDY_FIXES) encoders=stage $(ARGS)"
STUDY_gpu = MODELS=$(STUDY_PICK) PROFILE=quick LAUNCHER=gpus ARGS="encoders=stage $(ARGS)"
STUDY_PRETRAIN_cpu = pretrain.keep_existing=true
STUDY_PRETRAIN_gpu = pretrain.keep_existing=true device=cuda
study: $(STAMP)  ## the K study on data/study (data and encoders made if missing): STUDY=cpu (18 jobs, two at a time) | STUDY=gpu (45 jobs); RESUME=<sweep dir>
	@test -f $(STUDY_DATA)/dataset.yml || $(MAKE) --no-print-directory data-study
	@test -n "$(RESUME)" || $(MAKE) --no-print-directory pretrain ARGS="$(STUDY_PRETRAIN_$(STUDY))" \
	  PRETRAIN_MODELS="$(filter $(PRETRAIN_MODELS),$(subst $(comma), ,$(STUDY_PICK)))"
	$(if $(filter cpu,$(STUDY)),OMP_NUM_THREADS=1 )$(MAKE) --no-print-directory sweep DATA=$(STUDY_DATA) $(if $(RESUME),$(filter LAUNCHER=%,$(STUDY_$(STUDY))),$(STUDY_$(STUDY)))

# The equal-frames cells (docs/results.md): K = 1 trained until it has seen as many labelled frames as a K = 3
# cell of STUDY=cpu. A K = 3 clip batch of 5 windows holds 5 + 2 distinct frames, so quick's 10 epochs of
# K = 3 see what 14 epochs of K = 1 see; the difference of K = 3 from these cells is fusion, not budget.
EQUAL_FRAMES_EPOCHS ?= 14
EQUAL_FRAMES_MODELS ?= $(NO_CAMERA_MODELS),$(shell $(PY) -m seqdeepipc.nets names=true proposed=true)
study-equal-frames: $(STAMP)  ## K = 1 at K = 3's labelled frames (EQUAL_FRAMES_MODELS, 3 seeds, STUDY=cpu's options); RESUME=<sweep dir>
	$(if $(RESUME),,@test -f $(STUDY_DATA)/dataset.yml || $(MAKE) --no-print-directory data-study)
	OMP_NUM_THREADS=1 $(MAKE) --no-print-directory sweep DATA=$(STUDY_DATA) $(if $(RESUME),LAUNCHER=parallel,MODELS=$(EQUAL_FRAMES_MODELS) \
	  SEQS=1 SEEDS=0,1,2 PROFILE=quick LAUNCHER=parallel ARGS="$(STUDY_FIXES) encoders=stage trainer.max_epochs=$(EQUAL_FRAMES_EPOCHS) $(ARGS)")

# The evaluation ablation (docs/results.md): the study's test routes written again, clean and with one group
# of sensor effects each (the same worlds and walks), and every finished cell of SWEEP tested on each, and on
# the realistic set with the camera inputs blanked (what the heads owe to the camera).
STUDY_TEST_SETS = "clean|realism=none" "only_occlusion|realism=none effects.close_occlusion=on" \
	"only_depth|realism=none effects.depth_holes=on effects.depth_flicker=on" \
	"only_photometric|realism=none effects.motion_blur=on effects.auto_exposure=on" \
	"only_gnss|realism=none effects.gnss_float=on effects.gnss_outage=on"
study-test-sets: $(STAMP)  ## test every finished cell of SWEEP=<sweep dir> (default: newest) on the study's test routes clean / one effect group each
	@sets="sets.real=$(STUDY_DATA) sets.blank_camera=$(STUDY_DATA)@blank_camera"; for spec in $(STUDY_TEST_SETS); do name=$${spec%%|*}; opts=$${spec#*|}; \
	  test -f $(STUDY_DATA)-$$name/dataset.yml || $(PY) -m seqdeepipc.synthetic out=$(STUDY_DATA)-$$name \
	    routes=0,0,$(lastword $(subst $(comma), ,$(STUDY_ROUTES))) $$opts || exit 1; \
	  sets="$$sets sets.$$name=$(STUDY_DATA)-$$name"; done; \
	$(PY) -m seqdeepipc.study.test_sets sweep_dir=$(or $(SWEEP),$$(ls -1dt logs/sweeps/*/ | head -1)) $$sets $(ARGS)

study-closed-loop: $(STAMP)  ## closed-loop score of every finished cell of SWEEP=logs/sweeps/<id> (default: newest), then the tables
	$(PY) -m seqdeepipc.study.closed_loop_cells sweep_dir=$(or $(SWEEP),$$(ls -1dt logs/sweeps/*/ | head -1)) $(ARGS)
	$(MAKE) --no-print-directory compare SWEEP=$(or $(SWEEP),$$(ls -1dt logs/sweeps/*/ | head -1))

compare: $(STAMP)  ## the tables again: SWEEP=logs/sweeps/<id> | PARENT=<run id> | EXPERIMENT=<name> (default: newest sweep)
	$(PY) -m seqdeepipc.compare $(or $(if $(SWEEP),sweep_dir=$(SWEEP)),$(if $(PARENT),parent_run=$(PARENT)),$(if $(EXPERIMENT),experiment=$(EXPERIMENT)),sweep_dir=$$(ls -1dt logs/sweeps/*/ 2>/dev/null | head -1)) $(ARGS)

# The robot's torch: TORCH=<version> exports inside .venv-export-<version> (that torch, its torchvision for
# the network definitions, numpy, pyyaml, hydra-core; this package without dependencies), and the
# artifact is checked in every .venv-runtime-* there is (loaded + forward; manifest.json "portability").
comma   := ,
empty   :=
space   := $(empty) $(empty)
RUNTIME_PYTHONS = $(abspath $(wildcard .venv-runtime-*/bin/python))
CHECK_RUNTIMES = $(if $(RUNTIME_PYTHONS),check_runtimes=[$(subst $(space),$(comma),$(strip $(RUNTIME_PYTHONS)))])

# heads=drive (or HEADS=drive): the artifact without the decoders that feed only a training loss (docs/deploy.md);
# OPTIMIZE=freeze,channels_last (or optimize=...): the export's optimisations.
EXPORT_HEADS    = $(or $(HEADS),$(heads))
EXPORT_OPTIMIZE = $(or $(OPTIMIZE),$(optimize))
EXPORT_OPTIONS  = $(if $(EXPORT_HEADS),heads=$(EXPORT_HEADS)) $(if $(EXPORT_OPTIMIZE),optimize=[$(EXPORT_OPTIMIZE)])

export: $(STAMP)  ## TorchScript (+ ONNX) artifact of a checkpoint: make export CKPT=path [heads=drive] [OPTIMIZE=...] [TORCH=robot's version] [ARGS=...]
ifeq ($(TORCH),)
	$(PY) -m seqdeepipc.export ckpt_path=$(CKPT) $(EXPORT_OPTIONS) $(CHECK_RUNTIMES) $(ARGS)
else
	test -x .venv-export-$(TORCH)/bin/python || python3 -m venv .venv-export-$(TORCH)
	.venv-export-$(TORCH)/bin/pip install -q torch==$(TORCH) torchvision numpy pyyaml 'hydra-core>=1.3.2,<1.4'
	.venv-export-$(TORCH)/bin/pip install -q --no-deps --force-reinstall .
	cd /tmp && $(CURDIR)/.venv-export-$(TORCH)/bin/python -m seqdeepipc.export ckpt_path=$(abspath $(CKPT)) \
		paths.log_dir=$(CURDIR)/logs mlflow=false format=torchscript $(EXPORT_OPTIONS) $(CHECK_RUNTIMES) $(ARGS)
endif

# The onboard runtime on the robot's install: .venv-runtime-<TORCH> (pip install torch==TORCH numpy pyyaml
# opencv-python-headless, then this package --no-deps, not editable) runs a route through the Navigator and
# must reproduce the project venv's outputs with no training-stack module imported, nor installed
# (minimal=true). Default: a fresh Seq-DeepIPC exported here and one synthetic route
# (python -m seqdeepipc.export.selfcheck); or ARTIFACT=dir ROUTE=route_dir.
RT_TORCH ?= $(or $(TORCH),2.13.0)
RT_VENV  := .venv-runtime-$(RT_TORCH)
RT_PKGS  := numpy pyyaml opencv-python-headless
RT_SIZE  := 32x64
RT_DIR   ?= logs/runtime-check
RT_ART    = $(or $(ARTIFACT),$(RT_DIR)/artifact)
RT_ROUTE  = $(or $(ROUTE),$(RT_DIR)/data/test_routes/r00_sunny)

runtime-check: $(STAMP)  ## the runtime in a venv with torch, numpy, PyYAML and OpenCV only: make runtime-check [TORCH=2.13.0] [ARTIFACT=dir ROUTE=dir]
	test -x $(RT_VENV)/bin/python || python3 -m venv $(RT_VENV)
	$(RT_VENV)/bin/pip install -q torch==$(RT_TORCH) $(RT_PKGS)
	$(RT_VENV)/bin/pip install -q --no-deps --force-reinstall .
ifeq ($(ARTIFACT),)
	$(PY) -m seqdeepipc.export.selfcheck out=$(RT_DIR) input_size=$(RT_SIZE)
	$(PY) -m seqdeepipc.export ckpt_path=$(RT_DIR)/net.pt out_dir=$(RT_DIR)/artifact format=torchscript \
		mlflow=false net_file.input_size=[$(subst x,$(comma),$(RT_SIZE))] net_file.frame_rate_hz=4.0 $(ARGS)
endif
	$(PY) -m seqdeepipc.runtime.selfcheck record $(RT_ART) $(RT_ROUTE) $(RT_DIR)/reference.json
	cd /tmp && $(CURDIR)/$(RT_VENV)/bin/python -I -m seqdeepipc.runtime.selfcheck check $(abspath $(RT_ART)) \
		$(abspath $(RT_ROUTE)) $(CURDIR)/$(RT_DIR)/reference.json out=$(CURDIR)/$(RT_DIR)/result-$(RT_TORCH).json minimal=true
	$(PY) -m seqdeepipc.runtime.portability $(RT_ART) $(CURDIR)/$(RT_VENV)/bin/python

# MLflow 3 opens an experiment on its GenAI page; the printed links open the runs table, the newest sweep's
# comparison.md and the demo run. One worker: uvicorn's extra workers died while starting on a loaded 2-core box.
ui: $(STAMP)  ## the MLflow UI on the project's store, bound to 127.0.0.1 (PORT=5000); prints the direct links first
	@mkdir -p logs/mlflow
	@$(PY) -m seqdeepipc.compare.ui_links tracking_uri=sqlite:///$(CURDIR)/logs/mlflow/mlflow.db port=$(PORT)
	$(PY) -m mlflow ui --backend-store-uri sqlite:///$(CURDIR)/logs/mlflow/mlflow.db --host 127.0.0.1 --port $(PORT) --workers 1

.PHONY: ui-check
ui-check: $(STAMP)  ## headless Chromium opens the printed UI links on a tiny store; screenshots into docs/figures/
	@test -x /usr/bin/chromium || { echo "ui-check needs Chromium: apt-get install -y chromium chromium-driver"; exit 1; }
	$(PIP) install --disable-pip-version-check -q -c constraints/tested.txt -e '.[ui]'
	$(PY) -m seqdeepipc.ui_check out=docs/figures $(ARGS)

bench: $(STAMP)  ## speed benchmarks (results in bench/)
	$(PY) -m seqdeepipc.bench out=bench $(ARGS)

.PHONY: gpu-check
gpu-check: $(STAMP)  ## the prepared GPU check (one GPU, <= 8 min, no downloads) into logs/gpu_check/ [ARGS=key=value ...]
	$(PY) -m seqdeepipc.gpu_check out=logs/gpu_check $(ARGS)

clean:  ## remove caches (keeps data and logs)
	rm -rf .pytest_cache .ruff_cache
	find . -name __pycache__ -prune -exec rm -rf {} +
