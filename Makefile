# The README's two commands: `make demo` (run the default case end to end) and `make test`.
# Both build .venv first when it is missing or older than the files that define it.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.ibsolver-setup-stamp
DEPS   := pyproject.toml scripts/setup.sh scripts/requirements.txt scripts/constraints.txt.in

# OpenMPI refuses to start as root without these (tests and CI run as root here), and needs
# oversubscription to start more ranks than cores.
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1

DEMO_CASE ?= cases/push
DEMO_T_END ?= 0.02
PYTEST_ARGS ?=

.PHONY: setup demo test test-slow bench info clean-venv

$(STAMP): $(DEPS)
	bash scripts/setup.sh
	@touch $(STAMP)

setup: $(STAMP)

info: $(STAMP)
	$(VENV)/bin/ibsolver info

demo: $(STAMP)
	$(VENV)/bin/ibsolver run $(DEMO_CASE) --overwrite --t-end $(DEMO_T_END)

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) benchmarks/bench_stokeslet.py

clean-venv:
	rm -rf $(VENV)
