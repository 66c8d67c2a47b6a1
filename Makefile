# The two commands of the README's quick start, and the ones run on purpose.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean test-vcan soak

# The mf4 extra stays out of the main venv: python-can imports asammdf (and pandas) at
# `import can` when it is installed, about 0.5 s of CPU in every process that imports can
# (docs/performance.md). Its one test runs in a venv of its own, .venv-mf4.
MF4_VENV  ?= .venv-mf4
MF4_STAMP := $(MF4_VENV)/.installed

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plot,cluster]'
	touch $@

$(MF4_STAMP): pyproject.toml
	test -x $(MF4_VENV)/bin/python || $(PYTHON) -m venv $(MF4_VENV)
	$(MF4_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(MF4_VENV)/bin/python -m pip install --quiet -e '.[test,mf4]'
	touch $@

demo: $(STAMP)
	$(BIN)/hil demo

lint: $(STAMP)
	$(BIN)/ruff check .

# Three passes (docs/testing.md): everything but the wall-clock and MF4 tests on TEST_WORKERS
# xdist workers; the tests marked wallclock (real time, latency, prompt stops, tmux terminals)
# alone, one at a time, so that no other test's load is beside them; the tests marked mf4 in
# .venv-mf4. All always run.
TEST_WORKERS ?= 2
test: lint $(MF4_STAMP)
	@status=0; \
	echo "$(BIN)/pytest -q -n $(TEST_WORKERS) -m 'not wallclock and not mf4'"; \
	$(BIN)/pytest -q -n $(TEST_WORKERS) -m 'not wallclock and not mf4' || status=$$?; \
	echo "$(BIN)/pytest -q -m 'wallclock and not mf4'"; \
	$(BIN)/pytest -q -m 'wallclock and not mf4' || status=$$?; \
	echo "$(MF4_VENV)/bin/pytest -q -m mf4"; \
	$(MF4_VENV)/bin/pytest -q -m mf4 || status=$$?; \
	exit $$status

# Real SocketCAN tests (tests/vcan) on vcan0 in a guest kernel under qemu; see docs/testing.md.
test-vcan: $(STAMP)
	bash ci/vcan-stage.sh

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

# One real-time run of SOAK_S seconds at 10 Hz, RSS sampled every minute (bench/soak.py): RSS
# growth <= 5 MB and no missed reply. An hour by default; not in CI.
SOAK_S ?= 3600
soak: $(STAMP)
	$(BIN)/python bench/soak.py --duration $(SOAK_S)

clean:
	rm -rf $(VENV) $(MF4_VENV) .pytest_cache .ruff_cache build dist
