"""The Exudyn multibody plant (work in progress, issue 5): held configurations against the rigid model,
rope stretch against F L / EA, the brake."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("exudyn")

from shovelsim import machine
from shovelsim import shovel_model_generated as model
from shovelsim.exudyn_plant import ExudynShovel


@pytest.mark.parametrize("theta2,d3,payload", [(0.0, 8.77462120245875, 100000.0), (0.2, 10.0, 50000.0),
                                               (-0.15, 7.0, 20000.0)])
def test_held_configurations_match_the_rigid_model(theta2, d3, payload):
    p = machine.exudyn_parameters({"payload_start": payload, "theta2_start": theta2, "d3_start": d3})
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


def test_rope_stretch_under_a_static_load_is_f_l_over_ea():
    p = machine.exudyn_parameters({"payload_start": 60000.0, "rope_damping_ratio": 0.7})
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
