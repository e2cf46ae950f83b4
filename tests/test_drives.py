"""ShovelDrives: the hoist torque table, current limits, brake, torque control; and every FMU's
defaults against the machine file."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from fmpy import read_model_description

from shovelsim.codegen import build
from shovelsim.codegen import drive_tables
from shovelsim import machine

from conftest import fmu


def test_hoist_table_has_not_drifted_and_interpolates_the_motor_model():
    assert drive_tables.TABLE_HEADER.read_text() == drive_tables.generate()
    armature, field, torque = drive_tables.table()
    for j, f in enumerate(field):
        for i, ia in enumerate(armature):
            assert torque[j, i] == pytest.approx(drive_tables.hoist_torque_model(ia, f), rel=1e-12)
    # SPEC: about 15 kN m per motor at 2 MN line pull (Fh = 2 * 66.19 * Th)
    th = drive_tables.hoist_torque_model(2000.0, machine.load()["hoist.field_current"])
    assert 2 * 66.19 * th == pytest.approx(1.9e6, rel=0.05)


def test_every_fmu_default_equals_the_machine_file():
    defaults = machine.fmu_defaults()
    checked = 0
    for name in build.C_FMUS:
        declared = tomllib.loads((build.SOURCES / name / "interface.toml").read_text())
        md = {v.name: v for v in read_model_description(str(build.fmu_path(name, 2))).modelVariables}
        for item in declared.get("variable", []):
            start = item.get("start")
            if isinstance(start, dict):
                assert float(md[item["name"]].start) == pytest.approx(float(defaults[start["machine"]]), rel=1e-15)
                checked += 1
    assert checked > 60


def run_stalled(drives, seconds, **inputs):
    drives.set(**inputs)
    for _ in range(int(round(seconds / 1e-3))):
        drives.step(1e-3)


def test_stalled_hoist_runs_into_its_current_limit_and_torque_follows_the_table():
    with fmu("ShovelDrives", current_noise=0.0) as d:
        run_stalled(d, 1.0, hoist_brake=False, hoist_speed_ref=50.0, hoist_motor_speed=0.0)
        current = d.get("hoist_current")
        assert current == pytest.approx(2560.0, rel=1e-3)  # report: +-2560 A
        assert d.get("hoist_torque") == pytest.approx(2 * drive_tables.interpolate(current, 45.0), rel=1e-9)
        run_stalled(d, 0.5, hoist_brake=True)
        assert abs(d.get("hoist_current")) < 1.0 and abs(d.get("hoist_torque")) < 20.0


def test_swing_torque_control_reaches_its_reference():
    with fmu("ShovelDrives") as d:
        run_stalled(d, 0.5, swing_torque_ref=30000.0, swing_motor_speed=0.0)
        assert d.get("swing_torque") == pytest.approx(30000.0, rel=1e-3)
        run_stalled(d, 0.5, swing_torque_ref=1e7)
        assert d.get("swing_current") == pytest.approx(2250.0, rel=1e-3)  # report: +-2250 A


def test_crowd_speed_loop_and_measured_signals():
    with fmu("ShovelDrives", seed=3) as d:
        run_stalled(d, 0.2, crowd_speed_ref=-40.0, crowd_motor_speed=0.0, crowd_motor_angle=2 * math.pi * 10.25)
        assert d.get("crowd_current") == pytest.approx(-1500.0, rel=1e-3)  # report: +-1500 A
        assert d.get("crowd_resolver") == 10 * 4096 + 1024  # quantised: 10.25 revolutions
        samples = []
        for _ in range(400):
            d.step(1e-3)
            samples.append(d.get("crowd_current_measured") - d.get("crowd_current"))
        assert np.std(samples) == pytest.approx(5.0, rel=0.15)  # current noise 5 A rms
