# secnav: `make demo` runs the default demo, `make test` the test suite. Both set everything up.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TRAIN_STAMP := $(VENV)/.installed-train
GL_PKGS := libegl1 libopengl0 libgl1-mesa-dri mesa-vulkan-drivers libvulkan1
export MUJOCO_GL ?= egl
# OpenBLAS threads tiny LAPACK calls (L-BFGS-B) and stalls on a busy 2-core machine: one thread.
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: setup setup-train gl demo test test-all mutation bench lint format clean wheel

setup: $(STAMP) gl

# The `train` extra (ultralytics + torch): training the detector, and the tests that check the ultralytics
# backend against the ONNX runtime and that it predicts offline; the `ray` extra: the sweep engine's cluster
# backend, tested against the local ones. The testbed itself runs without either.
setup-train: $(TRAIN_STAMP)

$(TRAIN_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[dev,train,ray]'
	touch $(TRAIN_STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

# Headless OpenGL for MuJoCo's EGL renderer, and Vulkan for the Rerun viewer's snapshots (`secnav snapshot`):
# Mesa's software rasterisers (llvmpipe, lavapipe) when there is no GPU.
gl:
	@missing=""; for p in $(GL_PKGS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing headless GL and Vulkan:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	  else \
	    echo "headless GL/Vulkan libraries missing; run: sudo apt-get install -y --no-install-recommends$$missing"; \
	  fi; \
	fi

# One closed-loop episode on the shortest safe path with the real pipeline at 640x480, recorded for Rerun.
demo: setup
	$(BIN)/secnav run --path pc1-p1 --record out/demo/episode.rrd --out out/demo
	$(BIN)/secnav snapshot out/demo/episode.rrd --out out/demo/viewer.png
	$(BIN)/secnav view out/demo/episode.rrd
	@echo "viewer snapshot: out/demo/viewer.png   trajectory plot: out/demo/trajectory.png"

# After the suite, the CI-sized mutation check (docs/mutation.md): a seeded sample of 20 mutants of the pure
# modules, each of which the suite must kill. mutmut comes with the dev extra; without it the check is skipped.
test: setup setup-train
	$(BIN)/python -m pytest -m "not slow" -q
	@if $(BIN)/python -c "import mutmut" 2>/dev/null; then $(BIN)/python tools/mutation.py sample; \
	else echo "mutmut not installed: mutation sample skipped"; fi

test-all: setup setup-train
	$(BIN)/python -m pytest -q

# The wheel that `pip install` takes (README: install without the checkout), in dist/. Old build/lib and
# build/bdist.* go first: setuptools would package a module deleted since the previous build.
wheel: setup
	rm -rf build/lib build/bdist.* dist/secnav-*.whl
	$(BIN)/python -m pip wheel --no-deps --no-build-isolation -q -w dist .

# Mutation testing of the pure modules (mutmut, niced, module by module; results in build/mutants), then the report
# docs/mutation.md. Long: see docs/mutation.md for the run time. One module: `$(BIN)/python tools/mutation.py run
# metrics.py`.
mutation: setup
	$(BIN)/python tools/mutation.py run

bench: setup
	$(BIN)/python benchmarks/render.py
	$(BIN)/python benchmarks/stereo.py
	$(BIN)/python benchmarks/lanbloc.py
	$(BIN)/python benchmarks/episode.py

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
