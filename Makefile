# The two commands of the README. Each creates .venv and installs everything on first use.
#   make demo   runs the main job on its embedded default
#   make test   runs the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH_SPEC ?= torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: install demo test lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The CPU wheel first: a bare `torch` requirement would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# The quickstart landscape: a small real dataset (generated once), then the landscape, resumable from gcrl-hpo-data/.
# Each step is timed (tools/timed.sh); the split is printed at the end.
demo: $(STAMP)
	@rm -f .demo-times
	@test -f data/pointmaze-medium-navigate-v0.npz || tools/timed.sh .demo-times data \
		$(BIN)/gcrl-hpo data generate pointmaze-medium-navigate-v0 --episodes 40 --seed 0 --dataset-dir data
	@tools/timed.sh .demo-times landscape $(BIN)/gcrl-hpo run studies/quickstart.toml
	@tools/timed.sh .demo-times diagnose \
		$(BIN)/gcrl-hpo diagnose quickstart --geometry-only --out reports/quickstart/figures
	@tools/timed.sh .demo-times report $(BIN)/gcrl-hpo report quickstart --out reports/quickstart
	@awk '{ total += $$2; line = line sprintf("%s %.0f s, ", $$1, $$2) } \
		END { printf "demo time split: %stotal %.0f s\n", line, total }' .demo-times
	@rm -f .demo-times

# Two test processes (pytest-xdist): most tests wait on servers, subprocesses and sleeps, so one process leaves a core
# idle. Tests marked xdist_group("...") share one process. TEST_WORKERS=0 runs them all in this process.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

# lint-imports checks the layers of pyproject.toml on a staged copy of the package with cli/ and storage/ inside it.
lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	rm -rf build/layers && mkdir -p build/layers
	cp -r gcrl_hpo build/layers/gcrl_hpo && cp -r cli build/layers/gcrl_hpo/cli && cp -r storage build/layers/gcrl_hpo/storage
	cd build/layers && PYTHONPATH=. ../../$(BIN)/lint-imports --config ../../pyproject.toml --no-cache

bench: $(STAMP)
	for f in bench/bench_*.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache .ruff_cache
