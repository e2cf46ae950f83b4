# Every target bootstraps .venv and builds what it needs.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all fmus test run run-rigid loadpin-demo bench campaign regress check-robust calibration generate clean

all: fmus

# constraints.txt pins every transitive dependency to the versions the tests passed with
# (regenerate: .venv/bin/pip freeze --exclude-editable > constraints.txt).
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,cluster,platforms]"
	touch $(STAMP)

fmus: $(STAMP)
	$(PY) -m shovelsim.codegen.build

test: fmus
	$(PY) -m pytest -q -rfE

# The main job on the Exudyn plant (its closed loop runs at about real time here).
run: fmus
	$(VENV)/bin/shovelsim run scenarios/truck-loading-exudyn.toml

run-rigid: fmus
	$(VENV)/bin/shovelsim run scenarios/truck-loading.toml

loadpin-demo: fmus
	$(VENV)/bin/shovelsim loadpin-demo --out out/loadpin-chain

bench: fmus
	$(VENV)/bin/shovelsim bench

# The shipped campaigns, each run whatever the others' verdicts: the nominal machine (default.toml), what
# nobody has measured (field-envelope.toml) and the load-pin chain's faults beyond it (faults.toml); exits
# non-zero when a threshold of any is breached.
campaign: fmus
	status=0; \
	for c in default field-envelope faults; do \
	    $(VENV)/bin/shovelsim campaign scenarios/campaigns/$$c.toml || status=1; \
	done; \
	exit $$status

# The shipped regression suite (scenarios/suites/cycles.toml: every scripted cycle, both plants) against its
# goldens; exits 3 when a case regressed (docs/regression.md). make test runs its quick cases.
regress: fmus
	$(VENV)/bin/shovelsim regress scenarios/suites/cycles.toml

# valgrind memcheck of every C FMU's lifecycle, the closed loop under ASan/UBSan (needs valgrind),
# and 30 s of fuzzing per C FMU
check-robust: fmus
	$(PY) -m shovelsim.qa.robust

# Regenerate the synthetic calibration table from the true pin (then rebuild the processor).
calibration: fmus
	$(VENV)/bin/shovelsim calibrate
	$(PY) -m shovelsim.codegen.build LoadPinProcessor

# Regenerate the code derived from the machine file (shovel model, hoist torque table).
generate: $(STAMP)
	$(PY) -m shovelsim.codegen.shovel_model
	$(PY) -m shovelsim.codegen.drive_tables

clean:
	rm -rf build fmus out
