# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SCENARIO ?= scenarios/jsbsim_5uav.toml
# The ground station used by the tests, without its GUI modules' dependencies (see pyproject.toml).
MAVPROXY := mavproxy==1.8.75
# pytest-xdist workers of `make test`: the wall-clock ground-station tests wait on the aircraft, the other worker
# runs meanwhile (docs/development.md).
TEST_WORKERS ?= 2

.PHONY: run test test-fast lint bench montecarlo ray clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m pip install --quiet --no-deps '$(MAVPROXY)'
	touch $(STAMP)

# The default scenario (JSBSim plants over MAVLink), then the paper's own kinematic case.
run: $(STAMP)
	$(BIN)/sitl run $(SCENARIO)
	$(BIN)/sitl run scenarios/paper_5uav.toml

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

# The unit tests only (markers in tests/conftest.py): no subprocess, socket, JSBSim or whole run.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m unit

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/controller_step.py
	$(BIN)/python bench/qp_paths.py
	$(BIN)/python bench/autopilot_tracking.py
	$(BIN)/python bench/recording_overhead.py
	$(BIN)/python bench/sitl_rtf.py
	$(BIN)/python bench/jsbsim_scale.py
	$(BIN)/python bench/scale.py
	$(BIN)/python bench/swarm_faults.py

# Long: the Monte Carlo campaigns of the README (resumable).
montecarlo: $(STAMP)
	$(BIN)/python bench/monte_carlo.py --paper-seeds 200 --jsbsim-seeds 20 --workers 2

# Optional: Ray, for `sitl sweep --backend ray` (and the test that compares it with the local pool).
ray: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,ray]'

clean:
	rm -rf $(VENV) runs build *.egg-info
