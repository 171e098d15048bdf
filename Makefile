# pvtol: `make test` and `make run` set everything up from a clean clone.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-slow run robustness derive bench docs clean check-generated wheel-check

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,derive,docs]'
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

run: $(STAMP)
	$(VENV)/bin/pvtol simulate --out results

# the README's "Robustness of the paper's design": stability maps and loop margins
robustness: $(STAMP)
	for v in both plant; do $(VENV)/bin/pvtol map --axis m_p=0.05:2.0:80 --axis l_p=0.1:1.5:60 --vary $$v \
		--out results/robustness; done
	for v in plant model; do for a in m_v=0.3:3:60 m_p=0.05:2:60 l_p=0.1:1.5:60 g=5:15:60; do \
		$(VENV)/bin/pvtol map --axis $$a --vary $$v --out results/robustness; done; done
	for a in m_v=0.3:3:60 m_p=0.05:2:60 l_p=0.1:1.5:60 g=5:15:60; do \
		$(VENV)/bin/pvtol map --controller smc --axis $$a --vary plant --out results/robustness; done
	$(VENV)/bin/pvtol analyze --margins --out results/robustness
	for c in adrc smc; do $(VENV)/bin/pvtol montecarlo --controller $$c --runs 2000 --seed 1 --no-progress \
		--parameter m_p=uniform:0.2:0.4 --parameter l_p=normal:0.5:0.05 --out results/robustness/robust_$$c.csv; done

derive: $(STAMP)
	$(PY) -m derive

bench: $(STAMP)
	$(PY) bench/bench.py --suite

# the HTML documentation of docs/ into docs/_build/html; every warning (and every unresolved
# reference: -n) is an error, all of them reported (--keep-going); every page read afresh (-E), so
# that a warning of an unchanged page is not hidden by the cache of the last build
docs: $(STAMP)
	$(PY) -m sphinx -b html -E -W --keep-going -n -q docs docs/_build/html

check-generated: derive
	git diff --exit-code generated/

# the wheel, installed into a fresh virtual environment, run from elsewhere
wheel-check:
	PYTHON=$(PYTHON) bash .ci/wheel-smoke

clean:
	rm -rf $(VENV) results .pytest_cache docs/_build
