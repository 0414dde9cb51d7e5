# orchard-sim: everything a fresh machine needs goes through these targets.
#   make demo   creates .venv, installs everything, runs scenarios/demo.yaml
#   make test   creates .venv if missing, installs, runs the test suite

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

# Debian packages for headless MuJoCo rendering (EGL on Mesa); installed only when missing.
SYSTEM_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri

.PHONY: install system-deps demo test lint gates format bench ndt-study icp-study tag-study calibrate-gnss clean

install: $(STAMP)

system-deps:
	@missing=""; for pkg in $(SYSTEM_PACKAGES); do \
	  dpkg -s $$pkg >/dev/null 2>&1 || missing="$$missing $$pkg"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(STAMP): pyproject.toml constraints.txt | system-deps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e ".[dev,ray]"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/orchard-sim run scenarios/demo.yaml --out results/demo

# On every core (pytest-xdist): each test file on one worker, so that a file's module
# fixtures (the maps and runs its tests share) are built once. Serial: add -p no:xdist.
test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile

gates: $(STAMP)
	ORCHARD_SIM_CACHE=results/map-cache $(VENV)/bin/orchard-sim gate scenarios/ci/ \
	  --out results/gates --junit results/gates/junit.xml

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy orchard_sim nav_stack

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: $(STAMP)
	$(PY) benchmarks/bench_physics.py
	$(PY) benchmarks/bench_lidar.py
	$(PY) benchmarks/bench_loop.py
	$(PY) benchmarks/bench_nav.py
	$(PY) benchmarks/bench_registration.py
	$(PY) benchmarks/bench_tags.py
	$(PY) benchmarks/bench_graph.py
	$(PY) benchmarks/bench_kiss.py
	$(PY) benchmarks/bench_obstacles.py
	$(PY) benchmarks/bench_bag.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_rerun.py
	$(PY) benchmarks/bench_startup.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_scale.py

# The NDT study re-run under field realism (scenarios/papers/ndt_trellis/REPORT.md): three
# (and the ideal comparison) sweeps, their reports, and the small tables the report quotes,
# copied beside it. About two hours on 2 cores; --resume keeps finished runs.
NDT := scenarios/papers/ndt_trellis
ndt-study: $(STAMP)
	@mkdir -p $(NDT)/tables
	for s in comparison speed ablation ideal; do \
	  ORCHARD_SIM_CACHE=results/map-cache $(VENV)/bin/orchard-sim sweep $(NDT)/$$s.yaml \
	    --out results/ndt_field_$$s --resume || exit 1; \
	  $(VENV)/bin/orchard-sim report results/ndt_field_$$s --reference $(NDT)/study.yaml || exit 1; \
	  cp results/ndt_field_$$s/aggregate.csv $(NDT)/tables/$$s.csv; \
	  cp results/ndt_field_$$s/results.csv $(NDT)/tables/$${s}_runs.csv; \
	  ORCHARD_SIM_CACHE=results/map-cache $(PY) -m orchard_sim.viz.map_table $(NDT)/$$s.yaml \
	    $(NDT)/tables/$${s}_maps.csv || exit 1; \
	done
	$(PY) -m orchard_sim.viz.study_tables $(NDT)/tables > $(NDT)/tables/report_tables.md

# The ICP study (scenarios/papers/sift_icp_ins/REPORT.md): the comparison and speed sweeps,
# their reports, the error-growth tables and figures, and the small tables the report
# quotes, copied beside it. About an hour and a half on 2 cores; --resume keeps finished runs.
ICP := scenarios/papers/sift_icp_ins
icp-study: $(STAMP)
	@mkdir -p $(ICP)/tables
	for s in comparison speed; do \
	  ORCHARD_SIM_CACHE=results/map-cache $(VENV)/bin/orchard-sim sweep $(ICP)/$$s.yaml \
	    --out results/icp_$$s --resume || exit 1; \
	  $(VENV)/bin/orchard-sim report results/icp_$$s --reference $(ICP)/study.yaml || exit 1; \
	  cp results/icp_$$s/aggregate.csv $(ICP)/tables/$$s.csv; \
	  cp results/icp_$$s/results.csv $(ICP)/tables/$${s}_runs.csv; \
	  $(PY) -m orchard_sim.viz.error_growth results/icp_$$s $(ICP)/tables/$${s}_error_growth.csv \
	    --every 10 --plot $(ICP)/$${s}_error_growth.png || exit 1; \
	done
	ORCHARD_SIM_CACHE=results/map-cache $(VENV)/bin/orchard-sim sweep $(ICP)/obstacles.yaml \
	  --out results/icp_obstacles --resume || exit 1
	cp results/icp_obstacles/aggregate.csv $(ICP)/tables/obstacles.csv
	cp results/icp_obstacles/results.csv $(ICP)/tables/obstacles_runs.csv
	$(PY) -m orchard_sim.viz.icp_study_tables $(ICP)/tables > $(ICP)/tables/report_tables.md

# The tag study (scenarios/papers/april_lio_sam/REPORT.md): the spacing (orchard and
# greenhouse-like), speed and map sweeps, the detection-stability test, and the small tables
# the report quotes, copied beside it. About two hours on 2 cores; --resume keeps finished runs.
TAG := scenarios/papers/april_lio_sam
TAG_MAP_METHODS := lio_sam,april_lio_sam,lio_sam_gnss,ndt
tag-study: $(STAMP)
	@mkdir -p $(TAG)/tables results/tag_map
	for s in spacing spacing_greenhouse speed; do \
	  $(VENV)/bin/orchard-sim sweep $(TAG)/$$s.yaml --out results/tag_$$s --resume || exit 1; \
	  $(VENV)/bin/orchard-sim report results/tag_$$s --reference $(TAG)/study.yaml || exit 1; \
	  cp results/tag_$$s/aggregate.csv $(TAG)/tables/$$s.csv; \
	  cp results/tag_$$s/results.csv $(TAG)/tables/$${s}_runs.csv; \
	done
	for seed in 0 1 2 3 4; do \
	  test -f results/tag_map/seed-$$seed/ndt/map_metrics.json || \
	  $(VENV)/bin/orchard-sim map $(TAG)/map.yaml --method $(TAG_MAP_METHODS) --seed $$seed \
	    --out results/tag_map/seed-$$seed > /dev/null || exit 1; \
	done
	$(PY) -m orchard_sim.viz.tag_study_tables maps results/tag_map $(TAG)/tables/map.csv
	$(PY) -m orchard_sim.harness.tag_stability $(TAG)/tables/stability.csv --seeds 5
	$(PY) -m orchard_sim.viz.tag_study_tables report $(TAG)/tables > $(TAG)/tables/report_tables.md

# The robot's GNSS receiver calibration (orchard_sim/sensors/gnss_calibration.py): ten
# 20-minute sessions at two calibration orchards, about 3 minutes. The filters' defaults
# (GnssInsEkf's gnss_*sigma_scale, gnss_*excess_scale, gnss_*open_sd_m, gnss_*max_excess)
# are its pooled rows, rounded; a test holds them to it.
calibrate-gnss: $(STAMP)
	@mkdir -p scenarios/calibration
	$(PY) -m orchard_sim.sensors.gnss_calibration scenarios/calibration/gnss_receiver.csv

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache .mypy_cache
