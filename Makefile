# bezier_leap — the two commands of the README:
#   make demo   plan the leap with its landing, execute it in MuJoCo through the three nodes (re-planning), print the summary
#   make test   run the whole test suite
# Both run the idempotent set-up first (scripts/bootstrap.sh: .venv, ROS 2 Jazzy wheels,
# interface package, this package). A second set-up takes seconds.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?= --durations=15

.PHONY: setup demo test bench reproduce clean

setup:
	@scripts/bootstrap.sh

demo: setup
	$(VENV)/bin/bezier_leap demo

test: setup
	scripts/run_tests.sh $(PYTEST_ARGS)

bench: setup
	$(VENV)/bin/bezier_leap bench all

reproduce: setup
	$(VENV)/bin/bezier_leap reproduce --full

clean:
	rm -rf build install log .pytest_cache
