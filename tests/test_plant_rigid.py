"""ShovelPlantRigid against the generated Python model integrated by scipy, a moment balance,
the brake, and the machine file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shovelsim.codegen import fmi_interface
from shovelsim import machine
from shovelsim.machine import shovel_model_generated as model
from shovelsim.codegen.build import SOURCES

from conftest import fmu
from test_shovel_model import HOIST_INERTIA, HOIST_RATIO, P, dynamics

FRICTION_OFF = {"swing_coulomb": 0.0, "swing_viscous": 0.0, "crowd_coulomb": 0.0, "crowd_viscous": 0.0,
                "hoist_coulomb": 0.0, "hoist_viscous": 0.0}


def test_defaults_equal_the_machine_file():
    defaults = machine.fmu_defaults()
    iface = fmi_interface.load(SOURCES / "ShovelPlantRigid" / "interface.toml")
    with fmu("ShovelPlantRigid") as plant:
        checked = 0
        for v in iface.variables:
            if v.causality == "parameter" and v.name in defaults:
                assert plant.get(v.name) == pytest.approx(defaults[v.name], rel=1e-15), v.name
                checked += 1
        assert checked >= 30


def test_free_motion_matches_scipy_on_the_generated_model():
    """Brake off, no torque, friction off: the FMU's RK4 and scipy's DOP853 on the Python model agree."""
    start = {"theta2_start": 0.05, "d3_start": 8.0, "payload_mass": 90000.0, "hoist_brake": False}
    with fmu("ShovelPlantRigid", **start, **FRICTION_OFF) as plant:
        out = [plant.get("theta1", "theta2", "d3")]
        for _ in range(2000):
            plant.step(1e-3)
            out.append(plant.get("theta1", "theta2", "d3"))
    x0 = np.array([0.0, 0.05, 8.0, 0.0, 0.0, 0.0])
    sol = solve_ivp(dynamics, (0.0, 2.0), x0, args=(90000.0,), method="DOP853", rtol=1e-11, atol=1e-11,
                    t_eval=np.linspace(0, 2.0, 2001))
    fmu_q = np.array(out)
    assert np.ptp(fmu_q[:, 1]) > 0.05  # the dipper falls and swings on its rope
    assert np.max(np.abs(fmu_q - sol.y[:3].T)) < 1e-7


@pytest.mark.parametrize("theta2,d3,payload", [(0.0, 8.77462120245875, 100000.0), (0.2, 10.0, 50000.0)])
def test_brake_holds_and_the_rope_carries_the_load(theta2, d3, payload):
    q = (0.0, theta2, d3)
    G = model.bias(P, q, (0, 0, 0), payload)
    grad = model.rope(P, q, (0, 0, 0))[1:4]
    tension = -G[1] / grad[1]
    crowd_force = G[2] + tension * grad[2]  # the crowd holds the handle where gravity pulls it along
    with fmu("ShovelPlantRigid", theta2_start=theta2, d3_start=d3, payload_mass=payload,
             crowd_torque=crowd_force / P["crowd_ratio"], **FRICTION_OFF) as plant:
        for _ in range(1000):
            plant.step(1e-3)
        assert plant.get("brake_holding")
        assert plant.get("theta2") == pytest.approx(theta2, abs=1e-9)
        assert plant.get("d3") == pytest.approx(d3, abs=1e-9)
        assert plant.get("rope_tension") == pytest.approx(tension, rel=1e-9)
        alpha = plant.get("rope_angle")
        pin = math.hypot(*plant.get("pin_force_x", "pin_force_y"))
        assert pin == pytest.approx(2 * plant.get("rope_tension") * math.cos(alpha / 2), rel=1e-12)


def test_hoist_torque_balancing_the_rope_holds_the_dipper_without_brake():
    with fmu("ShovelPlantRigid", payload_mass=100000.0, **FRICTION_OFF) as plant:
        tension = plant.get("rope_tension")
        plant.set(hoist_brake=False, hoist_torque=tension / HOIST_RATIO)
        for _ in range(500):
            plant.step(1e-3)
        assert abs(plant.get("hoist_motor_speed")) < 1e-6
        assert plant.get("rope_tension") == pytest.approx(tension, rel=1e-9)


def test_brake_set_while_hoisting_stops_the_drum():
    with fmu("ShovelPlantRigid", payload_mass=80000.0) as plant:
        tension = plant.get("rope_tension")
        plant.set(hoist_brake=False, hoist_torque=1.3 * tension / HOIST_RATIO)
        for _ in range(1500):
            plant.step(1e-3)
        assert plant.get("hoist_motor_speed") > 10.0
        plant.set(hoist_brake=True, hoist_torque=0.0)
        for _ in range(1500):
            plant.step(1e-3)
        assert plant.get("brake_holding") and abs(plant.get("hoist_motor_speed")) < 1e-9
        assert plant.get("rope_tension") > 0.5e6  # the rope carries the load on the brake


@pytest.mark.parametrize("margin, holds", [(1.05, True), (0.95, False)])
def test_a_load_beyond_the_brakes_holding_torque_slips_the_drum_and_says_so(margin, holds):
    """The static holding torque is T / k (T from the model's statics): 5 % more holds, 5 % less slips."""
    payload, q = 100000.0, (0.0, 0.0, 8.77462120245875)
    G = model.bias(P, q, (0, 0, 0), payload)
    grad = model.rope(P, q, (0, 0, 0))[1:4]
    needed = -G[1] / grad[1] / HOIST_RATIO  # [N m] at the motor shafts
    crowd_force = G[2] - G[1] / grad[1] * grad[2]
    with fmu("ShovelPlantRigid", theta2_start=q[1], d3_start=q[2], payload_mass=payload, hoist_brake=True,
             brake_torque=margin * needed, crowd_torque=crowd_force / P["crowd_ratio"], **FRICTION_OFF) as plant:
        for _ in range(500):
            plant.step(1e-3)
        assert bool(plant.get("brake_holding")) == holds
        speed = plant.get("hoist_motor_speed")
        if holds:
            assert abs(speed) < 1e-9
        else:
            assert speed < -1.0  # the load pays rope out against the sliding brake
            assert plant.get("rope_tension") > 0.0


def test_a_rope_paid_out_faster_than_the_dipper_falls_goes_slack_and_never_pushes():
    """A lowering torque worth 5 g of rope acceleration: the rope goes slack at once, the links then fall
    as the model without the rope (scipy, DOP853) and the drum spins up as J w' = T; hoisting again, the
    drum takes the slack up and the rope snaps taut. The tension is never negative."""
    payload, q0 = 50000.0, (0.0, 0.0, 8.77462120245875)
    lowering = -5 * 9.81 * HOIST_INERTIA * HOIST_RATIO
    with fmu("ShovelPlantRigid", theta2_start=q0[1], d3_start=q0[2], payload_mass=payload, hoist_brake=False,
             hoist_torque=lowering, **FRICTION_OFF) as plant:
        links, drum, tensions = [], [], []
        for _ in range(200):
            plant.step(1e-3)
            assert plant.get("rope_slack")
            links.append(plant.get("theta1", "theta2", "d3"))
            drum.append(plant.get("hoist_motor_speed"))
            tensions.append(plant.get("rope_tension"))
        t = np.arange(1, 201) * 1e-3
        sol = solve_ivp(dynamics, (0.0, 0.2), np.array([*q0, 0.0, 0.0, 0.0]), args=(payload, False), method="DOP853",
                        rtol=1e-11, atol=1e-11, t_eval=t)
        assert np.ptp(np.array(links)[:, 1]) > 0.01  # the handle swings down without its rope
        assert np.max(np.abs(np.array(links) - sol.y[:3].T)) < 1e-7
        assert np.allclose(drum, lowering / HOIST_INERTIA * t, rtol=1e-9, atol=1e-9)
        plant.set(hoist_torque=-2 * lowering)  # hoist: the drum stops, turns back and takes the slack up
        taut = 0
        for _ in range(1000):
            plant.step(1e-3)
            tensions.append(plant.get("rope_tension"))
            taut = 0 if plant.get("rope_slack") else taut + 1
            if taut == 20:
                break
        assert taut == 20 and plant.get("rope_tension") > 0.0  # taut again, and it stays taut
        assert min(tensions) == 0.0


def test_the_default_internal_step_is_converged_in_the_closed_loop():
    """The truck-loading loop's first dig and loaded swing (20 s) with the plant at its default internal_step (one
    RK4 step a 1 ms doStep) and at a sixteenth of it: every plant output within 1e-5 of its range (measured 1.2e-6,
    the rope tension), every payload estimate within 1e-7 of its range (1.7e-9). Not a fit: RK4's error at the
    default step is far below anything the estimators resolve."""
    from shovelsim.sim import engine, scenario
    iface = fmi_interface.load(SOURCES / "ShovelPlantRigid" / "interface.toml")
    default = next(v.start for v in iface.variables if v.name == "internal_step")

    def run(step):
        sc = scenario.load(scenario.default_scenario().parent / "truck-loading.toml", {"plant.internal_step": step})
        sc.stop_time = 20.0
        return engine.run(sc).columns

    coarse, fine = run(default), run(default / 16)
    checked = 0
    for name, values in fine.items():
        bound = 1e-5 if name.startswith("plant.") else (1e-7 if name.endswith((".payload", ".payload_mean")) else None)
        if bound is None or np.ptp(values) == 0.0:
            continue
        assert np.max(np.abs(coarse[name] - values)) <= bound * np.ptp(values), name
        checked += 1
    assert checked >= 12
