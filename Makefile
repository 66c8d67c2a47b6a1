# The two commands of the README's quick start, and the ones run on purpose.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean test-vcan soak

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plot,cluster,mf4]'
	touch $@

demo: $(STAMP)
	$(BIN)/hil demo

lint: $(STAMP)
	$(BIN)/ruff check .

# Two passes (docs/testing.md): everything but the wall-clock tests on TEST_WORKERS xdist
# workers, then the tests marked wallclock (real time, latency, prompt stops, tmux terminals)
# alone, one at a time, so that no other test's load is beside them. Both always run.
TEST_WORKERS ?= 2
test: lint
	@status=0; \
	echo "$(BIN)/pytest -q -n $(TEST_WORKERS) -m 'not wallclock'"; \
	$(BIN)/pytest -q -n $(TEST_WORKERS) -m 'not wallclock' || status=$$?; \
	echo "$(BIN)/pytest -q -m wallclock"; \
	$(BIN)/pytest -q -m wallclock || status=$$?; \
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
	rm -rf $(VENV) .pytest_cache .ruff_cache build dist
