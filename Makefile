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
	rm -rf $(DEMO_DIR)
	$(BIN)/marslgpr-data synth $(DEMO_DIR)/raw --sequences 2 --duration 60 --format all
	@echo "--- raw bags written (see $(DEMO_DIR)/raw/manifest.json):"
	@find $(DEMO_DIR)/raw -type f -not -name '.*' | sort
	$(BIN)/marslgpr-data convert $(DEMO_DIR)/raw $(DEMO_DIR)/h5
	$(BIN)/marslgpr-data validate $(DEMO_DIR)/h5
	$(BIN)/marslgpr-data info $$(ls $(DEMO_DIR)/h5/*.h5 | head -n 1)
	first=$$(ls $(DEMO_DIR)/h5/*.h5 | head -n 1); \
	$(BIN)/marslgpr-data plot "$$first" --out "$(DEMO_DIR)/$$(basename "$$first" .h5).png"
	$(BIN)/python -c "from marslgpr_data import SequenceDataset; ds = SequenceDataset('$(DEMO_DIR)/h5', split='train'); \
	s = ds[0]; print(f'{len(ds)} training windows; first: bscan {tuple(s[\"bscan\"].shape)}, displacement {float(s[\"displacement\"]):.3f} m')"

test: $(VENV)/.installed
	$(BIN)/python -m pytest -n auto --dist loadfile -q

lint: $(VENV)/.installed
	$(BIN)/ruff check marslgpr_data tests benchmarks

clean:
	rm -rf $(VENV) $(DEMO_DIR) .pytest_cache .ruff_cache .hypothesis
