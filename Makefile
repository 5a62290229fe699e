# Two commands on a fresh machine with python3 (3.10-3.13) and make: `make demo`, `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-core bench results vehicle-results robustness lock clean

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) tools/make_venv.py $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m auv_tools.demo

# Two workers (pytest-xdist; each on a ROS domain of its own), then the `solo` tests one at a
# time (their nodes run under SCHED_FIFO and would starve the other worker: tests/conftest.py).
test: $(STAMP)
	$(PY) -m pytest -q -n 2 -m "not solo"; parallel=$$?; \
	$(PY) -m pytest -q -p no:xdist -m solo; solo=$$?; \
	exit $$(( parallel || solo ))

test-core: $(STAMP)
	$(PY) -m pytest -q -m "not ros"

bench: $(STAMP)
	$(PY) benchmarks/lockstep_vs_relay.py
	$(PY) benchmarks/realtime_latency.py
	$(PY) benchmarks/recorder_throughput.py
	$(PY) benchmarks/campaign_wall_time.py

# Re-run the thesis campaign (38 runs through the nodes) and regenerate docs/results.md.
results: $(STAMP)
	$(VENV)/bin/auv_bag campaign config/campaigns/thesis.yaml \
		--output-dir runs/thesis-$$(date +%Y%m%d-%H%M%S) --report docs/results.md

# Re-run the vehicle campaign (issue 10: 540 runs with the real fin) on the ROS-free core engine
# (the nodes' own objects, bit-identical to the lockstep nodes), then 6 of its runs drawn with a
# seed again through the nodes and compared bit for bit (`--check-nodes`, exit 1 on a
# mismatch); writes docs/vehicle_results.md. 622 s of runs plus the 6 node checks (about 13 min
# in all) on the 2-core AMD EPYC, 2026-12-17; 1627 s of runs (486 then) on the Intel Xeon.
vehicle-results: $(STAMP)
	$(VENV)/bin/auv_bag campaign config/campaigns/vehicle.yaml --engine core -j 2 \
		--check-nodes 6 --output-dir runs/vehicle-$$(date +%Y%m%d-%H%M%S) \
		--report docs/vehicle_results.md

# The Monte Carlo robustness campaign (issue 12, docs/robustness.md): 400 runs of 40 s (5 laws x
# luenberger/kalman x +-10/+-20 % x 20 draws) on the fast loop, 4 of them again through the
# nodes (exit 1 on a mismatch); resumable: run it again after an interruption. 18.5 min on the
# 2-core Intel Xeon, 7 min on an AMD EPYC (2026-12-17); `--scheduler ADDRESS` runs it on a
# Dask cluster.
robustness: $(STAMP)
	$(VENV)/bin/auv_bag montecarlo config/campaigns/robustness.yaml -j 2 --check-nodes 4 \
		--output-dir runs/robustness --report docs/robustness_results.md

# Re-resolve the pinned closure from requirements.in (needs the package registry).
lock:
	rm -rf .lockvenv && $(PYTHON) -m venv .lockvenv
	.lockvenv/bin/pip install --quiet -r requirements.in
	# The ros-* wheels also register import-name distributions (rclpy, sensor_msgs, ...)
	# that are not on the registry: pin only what pip can fetch.
	.lockvenv/bin/pip freeze --exclude-editable | grep -vE '^(rclpy|rcutils|[A-Za-z0-9]+_[A-Za-z0-9_]+)==' \
		| sort > requirements.lock
	rm -rf .lockvenv

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
