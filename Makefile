# pvtol: `make test` and `make run` set everything up from a clean clone.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-slow portability run robustness vehicle derive bench flight-cross docs clean check-generated \
	wheel-check lint

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,derive,docs,lint]'
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# ruff (lint, then the format check) over the tree and mypy over pvtol/contract and pvtol/core (pyproject.toml)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# docs/portability.md: the tests of LAPACK results under two other OpenBLAS kernels (Haswell: AVX2;
# Prescott: SSE3), and the tests of the compiled C built for two other targets (x86-64-v3: AVX2 and FMA,
# libmvec in the fast kernels; x86-64: SSE2, the fast kernels are the exact ones). -march is in the compile
# cache's key: each target's libraries sit beside the others, none is shared.
PORTABILITY_LAPACK := tests/test_conditioning.py tests/test_tuning.py tests/test_model_mismatch.py \
	tests/test_stability_map.py tests/test_margins.py tests/test_closed_loop.py tests/test_errata.py \
	tests/test_linearization_flatness.py tests/test_implementation.py tests/test_sampled_analysis.py \
	tests/test_exponential.py
PORTABILITY_C := tests/test_compiled.py tests/test_batch.py tests/test_c_printer.py tests/test_seeds.py \
	tests/test_robust_monte_carlo.py tests/test_wind.py tests/test_model_mismatch.py tests/test_tuning.py tests/test_implementation.py \
	tests/test_batch_sampled.py tests/test_sampled_monte_carlo.py tests/test_flight_code.py tests/test_ziggurat.py
CORETYPE := $(PY) -c "import numpy, scipy.linalg; from threadpoolctl import threadpool_info as i; \
	print('OpenBLAS core:', sorted({(d.get('architecture'), d.get('version')) for d in i() if d.get('internal_api') == 'openblas'}))"
portability: $(STAMP)
	@for core in Haswell Prescott; do echo "== OPENBLAS_CORETYPE=$$core"; \
		OPENBLAS_CORETYPE=$$core $(CORETYPE) && OPENBLAS_CORETYPE=$$core $(PY) -m pytest -q $(PORTABILITY_LAPACK) \
		|| exit 1; done
	@for march in x86-64-v3 x86-64; do echo "== PVTOL_MARCH=$$march"; \
		PVTOL_MARCH=$$march $(PY) -c "from pvtol.engines.toolchain import cflags; print('flags:', ' '.join(cflags()))" && \
		PVTOL_MARCH=$$march $(PY) -m pytest -q $(PORTABILITY_C) || exit 1; done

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
	$(VENV)/bin/pvtol margins --out results/robustness
	for c in adrc smc; do $(VENV)/bin/pvtol montecarlo --controller $$c --runs 2000 --seed 1 --no-progress \
		--parameter m_p=uniform:0.2:0.4 --parameter l_p=normal:0.5:0.05 --csv results/robustness/robust_$$c.csv; done

# the scenario as a flight computer runs it (docs/vehicle.md)
vehicle: $(STAMP)
	$(VENV)/bin/pvtol vehicle --runs 200 --seed 1 --no-progress --out results/vehicle

derive: $(STAMP)
	$(PY) -m derive

bench: $(STAMP)
	$(PY) bench/bench.py --suite

# the exported flight code (issue 25, docs/implementing.md) on other targets: adrc built for a Cortex-M4F
# (arm-none-eabi-gcc, single precision: code size, stack) and the double-precision software-in-the-loop
# replay on aarch64 under qemu-user, bit for bit against x86-64; each skipped, saying why, without its tools
flight-cross: $(STAMP)
	$(PY) bench/flight.py --cross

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
