VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev

.PHONY: run test baseline bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $(STAMP)

$(DEVSTAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP) $(DEVSTAMP)

run: $(STAMP)
	$(VENV)/bin/halfcar-tune run --trials 200

test: $(DEVSTAMP)
	$(VENV)/bin/ruff check halfcar_tune tests scripts
	$(VENV)/bin/mypy halfcar_tune
	$(PY) -m pytest

baseline: $(STAMP)
	$(VENV)/bin/halfcar-tune baseline --scenario paper --out reports/baseline/paper
	$(VENV)/bin/halfcar-tune baseline --scenario paper-table2 --out reports/baseline/paper-table2

bench: $(DEVSTAMP)
	$(PY) scripts/bench.py

lint: $(DEVSTAMP)
	$(VENV)/bin/ruff check halfcar_tune tests scripts
	$(VENV)/bin/mypy halfcar_tune

clean:
	rm -rf $(VENV) reports/*/ .pytest_cache
