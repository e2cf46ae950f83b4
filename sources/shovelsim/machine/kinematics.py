"""Motor coordinates <-> shovel coordinates, on the generated model.

Motor coordinates ``psi = (theta_s, theta_c, theta_h)`` [rad at the motor shafts]:
``theta_s = N_s theta1``, ``theta_c = N_c d3`` and ``theta_h = k_h (l_ref - l(q))``: hoisting
(positive theta_h) winds rope on the drum and shortens the rope between sheave and bail pin.
``l_ref`` is the variable rope length at theta_h = 0 (a machine constant chosen here so that
theta_h = 0 in the right-angled configuration).
"""

from __future__ import annotations


from shovelsim.machine import shovel_model_generated as model


def right_angled(p) -> tuple[float, float, float]:
    """q of the right-angled configuration: handle horizontal, bail pin under the sheave's front
    (the generated model's reference configuration)."""
    return tuple(float(x) for x in model.reference_configuration(p))


def rope_reference(p) -> float:
    return model.rope(p, right_angled(p), (0.0, 0.0, 0.0))[0]


def motors_from_q(p, q, hoist_ratio: float, l_ref: float | None = None) -> tuple[float, float, float]:
    l_ref = rope_reference(p) if l_ref is None else l_ref
    length = model.rope(p, q, (0.0, 0.0, 0.0))[0]
    return p["swing_ratio"] * q[0], p["crowd_ratio"] * q[2], hoist_ratio * (l_ref - length)


def q_from_motors(p, psi, hoist_ratio: float, l_ref: float | None = None, theta2_guess: float = 0.0,
                  tol: float = 1e-13, max_iterations: int = 50) -> tuple[float, float, float]:
    """Inverse kinematics: theta1 and d3 directly, theta2 by Newton on the rope length."""
    l_ref = rope_reference(p) if l_ref is None else l_ref
    theta1, d3 = psi[0] / p["swing_ratio"], psi[1] / p["crowd_ratio"]
    target = l_ref - psi[2] / hoist_ratio
    theta2 = theta2_guess
    for _ in range(max_iterations):
        rope = model.rope(p, (theta1, theta2, d3), (0.0, 0.0, 0.0))
        residual = rope[0] - target
        if abs(residual) < tol:
            return theta1, theta2, d3
        theta2 -= residual / rope[2]
    raise ValueError(f"no handle angle gives rope length {target} m at d3 = {d3} m")
