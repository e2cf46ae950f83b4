"""`shovelsim export-fmu`: the scenario as one FMU container, in fmpy, fmusim and libcosim, with the
per-pass estimates of the Python master."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from shovelsim import cli
from shovelsim.sim import export_fmu
from shovelsim.sim import master
from shovelsim.studies import report_run
from shovelsim.sim import scenario

# fmusim, the FMI reference importer (modelica/Reference-FMUs), when this machine has it: $FMUSIM or on PATH.
FMUSIM = Path(os.environ.get("FMUSIM") or shutil.which("fmusim") or "/nonexistent/fmusim")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    sc = scenario.load(scenario.default_scenario())
    out = tmp_path_factory.mktemp("export") / "truck-loading.fmu"
    assert cli.main(["export-fmu", str(scenario.default_scenario()), str(out)]) == 0
    return sc, out


def test_the_container_validates_and_exposes_the_scenarios_parameters_and_record(exported):
    sc, path = exported
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    assert variables["method_iii.method"].causality == "parameter" and variables["method_iii.method"].start == "3"
    assert variables["processor.filter_position"].start == "2"
    assert all(f"{i}.{v}" in variables for i, v in sc.record)  # every recorded variable, by its own name


def test_its_model_description_is_the_projects_with_every_unit_and_the_scenarios_stop_time(exported):
    """What a vendor tool reads first: the project's author, licence, copyright and version (not the toolbox's
    host user and "Proprietary"), the scenario's stop time as the default experiment (the first pass ends at 15 s),
    and on every Real the unit its own FMU declares (oracle: the contained FMUs' model descriptions)."""
    sc, path = exported
    md = fmpy.read_model_description(str(path))
    assert md.author == "shovelsim" and md.license.startswith("BSD-3-Clause") and "shovelsim" in md.copyright
    assert md.defaultExperiment.stopTime == str(sc.stop_time) or float(md.defaultExperiment.stopTime) == sc.stop_time
    sources = {name: {v.name: v.unit for v in fmpy.read_model_description(str(spec.path)).modelVariables}
               for name, spec in sc.fmus.items()}
    reals = [v for v in md.modelVariables if v.type == "Real" and v.name != "time"]
    assert reals and all(v.unit for v in reals)
    for v in reals:
        instance, _, variable = v.name.removeprefix("fast.").partition(".")
        assert v.unit == sources[instance][variable], v.name
    units = {u.name for u in md.unitDefinitions}
    assert {v.unit for v in reals} <= units


def test_its_per_pass_estimates_equal_the_python_masters(exported):
    """The same exchange (a 10 ms FMU's outputs held to its next communication point): every estimate of
    every pass within 0.1 % of the master's, and the operator's phases change at the same samples."""
    sc, path = exported
    names = [f"{i}.{v}" for i, v in sc.record]
    out = _in_a_child_process(path, sc.stop_time, sc.record_interval, names)
    contained = master.Result(sc, out["time"], {n: np.asarray(out[n], dtype=float) for n in names}, 0.0)
    ours = master.run(sc, progress=False)
    rows_c, rows_m = report_run.passes(contained), report_run.passes(ours)
    assert len(rows_c) == len(rows_m) == 4
    compared = 0
    for a, b in zip(rows_c, rows_m):
        for name, estimate in b["estimates"].items():
            if estimate["payload_estimate"]:
                assert abs(a["estimates"][name]["payload_estimate"] / estimate["payload_estimate"] - 1) < 1e-3, \
                    (b["pass"], name)
                compared += 1
    assert compared >= 10

    def changes(phase):
        return [k for k in range(1, len(phase)) if phase[k] != phase[k - 1]]
    assert changes(contained["operator.phase"]) == changes(ours["operator.phase"])


def test_a_profiled_container_counts_each_fmus_steps(tmp_path):
    """make bench's counters (export_fmu.profile_variables): each a variable of the container built with them,
    recorded by a host, and every FMU's counted steps together within the host's wall time (the parts within the
    whole)."""
    import time
    sc = scenario.load(scenario.default_scenario())
    counters = export_fmu.profile_variables(sc)
    assert set(counters) == set(sc.fmus)
    path = export_fmu.export(sc, tmp_path / "profiled.fmu", profiling=True)
    assert set(counters.values()) <= {v.name for v in fmpy.read_model_description(str(path)).modelVariables}
    started = time.perf_counter()
    out = _in_a_child_process(path, 20.0, 0.01, list(counters.values()))
    wall = time.perf_counter() - started
    steps = {name: 20.0 / out[counter][-1] for name, counter in counters.items()}  # simulated time / real-time factor
    assert all(np.isfinite(t) and t > 0.0 for t in steps.values()), steps
    assert sum(steps.values()) < wall, (steps, wall)


def _in_a_child_process(path: Path, stop_time: float, interval: float, names: list[str],
                        start_values: dict | None = None) -> dict:
    """fmpy runs the container in a process of its own: a C host's crash must not take the test run along,
    and the container's embedded FMUs must not meet the ones earlier tests loaded into this process."""
    result = path.with_suffix(".npz")
    script = ("import sys, json, numpy as np, fmpy\n"
              "names = json.loads(sys.argv[4])\n"
              "r = fmpy.simulate_fmu(sys.argv[1], stop_time=float(sys.argv[2]), step_size=0.01, "
              "output_interval=float(sys.argv[3]), output=names, start_values=json.loads(sys.argv[6]))\n"
              "np.savez(sys.argv[5], time=r['time'], **{n: np.asarray(r[n], dtype=float) for n in names})\n")
    done = subprocess.run([sys.executable, "-c", script, str(path), str(stop_time), str(interval), json.dumps(names),
                           str(result), json.dumps(start_values or {})], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    with np.load(result) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.skipif(not FMUSIM.exists(), reason="no fmusim here (set FMUSIM to its path, or put it on PATH)")
def test_it_runs_in_fmusim_a_c_host(exported, tmp_path):
    _, path = exported
    result = tmp_path / "out.csv"
    done = subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", "20", "--output-interval", "0.1",
                           "--output-file", str(result), str(path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = list(csv.DictReader(result.open()))
    theta = np.array([float(r["plant.theta1"]) for r in rows])
    assert len(rows) >= 200 and np.ptp(theta) > 1.0  # the loaded swing happened in a C host


LIBCOSIM = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_step_size(step_size=int(1e7))
slave = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="shovel"))
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
refs = {v.name.decode(): v.reference for v in execution.slave_variables(slave)}
assert execution.simulate_until(int(20e9))
print(observer.last_real_values(slave, [refs["plant.theta1"]])[0])
"""


def test_it_runs_in_libcosim(exported):
    _, path = exported
    done = subprocess.run([sys.executable, "-c", LIBCOSIM, str(path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert abs(float(done.stdout.strip().splitlines()[-1])) > 1.0  # swung out to the truck


def test_a_scenario_a_container_cannot_nest_is_refused_with_one_line(tmp_path, capsys):
    three = tmp_path / "three-rates.toml"
    three.write_text(f'extends = "{scenario.default_scenario()}"\n[fmus.processor]\nstep = 0.005\n')
    assert cli.main(["export-fmu", str(three), str(tmp_path / "x.fmu")]) == 1
    err = capsys.readouterr().err.strip()
    assert "cannot be exported as one FMU: the FMUs step at 0.001, 0.005, 0.01 s" in err and "\n" not in err
    assert not (tmp_path / "x.fmu").exists()
    assert export_fmu.containable(scenario.load(scenario.default_scenario())) is None


def test_the_cycle_table_travels_inside_the_system_fmu_and_the_projects_cycles_are_selectable_by_name(tmp_path):
    """A scenario naming its own cycle table: the export packs it into the Operator's resources and sets the
    parameter to its bare name, so the system FMU carries no host path: with the file deleted it still runs that
    cycle (its first pass's payload). The project's cycles (scenarios/cycles) ride along: cycle_file = "tare.csv"
    runs the tare cycle's empty passes."""
    cycle = tmp_path / "site" / "my-cycle.csv"
    cycle.parent.mkdir()
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,77000,6.0,150000,90,0,2.5,1\n")
    sc = scenario.load(scenario.default_scenario(), {"operator.cycle_file": str(cycle)})
    out = tmp_path / "system.fmu"
    export_fmu.export(sc, out)
    md = fmpy.read_model_description(str(out))
    start = {v.name: v.start for v in md.modelVariables}
    assert start["operator.cycle_file"] == "my-cycle.csv"  # a bare name, without the toolbox's leading newline
    cycle.unlink()
    shutil.rmtree(cycle.parent)

    def first_payload(**start_values):
        result = _in_a_child_process(out, 8.0, 0.01, ["operator.pass_payload"], start_values)
        return float(np.max(result["operator.pass_payload"]))
    assert first_payload() == 77000.0
    assert first_payload(**{"operator.cycle_file": "tare.csv"}) == 0.0
