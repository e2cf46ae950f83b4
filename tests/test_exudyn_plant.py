"""The Exudyn multibody plant: held configurations against the rigid model,
rope stretch against F L / EA, the brake."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("exudyn")

from shovelsim.plants.exudyn_parameters import exudyn_parameters
from shovelsim.machine import shovel_model_generated as model
from shovelsim.plants.exudyn_plant import NEWTON_MATRIX_STEPS, WINCH, ExudynShovel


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


@pytest.mark.parametrize("payload", [1.0, 20000.0, 150000.0])
def test_a_payload_change_gives_the_handle_link_exudyns_composition_of_its_parts(payload):
    """A payload change sets the handle link's mass, centre and inertia in closed form (the parallel axes);
    the oracle is Exudyn's RigidBodyInertia composing the handle with the dipper and a point-mass payload at
    its centre, read back from the tree's parameters."""
    import exudyn.utilities as u
    p = exudyn_parameters({"payload_start": 60000.0})
    plant = ExudynShovel(p)
    plant._set_payload(payload)
    parts = [u.RigidBodyInertia(mass=p["handle_mass"], inertiaTensor=np.diag([1e3, p["handle_inertia"], p["handle_inertia"]]))
             .Translated([-p["handle_length"] / 2, 0.0, 0.0]),
             u.RigidBodyInertia(mass=p["dipper_mass"], inertiaTensor=np.diag([p["dipper_inertia"]] * 3))
             .Translated([p["dipper_com_along"], 0.0, p["dipper_com_normal"]]),
             u.RigidBodyInertia(mass=payload, inertiaTensor=np.eye(3))
             .Translated([p["payload_com_along"], 0.0, p["payload_com_normal"]])]
    link = parts[0] + parts[1] + parts[2]
    get = lambda name: plant.mbs.GetObjectParameter(plant.tree, name)[ExudynShovel.HANDLE]
    assert get("linkMasses") == pytest.approx(link.Mass(), rel=1e-14)
    assert np.allclose(get("linkCOMs"), link.COM(), rtol=0, atol=1e-12)
    assert np.allclose(get("linkInertiasCOM"), link.InertiaCOM(), rtol=0, atol=1e-12 * np.abs(link.InertiaCOM()).max())
    assert plant.matrix is None  # the Newton matrix is rebuilt for the new mass


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("parameter, value, message", [
    ("rope_stiffness", -5e8, "rope_stiffness = -500000000.0 N is below its minimum 1.0 N"),
    ("rope_damping_ratio", float("nan"), "rope_damping_ratio = nan 1 is not a finite number"),
    ("dipper_mass", 0.0, "dipper_mass = 0.0 kg is below its minimum")])
def test_a_non_physical_parameter_fails_initialisation_with_its_reason_at_error_level(parameter, value, message,
                                                                                     fmi_version):
    # With logging on (a pythonfmu FMU logs nothing with it off), in a child process: a Python FMU that failed
    # inside the test process leaves objects that crash its garbage collection later.
    import subprocess
    import sys
    code = ("import sys\nfrom shovelsim.codegen import build\nfrom shovelsim.sim.fmu import Fmu, FmuError\n"
            f"try:\n    Fmu(build.fmu_path('ShovelPlantExudyn', {fmi_version}), parameters={{{parameter!r}: float({str(value)!r})}},"
            " logging=True)\n"
            "except FmuError as err:\n    print(err)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120).stdout
    assert re.search(rf"\[ERROR\] fmi{fmi_version}ExitInitializationMode: " + re.escape(message), out), out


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


def test_the_rope_tension_is_exudyns_reeving_law():
    """The tension output writes the ReevingSystemSprings' law out (length over the drum's leg, the sheave's wrap
    and the leg to the bail pin; its rate; the damping; the slack rope's regularisation): against Exudyn's own
    output of it over states across the boom's reach, swung, moving and slack."""
    import exudyn as exu
    plant = ExudynShovel(exudyn_parameters({"payload_start": 50000.0}))
    data, current = plant.mbs.systemData, exu.ConfigurationType.Current
    start = [np.array(x, dtype=float) for x in data.GetSystemState(current)]
    accelerations = data.GetODE2Coordinates_tt(current)
    rng = np.random.default_rng(7)
    slack = 0
    for k in range(300):
        state = [x.copy() for x in start]  # the coordinates (the tree's theta1, -theta2, d3 first) and rates
        state[0] = start[0] + rng.normal(0.0, 1.0, 5) * [1.0, 0.2, 0.5, 0.02, 0.02]
        state[1] = rng.normal(0.0, 1.0, 5) * [0.3, 0.3, 0.5, 0.5, 0.5]
        if k % 3 == 0:  # the winch paid out: slack
            state[0][WINCH] = start[0][WINCH] - rng.uniform(0.0, 0.05)
        plant._set_configuration(state, accelerations, 0.0)
        expected = plant.mbs.GetObjectOutput(plant.rope, exu.OutputVariableType.ForceLocal)
        slack += expected < 0.0
        assert plant.outputs()["rope_tension"] == pytest.approx(expected, rel=1e-9, abs=1e-6)
    assert slack > 50


def test_pin_force_is_in_the_boom_plane_frame_after_a_swing():
    """The pin force is in the house's frame: after a swing the held dipper loads the pin as before."""
    p = exudyn_parameters({"payload_start": 80000.0, "theta1_start": 1.2})
    plant = ExudynShovel(p)
    plant.step(0.3)
    out = plant.outputs()
    rope = model.rope(p, (0.0, p["theta2_start"], p["d3_start"]), (0, 0, 0))
    assert out["theta1"] == pytest.approx(1.2, abs=1e-9)
    assert out["pin_force_x"] == pytest.approx(out["rope_tension"] * rope[6], rel=1e-3)
    assert out["pin_force_y"] == pytest.approx(out["rope_tension"] * rope[7], rel=1e-3)


FRICTION_OFF = {f"{a}_{k}": 0.0 for a in ("swing", "crowd", "hoist") for k in ("coulomb", "viscous")}


def side_by_side(payload, inputs, seconds, names, friction=FRICTION_OFF):
    """A stiff-rope Exudyn plant (friction-free unless ``friction`` is {}: the machine file's) and the rigid
    plant FMU with the same inputs (the hoist torque given as a multiple of the rigid plant's static tension,
    key "hoist_tension_factor"), stepped 0.1 s at a time; returns the rigid plant's last values and each name's
    largest difference (rope_tension relative); ``side_by_side.exudyn`` holds the Exudyn plant's last values."""
    from shovelsim.codegen import build
    from shovelsim.sim.fmu import Fmu
    p = exudyn_parameters({"payload_start": payload, "rope_stiffness": 5e11, **friction})
    plant = ExudynShovel(p)
    plant.set_inputs(payload_mass=payload)
    with Fmu(build.fmu_path("ShovelPlantRigid", 2), parameters={"payload_mass": payload, **friction}) as rigid:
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
    side_by_side.exudyn = np.array([out[n] for n in names])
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


def test_with_friction_the_two_plants_follow_one_law():
    """The machine file's Coulomb and viscous frictions on all three drives (one law, numerics.friction_speed):
    the same motion with and without friction; what the friction takes off the motion is the same in both
    plants within 10 % (here the swing by 0.003 rad, the handle by 0.03 rad, the crowd by 0.18 m in 3 s)."""
    names = ("theta1", "theta2", "d3")
    motion = dict(hoist_tension_factor=1.1, swing_torque=40000.0, crowd_torque=500.0)
    effect = {}
    for friction in (FRICTION_OFF, {}):
        _, ref, worst = side_by_side(90000.0, motion, 3.0, names, friction=friction)
        assert worst[0] < 0.005 and worst[1] < 2e-4 and worst[2] < 0.01, worst
        effect.setdefault("rigid", []).append(ref)
        effect.setdefault("exudyn", []).append(side_by_side.exudyn)
    rigid, exudyn = (np.subtract(*effect[k]) for k in ("rigid", "exudyn"))  # off - on
    assert np.all(rigid > [0.002, 0.01, 0.1]), rigid
    assert np.all(np.abs(exudyn - rigid) < 0.1 * rigid), (rigid, exudyn)


def test_braking_the_two_plants_follow_one_law():
    """Hoisting, then the brake set with the drive off: the brake torque slows the drum until it locks
    (brake_lock_speed, the same parameter in both plants) and holds it; the drum's travel while braking and the
    time it locks agree (friction off, a stiff rope)."""
    from shovelsim.codegen import build
    from shovelsim.sim.fmu import Fmu
    payload = 60000.0
    p = exudyn_parameters({"payload_start": payload, "rope_stiffness": 5e11, **FRICTION_OFF})
    plant = ExudynShovel(p)
    with Fmu(build.fmu_path("ShovelPlantRigid", 2), parameters={"payload_mass": payload, **FRICTION_OFF}) as rigid:
        hoist = 1.3 * rigid.get("rope_tension") / p["hoist_ratio"]
        angles, locked = {"exudyn": [], "rigid": []}, {"exudyn": None, "rigid": None}
        for k in range(300):  # 10 ms steps: 1 s hoisting, 2 s braked
            inputs = dict(hoist_brake=k >= 100, hoist_torque=hoist if k < 100 else 0.0, payload_mass=payload)
            plant.set_inputs(**inputs)
            rigid.set(**inputs)
            plant.step(0.01)
            for _ in range(10):
                rigid.step(1e-3)
            for name, (angle, holding) in (("exudyn", (plant.outputs()["hoist_motor_angle"], plant.outputs()["brake_holding"])),
                                           ("rigid", rigid.get("hoist_motor_angle", "brake_holding"))):
                angles[name].append(angle)
                if holding and locked[name] is None and k >= 100:
                    locked[name] = k
    travel = {name: a[-1] - a[99] for name, a in angles.items()}
    assert travel["rigid"] > 1.0 and locked["rigid"] is not None and locked["exudyn"] is not None
    assert abs(travel["exudyn"] - travel["rigid"]) < 0.03 * travel["rigid"], travel
    assert abs(locked["exudyn"] - locked["rigid"]) <= 3, locked  # within 30 ms
    assert abs(angles["exudyn"][-1] - angles["exudyn"][-50]) < 1e-3  # held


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


def test_a_brake_slipping_steadily_for_seconds_does_not_stop_the_solver():
    """The empty dipper held only by a slipping brake creeps down at a steady speed (the brake's torque balances
    the load short of the lock speed): quiet steps whose Newton iteration starts from a small residual. With
    Exudyn's default absolute tolerance (1e-10, below the residual's rounding with the stiff rack) the solver gave
    up after 6.3 s of this (checked); 10 s go through, creeping as they began."""
    plant = ExudynShovel(exudyn_parameters({"theta2_start": -0.15, "d3_start": 6.6, "payload_start": 0.0}))
    plant.set_inputs(hoist_brake=False, payload_mass=0.0, crowd_torque=-1739.0)
    plant.step(0.2)
    plant.set_inputs(hoist_brake=True)
    plant.step(2.0)
    creep = plant.outputs()["hoist_motor_speed"]
    assert -0.2 < creep < -0.05  # slipping, slower than the lock speed's sign change needs, faster than the lock speed
    for _ in range(100):
        plant.step(0.1)
    out = plant.outputs()
    assert not out["brake_holding"] and out["hoist_motor_speed"] == pytest.approx(creep, rel=0.02)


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
    rigid_md = read_model_description(str(build.fmu_path("ShovelPlantRigid", 2)))
    assert (md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == (
        rigid_md.defaultExperiment.stopTime, rigid_md.defaultExperiment.stepSize)  # the rigid plant's


def test_the_fmi3_fmu_validates_and_declares_what_the_fmi2_one_does():
    """FMI 3.0 (pythonfmu3): the same variables, causalities, units, bounds and default experiment as the FMI 2.0
    FMU, the independent variable time besides, and the FMU state as well."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    from shovelsim.codegen import build
    path = build.fmu_path("ShovelPlantExudyn", 3)
    assert validate_fmu(str(path)) == []
    md2, md3 = (read_model_description(str(build.fmu_path("ShovelPlantExudyn", v))) for v in (2, 3))
    two = {v.name: v for v in md2.modelVariables}
    three = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
    assert [v.name for v in md3.modelVariables if v.causality == "independent"] == ["time"]
    assert three.keys() == two.keys()
    kind = {"Real": "Float64", "Boolean": "Boolean"}
    for name, var in two.items():
        other = three[name]
        assert (other.causality, other.type, other.unit, other.min, other.max, other.description) == (
            var.causality, kind[var.type], var.unit, var.min, var.max, var.description), name
    assert md3.coSimulation.canGetAndSetFMUstate and md3.coSimulation.canHandleVariableCommunicationStepSize
    assert (md3.defaultExperiment.stopTime, md3.defaultExperiment.stepSize) == (
        md2.defaultExperiment.stopTime, md2.defaultExperiment.stepSize)


def test_the_fmi3_fmu_moves_as_the_fmi2_one():
    """5 s of swinging and crowding stepped by fmpy at 10 ms: the FMI 3.0 FMU's motion is the FMI 2.0 one's."""
    from fmpy import simulate_fmu
    from shovelsim.codegen import build
    names = ["theta1", "d3", "hoist_motor_speed"]
    runs = [simulate_fmu(str(build.fmu_path("ShovelPlantExudyn", v)), stop_time=5.0, step_size=0.01,
                         output_interval=0.01, start_values=HOISTING, output=names) for v in (2, 3)]
    assert runs[0]["theta1"][-1] > 0.1  # it swung
    for name in names:
        assert np.array_equal(runs[0][name], runs[1][name]), name


def test_the_kept_newton_matrix_moves_the_plant_as_a_fresh_one_every_step():
    """The plant keeps its Newton matrix over NEWTON_MATRIX_STEPS steps (modified Newton); Exudyn's SolveSteps
    builds and factorizes a fresh one every step. 3 s of 1 ms steps, hoisting and swinging at a rope damping of
    0.02 through dig resistance, a payload put in, the brake set, slipping and locked, and released: the same
    motion to 1e-7 of each output's range, with a twentieth of the matrices."""
    p = exudyn_parameters({"payload_start": 60000.0, "rope_damping_ratio": 0.02})
    kept, fresh = ExudynShovel(p), ExudynShovel(p)
    fresh._advance = lambda dt: fresh._solve_steps(1, dt)
    names = ("rope_tension", "pin_force_x", "pin_force_y", "theta1", "theta2", "d3", "hoist_motor_speed")
    runs = {id(kept): [], id(fresh): []}
    for k in range(3000):
        for plant in (kept, fresh):
            plant.set_inputs(payload_mass=60000.0 if k < 1500 else 95000.0, hoist_brake=not 100 < k < 2500,
                             hoist_torque=2.0e4 * (1 + 0.3 * np.sin(0.003 * k)), swing_torque=3e4 * np.sin(0.002 * k),
                             crowd_torque=1e3, dig_resistance=0.0 if k < 800 else 5e4)
            plant.step(1e-3)
            out = plant.outputs()
            runs[id(plant)].append([out[name] for name in names])
    a, b = np.array(runs[id(kept)]), np.array(runs[id(fresh)])
    assert np.all(np.ptp(b, axis=0) > 0)  # everything moved
    assert np.all(np.abs(a - b).max(axis=0) <= 1e-7 * np.ptp(b, axis=0)), dict(zip(names, np.abs(a - b).max(axis=0)))
    assert kept.solver.it.newtonJacobiCount < fresh.solver.it.newtonJacobiCount / 15


def test_a_restored_plant_continues_as_the_saved_one_to_the_bit():
    """ExudynShovel.get_state / set_state, through JSON: 2 s after the restore repeat the saved run's every output
    exactly, across dig resistance, a payload put in, the brake set, slipping, locked and released."""
    import json
    plant = ExudynShovel(exudyn_parameters())

    def run(k0, n):
        out = []
        for k in range(k0, k0 + n):
            plant.set_inputs(swing_torque=4e4 * np.sin(0.005 * k), crowd_torque=2e3, hoist_torque=2.2e4 * (1 + 0.1 * np.sin(0.03 * k)),
                             hoist_brake=150 <= k < 220, payload_mass=5e4 if k > 120 else 0.0,
                             dig_resistance=1e5 if k < 110 else 0.0)
            plant.step(0.01)
            values = plant.outputs()
            out.append([values[name] for name in sorted(values)])
        return np.array(out)

    run(0, 105)
    state = json.loads(json.dumps(plant.get_state()))
    # saved while a Newton matrix built five steps before is still in use: the restore must rebuild that one
    assert 1 < state["newton_matrix"]["age"] < NEWTON_MATRIX_STEPS
    first = run(105, 200)
    assert np.ptp(first[:, 0]) > 0  # it moved
    plant.set_state(state)
    assert np.array_equal(run(105, 200), first)


@pytest.mark.parametrize("version", [2, 3])
def test_the_fmu_state_get_set_and_serialize_continue_to_the_bit(version):
    """The FMU's state (fmpy): after a restore, and after serializing it to bytes and restoring those into a second
    instance, the next second's outputs are the saved run's, across a brake set and locked; the model description
    says so."""
    from conftest import fmu
    with fmu("ShovelPlantExudyn", version) as s, fmu("ShovelPlantExudyn", version) as other:
        assert s.model_description.coSimulation.canGetAndSetFMUstate
        assert s.model_description.coSimulation.canSerializeFMUstate
        outputs = [v.name for v in s.model_description.modelVariables
                   if v.causality == "output" and v.type in ("Real", "Float64")]
        get_state, set_state = ((s.slave.getFMUState, s.slave.setFMUState) if version == 3 else
                                (s.slave.getFMUstate, s.slave.setFMUstate))

        def run(instance, k0, n):
            out = []
            for k in range(k0, k0 + n):
                instance.set(hoist_brake=k >= 60, swing_torque=4e4, crowd_torque=500.0)
                instance.step(0.01)
                out.append(instance.get(*outputs))
            return np.array(out)

        run(s, 0, 55)  # saved while the plant keeps a Newton matrix built 5 doSteps before (the restore rebuilds it)
        state, saved_time = get_state(), s.time
        blob = s.slave.serializeFMUState(state) if version == 3 else s.slave.serializeFMUstate(state)
        first = run(s, 55, 100)
        set_state(state)
        s.time = saved_time
        assert np.array_equal(run(s, 55, 100), first)
        restored = (other.slave.deserializeFMUState(blob) if version == 3 else other.slave.deSerializeFMUstate(blob))
        (other.slave.setFMUState if version == 3 else other.slave.setFMUstate)(restored)
        other.time = saved_time
        assert np.array_equal(run(other, 55, 100), first)


@pytest.mark.parametrize("version", [2, 3])
def test_values_by_value_reference_round_trip(version):
    """The plant's own get/set of Real (Float64) values, faster than pythonfmu's: what is set is read back in the
    order asked for, and an output reads the plant's value. (A Boolean's value reference raises TypeError as
    pythonfmu's does; not called here: pythonfmu's C++ side corrupts the process's memory on that error path, with
    its own get_real as well, and a later test crashes.)"""
    from conftest import fmu
    with fmu("ShovelPlantExudyn", version) as s:
        vr = {v.name: v.valueReference for v in s.model_description.modelVariables}
        get, set_ = (s.slave.getReal, s.slave.setReal) if version == 2 else (s.slave.getFloat64, s.slave.setFloat64)
        set_([vr["swing_torque"], vr["crowd_torque"]], [1234.5, -20.25])
        assert list(get([vr["crowd_torque"], vr["swing_torque"]])) == [-20.25, 1234.5]
        s.set(swing_torque=4e4)
        s.step(0.05)
        assert get([vr["theta1_dot"]])[0] == s.get("theta1_dot") > 0.0  # it swung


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


# -- in a C host: no Python inside the solver's step, so a host that is not a Python process runs it ----------

FMUSIM = Path(os.environ.get("FMUSIM") or shutil.which("fmusim") or "/nonexistent/fmusim")
HOISTING = {"hoist_brake": False, "swing_torque": 40000.0, "crowd_torque": 500.0}  # 5 s of swinging and crowding


def c_host_run(tmp_path, inputs: dict, outputs: list[str], stop: float = 5.0, timeout: float = 120.0):
    """The built FMU in tests/robust/fmu_run.c (a C host) with the Python environment a C host needs; returns
    the completed process (a hang fails the test at ``timeout``) and the outputs by name."""
    from fmpy import extract, read_model_description
    from shovelsim.codegen import build
    from shovelsim.qa import robust
    from shovelsim.sim.fmu import c_host_environment
    env = c_host_environment()
    env = None if env is None else dict(os.environ, **env)
    if env is None:
        pytest.skip("this Python has no shared library: a C host cannot load a Python FMU")
    path = build.fmu_path("ShovelPlantExudyn", 2)
    md = read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    tree = Path(extract(str(path), unzipdir=str(tmp_path / "fmu")))
    so = build.binary(tree, "ShovelPlantExudyn", 2)
    args = [f"{'b' if variables[n].type == 'Boolean' else 'r'}{variables[n].valueReference}={int(v) if isinstance(v, bool) else v!r}"
            for n, v in inputs.items()] + [f"o{variables[n].valueReference}" for n in outputs]
    done = subprocess.run([str(robust.c_host_binary()), str(so), md.guid, (tree / "resources").as_uri() + "/",
                           str(stop), "0.01", *args], capture_output=True, text=True, env=env, timeout=timeout)
    values = dict(line.split("=") for line in done.stdout.split())
    by_vr = {str(v.valueReference): v.name for v in md.modelVariables}
    return done, {by_vr[k]: float(v) for k, v in values.items()}


def in_fmpy(names: list[str]) -> dict:
    """The same FMU with the same start values, stepped by fmpy (a Python host) at 10 ms for 5 s."""
    from fmpy import simulate_fmu
    from shovelsim.codegen import build
    result = simulate_fmu(str(build.fmu_path("ShovelPlantExudyn", 2)), stop_time=5.0, step_size=0.01,
                          output_interval=0.01, start_values=HOISTING, output=names)
    return {name: float(result[name][-1]) for name in names}


def test_the_fmu_runs_in_a_c_host_as_in_python(tmp_path):
    """5 s of swinging and crowding in the project's C host (the GIL once hung the first doStep there): the same
    motion as the same FMU stepped by fmpy."""
    names = ["theta1", "d3", "rope_tension"]
    done, got = c_host_run(tmp_path, HOISTING, names)
    assert done.returncode == 0, done.stderr
    want = in_fmpy(names)
    assert want["theta1"] > 0.1  # it swung
    for name in names:
        assert got[name] == pytest.approx(want[name], rel=1e-9), name


def test_a_failure_inside_the_solver_is_an_error_from_do_step_not_a_hang(tmp_path):
    """A hoist torque that pulls the bail pin into the sheave (where the rope has no tangent): fmi2DoStep returns
    an error within the timeout, Exudyn's reason in the importer's log at error level."""
    done, _ = c_host_run(tmp_path, {"hoist_brake": False, "hoist_torque": 1e9}, [], stop=1.0)
    assert done.returncode == 3, (done.returncode, done.stderr)
    assert "fmi2DoStep: at t = " in done.stderr and "Exudyn solver failed" in done.stderr, done.stderr
    assert "fmi2DoStep failed" in done.stderr, done.stderr


@pytest.mark.skipif(not FMUSIM.exists(), reason="no fmusim here (set FMUSIM to its path, or put it on PATH)")
@pytest.mark.parametrize("fmi_version", [2, 3])
def test_it_runs_in_fmusim(tmp_path, fmi_version):
    """The FMI reference importer (modelica/Reference-FMUs), 5 s with its default inputs, within a timeout."""
    from shovelsim.codegen import build
    from shovelsim.qa import robust
    from shovelsim.sim.fmu import c_host_environment
    env = c_host_environment()
    env = None if env is None else dict(os.environ, **env)
    if env is None:
        pytest.skip("this Python has no shared library: a C host cannot load a Python FMU")
    out = tmp_path / "out.csv"
    done = subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", "5", "--output-interval", "0.01",
                           "--output-file", str(out), str(build.fmu_path("ShovelPlantExudyn", fmi_version))],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = out.read_text().splitlines()
    assert len(rows) == 502 and rows[-1].startswith("5,")


def test_it_runs_in_libcosim_as_in_python():
    """libcosim (the OSP co-simulation engine, through libcosimpy) steps the FMU at 10 ms: the same motion as
    fmpy."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from shovelsim.codegen import build
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=10_000_000)  # [ns]
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(build.fmu_path("ShovelPlantExudyn", 2)),
                                                      instance_name="plant"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    for name, value in HOISTING.items():
        if isinstance(value, bool):
            execution.boolean_initial_value(index, refs[name], value)
        else:
            execution.real_initial_value(index, refs[name], value)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(5_000_000_000)
    names = ["theta1", "d3", "rope_tension"]
    got = observer.last_real_values(index, [refs[n] for n in names])
    want = in_fmpy(names)
    assert want["theta1"] > 0.1
    for name, value in zip(names, got):
        assert value == pytest.approx(want[name], rel=1e-9), name


def test_fmu_env_prints_what_a_c_host_needs_to_load_the_plant(tmp_path, capsys):
    """`shovelsim fmu-env`: the shell lines that let a C host (the project's, in a clean environment) load the
    Python FMU and step it 1 s; the same host without them cannot load it. A C FMU needs nothing."""
    from fmpy import extract, read_model_description
    from shovelsim import cli
    from shovelsim.codegen import build
    from shovelsim.qa import robust
    from shovelsim.sim.fmu import c_host_environment
    if c_host_environment() is None:
        pytest.skip("this Python has no shared library: a C host cannot load a Python FMU")
    path = build.fmu_path("ShovelPlantExudyn", 2)
    assert cli.main(["fmu-env", str(path)]) == 0
    lines = capsys.readouterr().out
    assert cli.main(["fmu-env", str(build.fmu_path("PayloadEstimator", 2))]) == 0
    assert "needs nothing" in capsys.readouterr().out
    md = read_model_description(str(path))
    tree = Path(extract(str(path), unzipdir=str(tmp_path / "fmu")))
    host = [str(robust.c_host_binary()), str(build.binary(tree, "ShovelPlantExudyn", 2)), md.guid,
            (tree / "resources").as_uri() + "/", "1.0", "0.01"]
    clean = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/")}
    import shlex
    script = lines + "\nexec " + " ".join(shlex.quote(a) for a in host)
    done = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=clean, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    without = subprocess.run(host, capture_output=True, text=True, env=clean, timeout=120)
    assert without.returncode != 0
