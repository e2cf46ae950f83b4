"""Broken scenario files: each gives one clear line naming the file and the key."""

from __future__ import annotations

import re
import shutil
import zipfile

import pytest

from shovelsim import build, master, scenario
from shovelsim.scenario import ScenarioError

TEXT = scenario.default_scenario().read_text()


def broken(tmp_path, text: str):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    (tmp_path / "cycles").mkdir(exist_ok=True)
    return path


@pytest.mark.parametrize("change, message", [
    (lambda s: s.replace('fmu = "ShovelDrives"', 'fmu = "NoSuchDrives"'), r"fmus\.drives\.fmu: no FMU 'NoSuchDrives'"),
    (lambda s: s.replace('"plant.theta1 -> operator.swing_angle"', '"plant.theta9 -> operator.swing_angle"'),
     r"wiring\.connections\[0\]: plant has no variable 'theta9'"),
    (lambda s: s.replace('"plant.theta1 -> operator.swing_angle"', '"plnt.theta1 -> operator.swing_angle"'),
     r"wiring\.connections\[0\]: unknown FMU 'plnt'"),
    (lambda s: s.replace('"operator.hoist_brake -> plant.hoist_brake"', '"operator.hoist_speed_ref -> plant.hoist_brake"'),
     r"type mismatch, operator\.hoist_speed_ref is Real but plant\.hoist_brake is Boolean"),
    (lambda s: s.replace('"plant.pin_force_x -> loadpin.force_x"', '"plant.theta1 -> loadpin.force_x"'),
     r"unit mismatch, plant\.theta1 is \[rad\] but loadpin\.force_x is \[N\]"),
    (lambda s: s.replace('"plant.theta1 -> operator.swing_angle"', '"operator.swing_angle -> plant.theta1"'),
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
    (lambda s: s.replace('"plant.theta1 -> operator.swing_angle",', '"plant.theta1 -> operator.swing_angle", "plant.theta1 -> operator.swing_angle",'),
     r"operator\.swing_angle is already connected"),
    (lambda s: s.replace("[scenario]", "[scenario\n"), r"not valid TOML"),
    (lambda s: s.replace('"plant.theta1", "plant.theta2"', '"plant.theta1", "plant.omega"'), r"record\.variables\[\d+\]: plant has no variable 'omega'"),
])
def test_broken_scenarios_give_one_clear_line(tmp_path, change, message):
    path = broken(tmp_path, change(TEXT))
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    assert re.search(message, text), text


def test_failing_fmu_is_reported_with_its_log(tmp_path):
    text = TEXT.replace('parameters = { filter_position = 2 }',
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
            dst.writestr(item, data)
    text = TEXT.replace('fmu = "LoadPinSensor"', f'fmu = "{fmu}"').replace('"plant.pin_force_x -> loadpin.force_x",', "")
    with pytest.raises(ScenarioError, match=r"fmus\.loadpin: input force_x is neither connected nor given a start value"):
        scenario.load(broken(tmp_path, text))
