# The two commands a new user runs: `make demo` (the main job on embedded data) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: demo test install lint bench peft-suite clean

$(PY):
	python3 -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PIP) install -q -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/peft-motion demo --config experiments/demo.yaml

test: $(STAMP)
	$(PY) -m pytest -q --nbmake --nbmake-timeout=900 tests tutorials

lint: $(STAMP)
	$(VENV)/bin/ruff check peft_motion tests bench experiments model_zoo

bench: $(STAMP)
	$(PY) bench/bench_ynet.py
	$(PY) bench/bench_adapters.py
	$(PY) bench/bench_data.py
	$(PY) bench/bench_precision.py
	$(PY) bench/bench_inference.py

# PEFT's own custom-model suite with MoSA / PA rows (downloads the peft sdist; not part of `make test`).
peft-suite: $(STAMP)
	$(PIP) install -q diffusers datasets
	$(PY) tests/compat/peft_suite.py --work .cache/peft_suite

clean:
	rm -rf $(VENV) .pytest_cache
