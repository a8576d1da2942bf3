# The two commands of the quick start: `make demo` and `make test`.
# Each creates the virtual environment it needs. PyTorch's CPU build is installed first
# (torch==2.13.0, the CPU wheel these machines carry) so the package's `torch>=2.2` is
# already met and pip does not fetch a multi-GB CUDA build.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH ?= torch==2.13.0
DEMO_DIR ?= demo-out

.PHONY: demo test lint venv clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet "$(TORCH)" || $(BIN)/python -m pip install --quiet "torch>=2.2"
	$(BIN)/python -m pip install --quiet -e ".[dev,dask,lightning,plot,onnx]"
	touch $@

venv: $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/marslgpr-data demo --out $(DEMO_DIR)

test: $(VENV)/.installed
	$(BIN)/python -m pytest -n auto --dist loadfile -q

lint: $(VENV)/.installed
	$(BIN)/ruff check marslgpr_data tests benchmarks

clean:
	rm -rf $(VENV) $(DEMO_DIR) .pytest_cache .ruff_cache .hypothesis
