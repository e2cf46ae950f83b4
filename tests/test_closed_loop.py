"""The truck-loading scenario end to end: phases in order, swings on target, load-pin rope tension
against the plant's, the hoist brake in the swing, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from shovelsim.sim import master
from shovelsim.studies import report_run
from shovelsim.sim import scenario

SCENARIO = scenario.default_scenario()


@pytest.fixture(scope="module")
def noise_off():
    sc = scenario.load(SCENARIO, {"loadpin.noise_rms": 0.0})
    return master.run(sc, progress=False)


def test_phases_come_in_order(noise_off):
    phase = noise_off["operator.phase"].astype(int)
    changes = [int(p) for k, p in enumerate(phase) if k == 0 or p != phase[k - 1]]
    assert changes == [0, 1] + [2, 3, 4, 1] * 3 + [2, 3, 4, 5]


def test_swings_stop_within_two_degrees_of_target(noise_off):
    t, phase = noise_off.time, noise_off["operator.phase"]
    for value in (2, 4):
        for start, end in report_run._windows(t, phase == value):
            error = np.degrees(noise_off["plant.theta1"][end - 1] - noise_off["operator.swing_target"][end - 1])
            assert abs(error) < 2.0


def test_loaded_swings_take_six_to_nine_seconds(noise_off):
    for row in report_run.passes(noise_off):
        assert 6.0 < row["swing_end_s"] - row["swing_start_s"] < 8.5  # SPEC: 6-8 s for 90 deg


def test_load_pin_tension_within_one_percent_with_noise_off(noise_off):
    rows = report_run.passes(noise_off)
    assert len(rows) == 4
    for row in rows:
        assert abs(row["rope_tension_error_percent"]) < 1.0
    # the swing carries the pass's payload
    assert [r["payload_true"] for r in rows] == [98000.0, 92000.0, 101000.0, 72000.0]


def test_brake_in_the_swing_zeroes_the_hoist_current_while_the_rope_carries_the_load(noise_off):
    rows = {r["pass"]: r for r in report_run.passes(noise_off)}
    assert rows[2]["hoist_brake_in_swing"] and rows[4]["hoist_brake_in_swing"]
    assert not rows[1]["hoist_brake_in_swing"]
    t, phase, number = noise_off.time, noise_off["operator.phase"], noise_off["operator.pass_number"]
    for k in (2, 4):
        sel = (phase == 2) & (number == k)
        held = t[sel][0] + 1.0  # the armature current has decayed by a second into the swing
        late = sel & (t > held)
        assert np.max(np.abs(noise_off["drives.hoist_current"][late])) < 5.0  # A, against ~1800 A without brake
        assert np.min(noise_off["plant.rope_tension"][late]) > 1.0e6
    assert rows[1]["hoist_current_in_swing_A"] > 1000.0


def test_two_runs_are_bit_identical():
    sc = scenario.load(SCENARIO)
    sc.stop_time = 12.0
    a, b = master.run(sc, progress=False), master.run(sc, progress=False)
    for name in a.columns:
        assert np.array_equal(a[name], b[name]), name
    assert np.ptp(a["processor.rope_tension"]) > 0  # noise on: something to compare


@pytest.fixture(scope="module")
def default_noise():
    return master.run(scenario.load(SCENARIO), progress=False)


def test_method_ii_is_within_one_percent_per_pass_with_default_noise_and_friction(default_noise):
    rows = report_run.passes(default_noise)
    for row in rows:
        estimate = row["estimates"]["method_ii"]
        assert estimate["detected"] and abs(estimate["error_percent"]) < 1.0, (row["pass"], estimate)
    truck = report_run.summary(default_noise)["truck"]["estimates"]["method_ii"]
    assert abs(truck["error_percent"]) < 0.5


def test_motor_current_with_the_brake_set_is_flagged_and_its_error_reported(default_noise):
    rows = {r["pass"]: r for r in report_run.passes(default_noise)}
    for k in (2, 4):  # brake set in the loaded swing
        estimate = rows[k]["estimates"]["motor_current"]
        assert estimate["flagged"] and estimate["flags"] & 2  # hoist brake set with the drive torque as input
        assert "hoist brake set with the drive torque as input" in estimate["flag_reasons"]
        assert abs(estimate["error_percent"]) > 5.0  # reported, not hidden: it is far off
    for k in (1, 3):
        estimate = rows[k]["estimates"]["motor_current"]
        assert not estimate["flagged"] and abs(estimate["error_percent"]) < 2.0
