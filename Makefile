# The two commands of the README: `make demo` runs the product, `make test` runs every test.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
KERNELS := $(VENV)/.kernels-compiled

.PHONY: setup demo serve test lint typecheck pytest frontend frontend-test bench figures screenshots lock clean

setup: $(STAMP) $(KERNELS)

# The venv is rebuilt from the lock file whenever the lock or pyproject changes.
$(STAMP): requirements.lock pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found; install Python 3.11 or run make PY=/path/to/python3.11"; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --require-hashes -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	@touch $(STAMP)

# The estimators' compiled kernels (numba, cached beside their module): compiled here, once per
# change of their source, so that neither the demo's first analysis nor the first test waits.
$(KERNELS): $(STAMP) actuator/identification/kernels.py
	@echo "compiling the estimators' kernels (numba; once per change of actuator/identification/kernels.py)"
	$(BIN)/python -c "from actuator.identification.compile import compile_kernels; print(f'{compile_kernels():.1f} s')"
	@touch $(KERNELS)

# DEMO_ARGS: options of ema demo (bench/demo_startup.py passes its own data folder and port).
demo: setup frontend
	$(BIN)/ema demo $(DEMO_ARGS)

# The backend alone, embedded SQLite under ./data, reads open to anyone on this machine.
serve: setup
	$(BIN)/ema serve --public-read

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

typecheck: setup
	$(BIN)/mypy

# The database tests run on SQLite and on the PostgreSQL at 127.0.0.1:5432 (database "test").
pytest: setup
	scripts/ensure-postgres.sh
	$(BIN)/pytest -q -n auto --dist worksteal

# The dashboard: npm packages from the lock file, Debian's chromium if missing, build, Vitest,
# end-to-end tests in headless chromium against a real ema serve.
frontend-test: setup
	frontend/scripts/test.sh

# The dashboard is built only when its sources or packages changed, and the packages installed only
# when the lock file did: make demo with the set-up done starts the demo at once (npm ci and the
# build took most of a minute before every start).
FRONTEND_SOURCES := $(shell find frontend/src frontend/index.html frontend/vite.config.ts frontend/tsconfig.json frontend/package.json -type f 2>/dev/null)

frontend/node_modules/.package-lock.json: frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund
	@touch $@

frontend/dist/index.html: frontend/node_modules/.package-lock.json $(FRONTEND_SOURCES)
	cd frontend && npm run build
	@touch $@

frontend: setup frontend/dist/index.html

# The dashboard first: the demo test of pytest serves its build.
test: lint typecheck frontend-test pytest

bench: setup
	$(BIN)/python bench/estimation.py
	$(BIN)/python bench/records.py
	$(BIN)/python bench/health.py
	$(BIN)/python bench/control.py
	$(BIN)/python bench/closed_loop_id.py
	scripts/ensure-postgres.sh
	$(BIN)/python bench/throughput.py
	$(BIN)/python bench/webhooks.py
	$(BIN)/python bench/scale.py
	$(BIN)/python bench/reanalysis.py
	$(BIN)/python bench/gateway.py
	$(BIN)/python bench/live_loop.py
	$(BIN)/python bench/demo_startup.py
	cd frontend && npm run bench

# Refresh docs/screenshots/ from the e2e suite (a plain test run writes them to a scratch folder).
screenshots: setup
	EMA_SCREENSHOTS=docs/screenshots frontend/scripts/test.sh

figures: setup
	$(BIN)/python docs/make_figures.py
	$(BIN)/python docs/make_control_figures.py
	$(BIN)/python docs/make_loop_figures.py

# Re-pin every dependency (needs network to the package index).
lock:
	$(BIN)/pip install --quiet uv
	$(BIN)/uv pip compile pyproject.toml --extra dev --python-version 3.11 --generate-hashes -o requirements.lock

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .import_linter_cache
