VENV ?= .venv
PY := $(VENV)/bin/python
UV := $(VENV)/bin/uv
STAMP := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev

# uv installs .venv from uv.lock exactly (--locked: it refuses a lock that no longer matches
# pyproject.toml; --inexact: it leaves uv and pip, which are not in the lock, in the venv).
# It never downloads a Python of its own: the venv's is the machine's python3.
export UV_PROJECT_ENVIRONMENT := $(abspath $(VENV))
export UV_PYTHON_DOWNLOADS := never
SYNC := $(UV) sync --locked --inexact --quiet

TARGETS := run test baseline bench lint lock newest clean
.PHONY: $(TARGETS)

$(UV): requirements/bootstrap.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --require-hashes \
		-r requirements/bootstrap.txt
	touch $(UV)

$(STAMP): $(UV) pyproject.toml uv.lock
	$(SYNC)
	touch $(STAMP)

$(DEVSTAMP): $(UV) pyproject.toml uv.lock
	$(SYNC) --extra dev
	touch $(STAMP) $(DEVSTAMP)

run: $(STAMP)
	$(VENV)/bin/halfcar-tune run --trials 200

test: $(DEVSTAMP)
	$(VENV)/bin/ruff check halfcar_tune tests scripts bench
	$(VENV)/bin/mypy halfcar_tune
	$(PY) -m pytest

baseline: $(STAMP)
	$(VENV)/bin/halfcar-tune baseline --scenario paper --out reports/baseline/paper
	$(VENV)/bin/halfcar-tune baseline --scenario paper-table2 --out reports/baseline/paper-table2

# `make bench` runs every section; `make bench gain export` only those named: the goals
# beside `bench` that are no target of this file are its sections, and do nothing of their own
BENCH_SECTIONS := $(filter-out $(TARGETS),$(MAKECMDGOALS))
bench: $(DEVSTAMP)
	$(PY) -m bench $(BENCH_SECTIONS)

ifneq ($(filter bench,$(MAKECMDGOALS)),)
.PHONY: $(BENCH_SECTIONS)
$(BENCH_SECTIONS):
	@:
endif

lint: $(DEVSTAMP)
	$(VENV)/bin/ruff check halfcar_tune tests scripts bench
	$(VENV)/bin/mypy halfcar_tune

# refresh uv.lock to the newest releases pyproject.toml admits; a refresh lands only with a
# passing `make test` (the stamps depend on uv.lock, so that reinstalls)
lock: $(UV)
	$(UV) lock --upgrade

# ruff and mypy on the newest releases, in a throw-away venv: reports, never fails the build
newest: $(UV)
	scripts/check_newest.sh $(UV)

clean:
	rm -rf $(VENV) reports/*/ .pytest_cache
