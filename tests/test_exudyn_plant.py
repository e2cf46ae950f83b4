"""The Exudyn multibody plant: held configurations against the rigid model,
rope stretch against F L / EA, the brake."""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("exudyn")

from shovelsim.plants.exudyn_parameters import exudyn_parameters
from shovelsim.machine import shovel_model_generated as model
from shovelsim.plants.exudyn_plant import ExudynShovel


@pytest.mark.parametrize("theta2,d3,payload", [(0.0, 8.77462120245875, 100000.0), (0.2, 10.0, 50000.0),
                                               (-0.15, 7.0, 20000.0)])
def test_held_configurations_match_the_rigid_model(theta2, d3, payload):
    p = exudyn_parameters({"payload_start": payload, "theta2_start": theta2, "d3_start": d3})
    q = (0.0, theta2, d3)
    gravity = model.bias(p, q, (0, 0, 0), payload)
    rope = model.rope(p, q, (0, 0, 0))
    tension = -gravity[1] / rope[2]
    crowd_force = gravity[2] + tension * rope[3]  # the crowd holds the handle where gravity pulls it along
    plant = ExudynShovel(p)
    plant.set_inputs(payload_mass=payload, crowd_torque=crowd_force / p["crowd_ratio"])
    plant.step(0.5)
    out = plant.outputs()
    assert out["brake_holding"] and abs(out["hoist_motor_speed"]) < 1e-6
    assert out["rope_tension"] == pytest.approx(tension, rel=5e-3)
    assert out["pin_force_x"] == pytest.approx(tension * rope[6], rel=5e-3)  # sheave weight tared out
    assert out["pin_force_y"] == pytest.approx(tension * rope[7], rel=5e-3)
    assert (out["theta2"], out["d3"]) == pytest.approx((theta2, d3), abs=1e-4)


def test_the_fmus_dipper_mass_reaches_the_multibody_model():
    """The FMU's dipper_mass parameter (the field envelope spans it +-3 %): the held rope tension is the rigid
    model's with that dipper, 1.5 % and more above the nominal dipper's."""
    from conftest import fmu
    theta2, d3 = 0.0, 8.77462120245875
    p = exudyn_parameters()
    q = (0.0, theta2, d3)
    heavier = {**p, "dipper_mass": 1.03 * p["dipper_mass"]}
    rope = model.rope(p, q, (0, 0, 0))
    tension = {k: -model.bias(pp, q, (0, 0, 0), 0.0)[1] / rope[2] for k, pp in (("nominal", p), ("heavier", heavier))}
    crowd_force = model.bias(heavier, q, (0, 0, 0), 0.0)[2] + tension["heavier"] * rope[3]
    with fmu("ShovelPlantExudyn", dipper_mass=heavier["dipper_mass"], theta2_start=theta2, d3_start=d3) as plant:
        plant.set(payload_mass=0.0, hoist_brake=True, crowd_torque=crowd_force / p["crowd_ratio"])
        for _ in range(50):
            plant.step(0.01)
        held = plant.get("rope_tension")
    assert held == pytest.approx(tension["heavier"], rel=5e-3)
    assert held > 1.015 * tension["nominal"]


@pytest.mark.parametrize("parameter, value, message", [
    ("rope_stiffness", -5e8, "rope_stiffness = -500000000.0 N is below its minimum 1.0 N"),
    ("rope_damping_ratio", float("nan"), "rope_damping_ratio = nan 1 is not a finite number"),
    ("dipper_mass", 0.0, "dipper_mass = 0.0 kg is below its minimum")])
def test_a_non_physical_parameter_fails_initialisation_with_its_reason_at_error_level(parameter, value, message):
    # With logging on (a pythonfmu FMU logs nothing with it off), in a child process: a Python FMU that failed
    # inside the test process leaves objects that crash its garbage collection later.
    import subprocess
    import sys
    code = ("import sys\nfrom shovelsim.codegen import build\nfrom shovelsim.sim.fmu import Fmu, FmuError\n"
            f"try:\n    Fmu(build.fmu_path('ShovelPlantExudyn', 2), parameters={{{parameter!r}: float({str(value)!r})}},"
            " logging=True)\n"
            "except FmuError as err:\n    print(err)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120).stdout
    assert re.search(r"\[ERROR\] fmi2ExitInitializationMode: " + re.escape(message), out), out


def test_rope_stretch_under_a_static_load_is_f_l_over_ea():
    p = exudyn_parameters({"payload_start": 60000.0, "rope_damping_ratio": 0.7})
    plant = ExudynShovel(p)
    plant.step(1.5)
    before = plant.outputs()
    plant.set_inputs(payload_mass=110000.0)
    plant.step(3.0)
    after = plant.outputs()
    import exudyn as exu
    length = plant.mbs.GetObjectOutput(plant.rope, exu.OutputVariableType.Distance)
    q1 = np.array([0.0, before["theta2"], before["d3"]])
    q2 = np.array([0.0, after["theta2"], after["d3"]])
    grad = np.array(model.rope(p, q1, (0, 0, 0))[1:4])
    stretch = grad @ (q2 - q1)  # the bail pin drops by the extra stretch, the drum held by the brake
    expected = (after["rope_tension"] - before["rope_tension"]) * length / p["rope_stiffness"]
    assert expected > 0.02
    assert stretch == pytest.approx(expected, rel=0.01)


def test_pin_force_is_in_the_boom_plane_frame_after_a_swing():
    """The sheave-joint reaction turns with the house: after a swing the held dipper loads the pin as before."""
    p = exudyn_parameters({"payload_start": 80000.0, "theta1_start": 1.2})
    plant = ExudynShovel(p)
    plant.step(0.3)
    out = plant.outputs()
    rope = model.rope(p, (0.0, p["theta2_start"], p["d3_start"]), (0, 0, 0))
    assert out["theta1"] == pytest.approx(1.2, abs=1e-9)
    assert out["pin_force_x"] == pytest.approx(out["rope_tension"] * rope[6], rel=1e-3)
    assert out["pin_force_y"] == pytest.approx(out["rope_tension"] * rope[7], rel=1e-3)


FRICTION_OFF = {f"{a}_{k}": 0.0 for a in ("swing", "crowd", "hoist") for k in ("coulomb", "viscous")}


def side_by_side(payload, inputs, seconds, names):
    """A stiff-rope, friction-free Exudyn plant and the rigid plant FMU with the same inputs (the hoist torque
    given as a multiple of the rigid plant's static tension, key "hoist_tension_factor"), stepped 0.1 s at a
    time; returns the rigid plant's last values and each name's largest difference (rope_tension relative)."""
    from shovelsim.codegen import build
    from shovelsim.sim.fmu import Fmu
    p = exudyn_parameters({"payload_start": payload, "rope_stiffness": 5e11, **FRICTION_OFF})
    plant = ExudynShovel(p)
    plant.set_inputs(payload_mass=payload)
    with Fmu(build.fmu_path("ShovelPlantRigid", 2), parameters={"payload_mass": payload, **FRICTION_OFF}) as rigid:
        inputs = dict(inputs)
        inputs["hoist_torque"] = inputs.pop("hoist_tension_factor") * rigid.get("rope_tension") / p["hoist_ratio"]
        plant.set_inputs(hoist_brake=False, **inputs)
        rigid.set(hoist_brake=False, **inputs)
        worst = np.zeros(len(names))
        for _ in range(int(round(seconds / 0.1))):
            plant.step(0.1)
            for _ in range(100):
                rigid.step(1e-3)
            out, ref = plant.outputs(), np.atleast_1d(rigid.get(*names))
            diff = [out[n] / r - 1 if n == "rope_tension" else out[n] - r for n, r in zip(names, ref)]
            worst = np.maximum(worst, np.abs(diff))
    return p, ref, worst


def test_stiff_rope_without_friction_follows_the_rigid_plant():
    _, ref, worst = side_by_side(90000.0, dict(hoist_tension_factor=1.1, swing_torque=40000.0, crowd_torque=500.0), 3.0,
                                 ("theta1", "theta2", "d3", "rope_tension"))
    assert ref[0] > 0.4 and ref[1] > 0.1  # 3 s of hoisting while swinging
    # the rigid model neglects the bodies' own inertia about the vertical (about 0.6 % of the swing inertia)
    assert worst[0] < 0.005 and worst[1] < 2e-4 and worst[2] < 0.01 and worst[3] < 0.01, worst


def test_digging_the_two_plants_follow_one_law():
    """The dig resistance (the rigid plant's law, numerics.dig_speed) against the crowd and the handle's
    rotation in both plants: crowding out and hoisting with 300 kN at the bail pin, frictions off, a stiff
    rope; the Exudyn plant follows the rigid one. Without the handle's share the handle would rise faster."""
    p, ref, worst = side_by_side(40000.0, dict(hoist_tension_factor=1.3, crowd_torque=6000.0, dig_resistance=3.0e5),
                                 2.0, ("theta2", "d3"))
    moved = ref[0] - p["theta2_start"], ref[1] - p["d3_start"]
    assert moved[0] > 0.02 and moved[1] > 0.05  # the handle rose and crowded out against the bank
    assert worst[0] < 0.02 * moved[0] and worst[1] < 0.02 * moved[1], (worst, moved)


def test_brake_set_while_hoisting_stops_and_holds_the_drum():
    p = exudyn_parameters({"payload_start": 80000.0})
    plant = ExudynShovel(p)
    tension = plant.outputs()["rope_tension"]
    plant.set_inputs(hoist_brake=False, hoist_torque=1.3 * tension / p["hoist_ratio"])
    plant.step(1.0)
    assert plant.outputs()["hoist_motor_speed"] > 5.0
    plant.set_inputs(hoist_brake=True, hoist_torque=0.0)
    plant.step(1.5)
    out = plant.outputs()
    assert out["brake_holding"] and abs(out["hoist_motor_speed"]) < 1e-6
    assert out["rope_tension"] > 0.5e6  # the rope carries the load on the brake


def test_a_rope_paid_out_faster_than_the_dipper_falls_goes_slack_and_never_pushes():
    """As the rigid plant's test: 5 g worth of lowering torque; Exudyn's rope carries at most its 0.1 N
    regularisation in compression, so the rope goes slack and the drum spins up freely (J w' = T)."""
    p = exudyn_parameters({"payload_start": 50000.0})
    plant = ExudynShovel(p)
    lowering = -5 * 9.81 * p["hoist_inertia"] * p["hoist_ratio"]
    plant.set_inputs(payload_mass=50000.0, hoist_brake=False, hoist_torque=lowering)
    tensions = []
    for _ in range(20):
        plant.step(0.01)
        tensions.append(plant.outputs()["rope_tension"])
    out = plant.outputs()
    assert out["rope_slack"] and min(tensions) >= -0.1
    assert out["hoist_motor_speed"] == pytest.approx(lowering / p["hoist_inertia"] * 0.2, rel=0.02)


def test_the_fmu_validates_and_keeps_the_rigid_plants_interface():
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    from shovelsim.codegen import build
    path = build.fmu_path("ShovelPlantExudyn", 2)
    assert validate_fmu(str(path)) == []
    exudyn = {v.name: v for v in read_model_description(str(path)).modelVariables}
    rigid = {v.name: v for v in read_model_description(str(build.fmu_path("ShovelPlantRigid", 2))).modelVariables}
    for name, var in rigid.items():
        if var.causality in ("input", "output"):
            assert exudyn[name].causality == var.causality and exudyn[name].type == var.type, name
            assert (exudyn[name].unit or None) == (var.unit or None), name
    md = read_model_description(str(path))
    assert not md.coSimulation.canGetAndSetFMUstate  # declared unsupported
    rigid_md = read_model_description(str(build.fmu_path("ShovelPlantRigid", 2)))
    assert (md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == (
        rigid_md.defaultExperiment.stopTime, rigid_md.defaultExperiment.stepSize)  # the rigid plant's


def test_scenarios_differ_only_in_the_plant():
    from shovelsim.sim.scenario import default_scenario, read_document
    rigid = read_document(default_scenario())
    exudyn = read_document(default_scenario().parent / "truck-loading-exudyn.toml")
    assert exudyn["fmus"]["plant"]["fmu"] == "ShovelPlantExudyn"
    for doc in (rigid, exudyn):
        del doc["fmus"]["plant"]["fmu"], doc["scenario"]["name"], doc["scenario"]["description"]
    assert rigid == exudyn


def test_closed_loop_brake_in_the_swing_on_the_exudyn_plant(tmp_path):
    """One braked pass: the hoist armature current is zero while the elastic rope carries the load."""
    from shovelsim.sim import master
    from shovelsim.sim import scenario
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,90000,6.0,150000,90,1,2.5,1\n")
    sc = scenario.load(scenario.default_scenario().parent / "truck-loading-exudyn.toml",
                       {"operator.cycle_file": str(cycle)})
    sc.stop_time = 17.0
    result = master.run(sc, progress=False)
    t, phase = result.time, result["operator.phase"]
    swing = (phase == 2) & (t > t[np.flatnonzero(phase == 2)[0]] + 1.0)
    assert swing.sum() > 300
    assert np.max(np.abs(result["drives.hoist_current"][swing])) < 5.0
    assert np.min(result["plant.rope_tension"][swing]) > 1.0e6
    # the rope bounces: the tension varies in the swing more than on the rigid plant's
    assert np.ptp(result["plant.rope_tension"][swing]) > 0.01 * result["plant.rope_tension"][swing].mean()
