# quadrig: `make demo` installs and runs the pipeline on the bundled husky;
# `make test` installs the test tools and runs the whole test suite.
PYTHON ?= python3.11
VENV := .venv
BLENDER_VENV := .venv-blender
PY := $(VENV)/bin/python

.PHONY: install demo test test-deps bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

install: $(VENV)/.installed

demo: install
	$(VENV)/bin/quadrig demo --out quadrig-demo

# bpy 5.0 needs numpy < 2, so Blender lives in its own venv, driven as a subprocess.
$(BLENDER_VENV)/.installed:
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install -q "bpy==5.0.1" "numpy<2"
	touch $@

node_modules/.installed: package.json package-lock.json
	npm ci --silent --no-audit --no-fund
	touch $@

test-deps: install $(BLENDER_VENV)/.installed node_modules/.installed
	./scripts/system-deps.sh

# The import layers first (pyproject.toml's [tool.importlinter]), then the tests.
test: test-deps
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m pytest -q

# Every benchmark runs even if one fails; the target fails at the end if any did.
bench: test-deps
	@failed=""; for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || failed="$$failed $$b"; done; \
	if [ -n "$$failed" ]; then echo "benchmarks that failed:$$failed"; exit 1; fi

clean:
	rm -rf $(VENV) $(BLENDER_VENV) node_modules quadrig-demo
