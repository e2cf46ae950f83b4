"""The engines: the FMU container (the default wherever a scenario can be contained) and the Python master give
the same results; what cannot be contained runs on the master; a wrong choice or a failing container run is
one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shovelsim import cli
from shovelsim.sim import engine
from shovelsim.studies import report_run
from shovelsim.sim import scenario
from shovelsim.sim.scenario import ScenarioError

RIGID = scenario.default_scenario()
EXUDYN = RIGID.with_name("truck-loading-exudyn.toml")


def three_rates(tmp_path):
    """The rigid scenario with the processor at 5 ms: three rates, which a container (two) cannot nest."""
    path = tmp_path / "three-rates.toml"
    path.write_text(f'extends = "{RIGID}"\n[fmus.processor]\nstep = 0.005\n')
    return path


def test_auto_takes_the_container_for_both_plants_and_the_master_for_what_cannot_be_contained(tmp_path):
    assert engine.choose(scenario.load(RIGID)) == "container"
    assert engine.choose(scenario.load(EXUDYN)) == "container"  # a Python FMU, no Python inside its solver step
    assert engine.choose(scenario.load(RIGID), "master") == "master"
    assert engine.choose(scenario.load(three_rates(tmp_path))) == "master"
    with pytest.raises(ScenarioError, match="the FMUs step at 0.001, 0.005, 0.01 s.*--engine master"):
        engine.choose(scenario.load(three_rates(tmp_path)), "container")
    with pytest.raises(ScenarioError, match="engine 'fast'"):
        engine.choose(scenario.load(RIGID), "fast")


def test_the_exudyn_plant_runs_in_the_container_as_on_the_master(tmp_path):
    """One braked loaded swing on the Exudyn plant: the per-pass estimates of both engines within 0.1 %."""
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,90000,6.0,150000,60,1,2.5,1\n")
    passes = {}
    for name in ("container", "master"):
        sc = scenario.load(EXUDYN, {"operator.cycle_file": str(cycle)})
        sc.stop_time = 20.0
        passes[name] = report_run.passes(engine.run(sc, name))
    assert len(passes["master"]) == len(passes["container"]) == 1
    assert passes["master"][0]["estimates"]["method_ii"]["payload_estimate"] > 80000.0  # it weighed the pass
    for est, value in passes["master"][0]["estimates"].items():  # motor current: 0 on the brake, flagged, alike
        other = passes["container"][0]["estimates"][est]["payload_estimate"]
        assert abs(other - value["payload_estimate"]) < 1e-3 * 90000.0, est


def test_a_record_interval_the_container_cannot_step_to_falls_back_to_the_master():
    sc = scenario.load(RIGID)
    sc.record_interval = 0.005  # the container steps at the estimators' 10 ms
    assert "record_interval = 0.005 s is not a multiple" in engine.why_not_container(sc)
    assert engine.choose(sc) == "master"


def test_both_engines_write_the_same_results(tmp_path):
    """results.csv with the same columns and instants, summary.json with the same passes and estimates (each
    per-pass estimate within 0.1 % of payload: the engines exchange alike, the C FMUs' arithmetic is the same)."""
    overrides = {"operator.cycle_file": str(RIGID.parent / "cycles" / "truck-loading.csv")}
    summaries = {}
    for name in ("container", "master"):
        summaries[name] = report_run.run(RIGID, tmp_path / name, overrides, progress=False, engine=name)
    heads = {n: (tmp_path / n / "results.csv").open().readline() for n in summaries}
    assert heads["container"] == heads["master"]
    rows = {n: sum(1 for _ in (tmp_path / n / "results.csv").open()) for n in summaries}
    assert rows["container"] == rows["master"] > 10000
    plots = {n: sorted(p.name for p in (tmp_path / n).glob("*.png")) for n in summaries}
    assert plots["container"] == plots["master"] and plots["master"]
    a, b = summaries["container"], summaries["master"]
    assert set(a) == set(b) and len(a["passes"]) == len(b["passes"]) == 4
    compared = 0
    for pa, pb in zip(a["passes"], b["passes"]):
        for est, value in pb["estimates"].items():
            if value["payload_estimate"]:
                assert abs(pa["estimates"][est]["payload_estimate"] - value["payload_estimate"]) < 1e-3 * pb["payload_true"]
                compared += 1
    assert compared >= 10


def test_the_container_is_built_once_and_reused_with_other_parameter_values(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "CONTAINERS", tmp_path / "containers")
    one = engine.container_for(scenario.load(RIGID, {"loadpin.seed": 1}))
    two = engine.container_for(scenario.load(RIGID, {"loadpin.seed": 2}))
    assert one == two and len(list((tmp_path / "containers").glob("*.fmu"))) == 1
    other = engine.container_for(scenario.load(RIGID, {"loadpin.seed": 1, "drives.seed": 3}))  # one more parameter
    assert other != one


def test_parameter_values_reach_the_contained_fmus():
    """A seed set at the run, not baked into the cached container: a different noise gives a different record."""
    records = []
    for seed in (1, 2, 1):
        sc = scenario.load(RIGID, {"loadpin.seed": seed})
        sc.stop_time = 2.0
        records.append(engine.run(sc)["processor.rope_tension"])
    assert np.array_equal(records[0], records[2]) and not np.array_equal(records[0], records[1])


def test_a_failing_container_run_is_one_line_naming_the_scenario(tmp_path, monkeypatch):
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(b"not a zip")
    monkeypatch.setattr(engine, "container_for", lambda sc: broken)
    sc = scenario.load(RIGID)
    sc.stop_time = 1.0
    with pytest.raises(ScenarioError) as err:
        engine.run(sc)
    message = str(err.value)
    assert str(RIGID) in message and "the FMU container's run failed" in message and "\n" not in message


def test_the_cli_takes_the_engine_and_says_which_ran(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", str(RIGID), "--out", str(out), "--engine", "master", "--set", "operator.cycle_file="
                     + str(RIGID.parent / "cycles" / "tare.csv")]) == 0
    assert "engine: master (as asked)" in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["scenario"] == "truck-loading"
    assert cli.main(["run", str(three_rates(tmp_path)), "--out", str(tmp_path / "x"), "--engine", "container"]) == 1
    err = capsys.readouterr().err.strip()
    assert "cannot run it: the FMUs step at" in err and "\n" not in err
    assert not (tmp_path / "x").exists()


def test_the_container_engines_own_loop_records_what_fmpys_simulate_fmu_records(tmp_path):
    """The engine steps the container on fmpy's FMU2Slave and reads the record into preallocated arrays; fmpy's
    simulate_fmu (the oracle: its own loop and recorder) on the same container, start values and record gives the
    same record to the bit, with a parameter set and Real, Integer and Boolean variables among the recorded. (In a
    process of its own, as the engine's: the container's FMUs must not meet those this process has loaded.)"""
    import subprocess
    import sys
    import fmpy
    sc = scenario.load(RIGID, {"method_ii.n_filters": 12})
    sc.stop_time = 8.0
    names = [f"{i}.{v}" for i, v in sc.record]
    ours = engine.run_container(sc)
    container = engine.container_for(sc)
    kinds = {v.type for v in fmpy.read_model_description(container).modelVariables if v.name in names}
    assert {"Real", "Integer", "Boolean"} <= kinds
    job = {"fmu": str(container), "stop_time": sc.stop_time, "interval": sc.record_interval, "names": names,
           "start_values": engine._start_values(sc), "out": str(tmp_path / "theirs.npz")}
    script = ("import json, sys, numpy as np, fmpy\njob = json.loads(sys.argv[1])\n"
              "r = fmpy.simulate_fmu(job['fmu'], stop_time=job['stop_time'], output_interval=job['interval'], "
              "output=job['names'], start_values=job['start_values'])\n"
              "np.savez(job['out'], time=r['time'], **{n: np.asarray(r[n], dtype=float) for n in job['names']})\n")
    subprocess.run([sys.executable, "-c", script, json.dumps(job)], check=True, capture_output=True, timeout=600)
    with np.load(job["out"]) as theirs:
        assert np.array_equal(ours.time, theirs["time"])
        for name in names:
            assert np.array_equal(ours.columns[name], theirs[name]), name


def test_a_contained_fmu_failing_in_its_step_is_named_with_its_reason():
    """An end stop no 1 ms step can integrate (1e15 N/m, the crowd started beyond it): the plant fails in its second
    step; the run's error is one line with the plant's own reason, not only the containers passing it up."""
    sc = scenario.load(RIGID, {"plant.stop_stiffness": 1e15, "plant.d3_start": 15.5})
    sc.stop_time = 1.0
    with pytest.raises(ScenarioError) as err:
        engine.run(sc, "container")
    message = str(err.value)
    assert "plant.fmu: ShovelPlantRigid: " in message and "fmi2DoStep failed" in message and "\n" not in message


def test_the_container_engine_shows_progress_over_the_simulated_time(capsys):
    """As the master engine does: a bar over the simulated seconds, fed by the child's progress lines (every 0.5 s of
    wall time), on stderr; none with progress off. The record is the same either way."""
    sc = scenario.load(RIGID)
    shown = engine.run_container(sc, progress=True)
    bar = capsys.readouterr().err.replace("\r", "\n")
    done = [int(m) for m in __import__("re").findall(r"(\d+)/110 s simulated", bar)]
    assert done and max(done) == 110, bar[-500:]  # to the end
    quiet = engine.run_container(sc, progress=False)
    assert "simulated" not in capsys.readouterr().err
    assert all(np.array_equal(shown[name], quiet[name]) for name in shown.columns)


def test_an_input_is_recorded_on_the_container_engine_as_on_the_master():
    """A container exposes its FMUs' outputs only; an input is recorded by the output that feeds it, one record
    instant earlier: what the input held over the step before (the master records the input itself). The brake
    signal the estimator gets agrees with the master's from the first step on (at the start the master records the
    input's start value); where the record interval is not the container's step it cannot: refused, and auto takes
    the master."""
    sc = scenario.load(RIGID)
    sc.stop_time = 20.0
    sc.record += [("method_ii", "hoist_brake"), ("method_ii", "hoist_current")]
    contained, master_run = engine.run(sc, "container", progress=False), engine.run(sc, "master", progress=False)
    brake = contained["method_ii.hoist_brake"]
    assert np.ptp(brake) == 1.0 and np.array_equal(brake[1:], master_run["method_ii.hoist_brake"][1:])
    assert np.array_equal(contained["method_ii.hoist_current"][1:], contained["drives.hoist_current_measured"][:-1])
    sc.record_interval = 0.02
    with pytest.raises(ScenarioError, match="records an input .* only with record_interval"):
        engine.run(sc, "container", progress=False)
    assert engine.choose(sc, "auto") == "master"  # auto takes the engine that can


def test_a_child_that_dies_releasing_the_fmus_after_its_record_is_whole_loses_nothing(monkeypatch, capsys):
    """The container's child writes its record, whole (renamed into place), before it releases the FMUs: killed
    there (a heap corruption seen now and then with the Exudyn plant), the run's record is used, the same as a
    clean run's, with a warning that says so; killed before its record, the run failed and says how."""
    sc = scenario.load(RIGID)
    sc.stop_time = 5.0
    clean = engine.run_container(sc, progress=False)
    monkeypatch.setattr(engine, "_INJECT_CRASH", "after_record")
    kept = engine.run_container(sc, progress=False)
    assert all(np.array_equal(kept[name], clean[name]) for name in clean.columns)
    assert "died after the run's end" in capsys.readouterr().err
    monkeypatch.setattr(engine, "_INJECT_CRASH", "before_record")
    with pytest.raises(ScenarioError, match="killed by SIGABRT"):
        engine.run_container(sc, progress=False)
