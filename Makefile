# pvtol: `make test` and `make run` set everything up from a clean clone.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-slow run derive bench clean check-generated wheel-check

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,derive]'
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

run: $(STAMP)
	$(VENV)/bin/pvtol simulate --out results

derive: $(STAMP)
	$(PY) -m derive

bench: $(STAMP)
	$(PY) bench/bench.py --suite

check-generated: derive
	git diff --exit-code generated/

# the wheel, installed into a fresh virtual environment, run from elsewhere
wheel-check:
	PYTHON=$(PYTHON) bash .ci/wheel-smoke

clean:
	rm -rf $(VENV) results .pytest_cache
