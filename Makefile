# dob-env: every target sets up .venv/ itself, so a fresh clone needs nothing but python3.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed
OUT ?= out/reproduce
# pytest-xdist workers for make test (the machine's 2 cores; TEST_WORKERS=0 runs in one process)
TEST_WORKERS ?= 2

.PHONY: setup demo reproduce test test-all wheel-check lint format bench docs designs clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# torch's CPU wheel first: a bare `torch` requirement would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install --quiet torch==2.13.0
	$(PIP) install --quiet -e '.[dev,sdp,global,render,zoo,postgres,contrib,stats,onnx,docs]'
	touch $(STAMP)

setup: $(STAMP)

# The main job: every shipped agent on the benchmark suite (quick: a few minutes, no training).
demo: $(STAMP)
	$(VENV)/bin/dob bench --quick --out out/bench

# The paper reproduction (Table 1, Figs. 5-10, with the paper's values beside ours).
reproduce: $(STAMP)
	$(VENV)/bin/dob reproduce --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal

test-all: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m ''

# Build the wheel, install it into a clean venv outside the repo, run it from a temp dir.
wheel-check: $(STAMP)
	bash .ci/wheel_check.sh

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

bench: $(STAMP)
	$(PY) -m benchmarks.run_all

# The manual (Sphinx + numpydoc, from the docstrings): warnings are errors.
docs: $(STAMP)
	rm -rf docs/_build docs/api/generated
	$(PY) -m sphinx -b html -W --keep-going -q docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

# Regenerate the committed designs with the synthesis (about 35 min on 2 cores, most of it the
# reference-frequency schedule of two-dof:im).
designs: $(STAMP)
	$(VENV)/bin/dob synth --config configs/synthesis/paper.yaml --save configs/designs/nlp.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/paper_implementable.yaml --save configs/designs/nlp_implementable.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/paper_robust.yaml --save configs/designs/nlp_robust.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/paper_robust_sampled.yaml --save configs/designs/nlp_robust_sampled.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/reference_im.yaml --schedule 0.25:2.0:0.125 --fallback nlp_robust_sampled --save configs/designs/im_schedule.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/paper_robust_sampled_asrun.yaml --warm-start nlp_robust_sampled --save configs/designs/nlp_robust_sampled_asrun.yaml --force
	$(VENV)/bin/dob synth --config configs/synthesis/reference_im_asrun.yaml --schedule 0.5:2.0:0.125 --warm-start im_schedule --fallback nlp_robust_sampled_asrun --save configs/designs/im_schedule_asrun.yaml --force

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache docs/_build docs/api/generated
