"""Broken scenario files: each gives one clear line naming the file and the key."""

from __future__ import annotations

import re
import zipfile

import numpy as np
import pytest

from shovelsim.codegen import build
from shovelsim import cli
from shovelsim.sim import master
from shovelsim.studies import report_run
from shovelsim.sim import scenario
from shovelsim.sim.scenario import ScenarioError

TEXT = scenario.default_scenario().read_text()


def broken(tmp_path, text: str):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    (tmp_path / "cycles").mkdir(exist_ok=True)
    return path


@pytest.mark.parametrize("change, message", [
    (lambda s: s.replace('fmu = "ShovelDrives"', 'fmu = "NoSuchDrives"'), r"fmus\.drives\.fmu: no FMU 'NoSuchDrives'"),
    (lambda s: s.replace('"plant.operator_view -> operator.view"', '"plant.theta9 -> operator.swing_angle"'),
     r"wiring\.connections\[0\]: plant has no variable 'theta9'"),
    (lambda s: s.replace('"plant.operator_view -> operator.view"', '"plnt.theta1 -> operator.swing_angle"'),
     r"wiring\.connections\[0\]: unknown FMU 'plnt'"),
    (lambda s: s.replace('"operator.hoist_brake -> drives.hoist_brake"', '"operator.hoist_speed_ref -> drives.hoist_brake"'),
     r"type mismatch, operator\.hoist_speed_ref is Real but drives\.hoist_brake is Boolean"),
    (lambda s: s.replace('"plant.pin_forces -> loadpin.forces"', '"plant.theta1 -> loadpin.force_x", "plant.pin_force_y -> loadpin.force_y"'),
     r"unit mismatch, plant\.theta1 is \[rad\] but loadpin\.force_x is \[N\]"),
    (lambda s: s.replace('"plant.operator_view -> operator.view"', '"operator.swing_angle -> plant.theta1"'),
     r"operator\.swing_angle is a input, not an output"),
    (lambda s: s.replace("[fmus.drives]\nfmu = \"ShovelDrives\"\nstep = 0.001", "[fmus.drives]\nfmu = \"ShovelDrives\"\nstep = 0.0015"),
     r"fmus\.drives\.step 0\.0015 s is not an integer multiple of scenario\.base_step"),
    (lambda s: s.replace("stop_time = 110.0\n", ""), r"scenario\.stop_time is missing"),
    (lambda s: s.replace("stop_time = 110.0", 'stop_time = "long"'), r"scenario\.stop_time must be a int or float"),
    (lambda s: s.replace("[fmus.plant]\nfmu", "[fmus.plant]\nstepsize = 1\nfmu"), r"fmus\.plant\.stepsize: unknown key"),
    (lambda s: s.replace("[fmus.plant]\nfmu = \"ShovelPlantRigid\"\nstep = 0.001",
                         "[fmus.plant]\nfmu = \"ShovelPlantRigid\"\nstep = 0.001\nparameters = { mass = 3.0 }"),
     r"fmus\.plant\.parameters\.mass: plant has no variable 'mass'"),
    (lambda s: s.replace("[fmus.plant]\nfmu = \"ShovelPlantRigid\"\nstep = 0.001",
                         "[fmus.plant]\nfmu = \"ShovelPlantRigid\"\nstep = 0.001\nparameters = { gravity = \"high\" }"),
     r"fmus\.plant\.parameters\.gravity: 'high' is not a Real"),
    (lambda s: s.replace('"plant.operator_view -> operator.view",', '"plant.operator_view -> operator.view", "plant.theta1 -> operator.swing_angle",'),
     r"operator\.swing_angle is already connected"),
    (lambda s: s.replace("[scenario]", "[scenario\n"), r"not valid TOML"),
    (lambda s: s.replace('"plant.theta1", "plant.theta2"', '"plant.theta1", "plant.omega"'), r"record\.variables\[\d+\]: plant has no variable 'omega'"),
    # units on every variable: a torque into a speed input is refused
    (lambda s: s.replace('"drives.measured -> method_ii.drives",', '"drives.measured -> method_ii.drives", "drives.hoist_torque -> method_ii.hoist_speed",'),
     r"unit mismatch, drives\.hoist_torque is \[N\.m\] but method_ii\.hoist_speed is \[rad/s\]"),
    # inputs the FMU declares required: a start value is no excuse
    (lambda s: s.replace('"drives.torques -> plant.torques",', ""),
     r"fmus\.plant: input crowd_torque must be connected"),
    # connector groups: a group to a variable, groups whose members differ, a group nobody declared
    (lambda s: s.replace('"drives.torques -> plant.torques"', '"drives.torques -> plant.hoist_torque"'),
     r"drives\.torques is a connector group: connect it to a group"),
    (lambda s: s.replace('"drives.torques -> plant.torques"', '"drives.motors -> plant.motors"'),
     r"drives\.motors is a group of inputs, not of outputs"),
    (lambda s: s.replace('"processor.tension -> method_ii.loadpin"', '"processor.tension -> method_ii.operator"'),
     r"the groups' members differ: processor\.tension lacks hoist_brake, truck_change; method_ii\.operator lacks "
     r"loadpin_status, rope_tension, rope_tension_bias_sigma"),
    (lambda s: s.replace('"loadpin.bridges -> processor.bridges"', '"loadpin.bridgez -> processor.bridges"'),
     r"loadpin has no variable 'bridgez' nor connector group \(groups: forces, bridges\)"),
    # physical bounds declared in the interface, checked before the run
    (lambda s: s.replace('fmu = "ShovelPlantRigid"\nstep = 0.001', 'fmu = "ShovelPlantRigid"\nstep = 0.001\nparameters = { dipper_mass = -50000.0 }'),
     r"fmus\.plant\.parameters\.dipper_mass: -50000\.0 kg is below its minimum 1 kg"),
    (lambda s: s.replace('fmu = "ShovelPlantRigid"\nstep = 0.001', 'fmu = "ShovelPlantRigid"\nstep = 0.001\nparameters = { house_inertia = 0.0 }'),
     r"house_inertia: 0\.0 kg\.m2 is below its minimum"),
    (lambda s: s.replace("parameters = { method = 2 }", "parameters = { method = 2, tare_mode = 7 }"),
     r"fmus\.method_ii\.parameters\.tare_mode: 7 is above its maximum 2"),
    (lambda s: s.replace("parameters = { method = 2 }", "parameters = { method = nan }"), r"method: nan is not a Integer"),
    (lambda s: s.replace("stop_time = 110.0", "stop_time = inf"), r"scenario\.stop_time must be a positive finite number"),
    (lambda s: s.replace('name = "truck-loading"', 'name = "../../escape"'), r"scenario\.name: '\.\./\.\./escape' is not a folder name"),
    (lambda s: s.replace("truck_target = 363000.0", 'truck_target = "363 t"'), r"scenario\.truck_target must be a int or float"),
    (lambda s: s[:s.index("connections = [")] + "connections = 5\n" + s[s.index("[record]"):], r"wiring\.connections must be a list"),
    (lambda s: s.replace("parameters = { method = 2 }", 'parameters = "method=2"'), r"fmus\.method_ii\.parameters must be a dict"),
    (lambda s: s[:s.index("[fmus.operator]")] + "[fmus]\n" + s[s.index("[wiring]"):], r"fmus: no FMU declared"),
])
def test_broken_scenarios_give_one_clear_line(tmp_path, change, message):
    path = broken(tmp_path, change(TEXT))
    assert path.read_text() != TEXT
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    assert re.search(message, text), text


def test_failing_fmu_is_reported_with_its_log(tmp_path):
    text = TEXT.replace('parameters = { filter_position = 2, rope_angle_source = 2 }',
                        'parameters = { filter_position = 2, calibration_file = "/nonexistent.csv" }')
    assert text != TEXT
    sc = scenario.load(broken(tmp_path, text))
    with pytest.raises(ScenarioError, match=r"fmus\.processor: .*initialization failed.*/nonexistent\.csv cannot be opened"):
        master.run(sc, progress=False)


def test_input_without_start_value_left_unconnected(tmp_path):
    fmu = tmp_path / "NoStart.fmu"
    with zipfile.ZipFile(build.fmu_path("LoadPinSensor", 2)) as src, zipfile.ZipFile(fmu, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'<Real unit="N" displayUnit="kN" start="0.0"/>', b'<Real unit="N" displayUnit="kN"/>', 1)
                data = re.sub(rb"<VendorAnnotations>.*?</VendorAnnotations>", b"", data)  # another tool's FMU: no groups
            dst.writestr(item, data)
    text = TEXT.replace('fmu = "LoadPinSensor"', f'fmu = "{fmu}"').replace(
        '"plant.pin_forces -> loadpin.forces",', '"plant.pin_force_y -> loadpin.force_y",').replace(
        '"loadpin.bridges -> processor.bridges"', '"loadpin.Vm_x -> processor.Vm_x", "loadpin.Vm_y -> processor.Vm_y"')
    with pytest.raises(ScenarioError, match=r"fmus\.loadpin: input force_x is neither connected nor given a start value"):
        scenario.load(broken(tmp_path, text))


@pytest.mark.parametrize("content, message", [
    (b"\x7fELF\x02\x01\x01\x00\xd0\xff", r"not a text file"),
    (None, r"is a folder, not a scenario file"),
])
def test_a_binary_file_or_a_folder_as_the_scenario_is_one_line(tmp_path, content, message):
    path = tmp_path / "s.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(ScenarioError, match=message) as err:
        scenario.load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize("item, message", [
    ("method_ii.method=3.7", r"--set method_ii\.method: 3\.7 is not a Integer"),
    ("loadpin.noise_rms=true", r"--set loadpin\.noise_rms: True is not a Real"),
    ("plant.dipper_mass=-1.0", r"--set plant\.dipper_mass: -1\.0 kg is below its minimum"),
    ("plant.theta1=0.3", r"--set plant\.theta1: is a output"),
])
def test_set_gets_the_same_checks_as_the_file_and_the_run_never_starts(tmp_path, capsys, item, message):
    out = tmp_path / "out"
    assert cli.main(["run", str(scenario.default_scenario()), "--out", str(out), "--set", item]) == 1
    err = capsys.readouterr().err.strip()
    assert re.search(message, err) and "\n" not in err, err
    assert not out.exists()


def short(tmp_path, text=TEXT, stop_time=1.0):
    return broken(tmp_path, text.replace("stop_time = 110.0", f"stop_time = {stop_time}"))


def test_a_record_the_report_needs_is_refused_before_the_run(tmp_path, capsys):
    path = short(tmp_path, TEXT.replace('"plant.rope_tension", ', "").replace('"method_ii.pass_flags", ', ""))
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "record.variables: the run report reads plant.rope_tension, method_ii.pass_flags; add them to [record]" in err
    assert not out.exists()


def test_a_record_without_the_optional_plots_columns_runs_and_skips_that_plot(tmp_path):
    path = short(tmp_path, TEXT.replace('"processor.rope_angle_filtered", ', ""))
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 0
    assert (out / "summary.json").exists() and (out / "motions.png").exists()
    assert not (out / "rope_tension.png").exists()  # it plots the rope angle the scenario no longer records


def test_out_dir_is_checked_first_and_a_rerun_replaces_it_whole(tmp_path, capsys):
    path = short(tmp_path)
    afile = tmp_path / "a-file"
    afile.write_text("keep me")
    assert cli.main(["run", str(path), "--out", str(afile)]) == 1
    assert "--out " + str(afile) + ": exists and is not a folder" in capsys.readouterr().err
    assert afile.read_text() == "keep me"
    assert cli.main(["run", str(path), "--out", str(afile / "below")]) == 1  # its parent cannot be a folder
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 0
    (out / "stale.png").write_text("from an older run")
    first = (out / "results.csv").read_text()
    assert cli.main(["run", str(path), "--out", str(out)]) == 0
    assert not (out / "stale.png").exists() and (out / "results.csv").read_text() == first
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging folder left behind
    path.write_text(path.read_text().replace("parameters = { filter_position = 2, rope_angle_source = 2 }",
                                             'parameters = { filter_position = 2, calibration_file = "/nonexistent.csv" }'))
    assert cli.main(["run", str(path), "--out", str(out)]) == 1  # fails in the FMU's initialization
    assert (out / "results.csv").read_text() == first  # the older run's folder is untouched
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_no_plots_writes_the_results_alone_and_the_plots_match_their_serial_drawing(tmp_path):
    """--no-plots: results.csv and summary.json, no PNG; with plots (drawn by worker processes) the same files as
    report_run.plot draws in this process, and the same results."""
    from shovelsim.sim import engine
    from shovelsim.studies import report_run
    path = short(tmp_path)
    assert cli.main(["-q", "run", str(path), "--out", str(tmp_path / "bare"), "--no-plots"]) == 0
    assert sorted(p.name for p in (tmp_path / "bare").iterdir()) == [".shovelsim.json", "results.csv", "summary.json"]
    assert cli.main(["-q", "run", str(path), "--out", str(tmp_path / "full")]) == 0
    serial = tmp_path / "serial"
    serial.mkdir()
    drawn = report_run.plot(engine.run(scenario.load(path), progress=False), serial)
    assert sorted(p.name for p in drawn) == sorted(p.name for p in (tmp_path / "full").glob("*.png"))
    assert (tmp_path / "bare" / "results.csv").read_text() == (tmp_path / "full" / "results.csv").read_text()


def test_values_that_look_like_tonnes_are_warned_about(tmp_path):
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,98,6.0,150000,90,0,2.5,1\n")
    text = TEXT.replace("truck_target = 363000.0", "truck_target = 363.0").replace(
        'fmu = "Operator"\nstep = 0.01', f'fmu = "Operator"\nstep = 0.01\nparameters = {{ cycle_file = "{cycle}" }}')
    lines = report_run.plausibility_warnings(scenario.load(broken(tmp_path, text)))
    assert any("scenario.truck_target = 363.0 kg" in line for line in lines), lines
    assert any("pass 1: payload_kg = 98: looks like tonnes" in line for line in lines), lines
    assert report_run.plausibility_warnings(scenario.load(scenario.default_scenario())) == []


def test_a_connector_group_wires_exactly_its_members_written_out_by_hand(tmp_path):
    by_hand = ", ".join(f'"drives.{out} -> method_ii.{inp}"' for out, inp in (
        ("swing_resolver", "swing_resolver"), ("swing_speed_measured", "swing_speed"),
        ("swing_current_measured", "swing_current"), ("swing_field_measured", "swing_field"),
        ("crowd_resolver", "crowd_resolver"), ("crowd_speed_measured", "crowd_speed"),
        ("crowd_current_measured", "crowd_current"), ("crowd_field_measured", "crowd_field"),
        ("hoist_resolver", "hoist_resolver"), ("hoist_speed_measured", "hoist_speed"),
        ("hoist_current_measured", "hoist_current"), ("hoist_field_measured", "hoist_field")))
    text = TEXT.replace('"drives.measured -> method_ii.drives"', by_hand)
    assert text != TEXT
    key = lambda c: (c.source, c.output, c.target, c.input, c.kind)
    grouped = {key(c) for c in scenario.load(scenario.default_scenario()).connections}
    written = {key(c) for c in scenario.load(broken(tmp_path, text)).connections}
    assert grouped == written and len(grouped) == 85


def test_quiet_verbose_and_a_log_file(tmp_path, capsys):
    """-q: nothing on stdout, the files written; --log-file: what the command printed, without the progress bars'
    redraws (with -q the file alone has it); -v: every FMU's messages on stderr (the processor's calibration-table
    event, at info level, which a plain run does not show), into the log file too; a log file that cannot be opened
    is one error line before any work."""
    path = short(tmp_path, stop_time=2.0)
    assert cli.main(["-q", "run", str(path), "--out", str(tmp_path / "q")]) == 0
    quiet = capsys.readouterr()
    assert quiet.out == "" and (tmp_path / "q" / "summary.json").exists()
    log = tmp_path / "run.log"
    assert cli.main(["-q", "-v", "--log-file", str(log), "run", str(path), "--out", str(tmp_path / "v"),
                     "--engine", "master"]) == 0
    both = capsys.readouterr()
    assert both.out == "" and "processor: [OK] calibration table" in both.err
    text = log.read_text()
    assert "engine: master" in text and "processor: [OK] calibration table" in text and "\r" not in text
    assert cli.main(["run", str(path), "--out", str(tmp_path / "p"), "--engine", "master"]) == 0
    assert "calibration table" not in capsys.readouterr().err
    assert cli.main(["--log-file", str(tmp_path / "no" / "such.log"), "run", str(path),
                     "--out", str(tmp_path / "n")]) == 1
    err = capsys.readouterr().err.strip()
    assert "--log-file" in err and "\n" not in err and not (tmp_path / "n").exists()


def test_results_csv_reads_back_to_the_same_doubles(tmp_path):
    """write_csv: every value the shortest text of the same double (numpy reads it back equal), NaN and infinities
    included; the time to 0.1 ms."""
    from types import SimpleNamespace
    from shovelsim.studies.report_run import write_csv
    rng = np.random.default_rng(2)
    values = np.concatenate([rng.normal(size=500) * 10.0 ** rng.integers(-12, 12, 500),
                             [0.0, 5e-324, 1.7976931348623157e308, np.nan, np.inf, -np.inf, 0.1 + 0.2]])
    record = SimpleNamespace(time=np.arange(len(values)) * 0.01, columns={"a.x": values, "b.y": -values})
    path = write_csv(record, tmp_path / "results.csv")
    assert path.read_text().splitlines()[0] == "time,a.x,b.y"
    back = np.genfromtxt(path, delimiter=",", skip_header=1)
    assert np.array_equal(back[:, 1], values, equal_nan=True) and np.array_equal(back[:, 2], -values, equal_nan=True)
    assert np.array_equal(back[:, 0], np.round(record.time, 4))
