"""The generated shovel model: no drift from its derivation, energy conservation, a hand-written
moment balance about the saddle, kinematics round trips, and the SPEC's geometry checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shovelsim.machine import kinematics
from shovelsim import machine
from shovelsim.codegen import shovel_model
from shovelsim.machine import shovel_model_generated as model

P = machine.model_parameters()
VALUES = machine.load()
HOIST_RATIO = VALUES["hoist.rope_force_per_torque"]
HOIST_INERTIA = VALUES["hoist.motors"] * VALUES["hoist.motor_inertia"]


def test_generated_code_has_not_drifted_from_the_derivation():
    for path, text in shovel_model.generate().items():
        assert path.read_text() == text, f"{path} differs from the derivation: run python -m shovelsim.codegen.shovel_model"


def test_machine_file_cites_every_value():
    values = machine.load()
    assert len(values) > 60
    assert values["hoist.rope_force_per_torque"] == 66.19 and values["masses.sheave_mass"] == 5362.0


def test_spec_geometry_checks():
    q = kinematics.right_angled(P)
    alpha = model.rope(P, q, (0, 0, 0))[5]
    beta = P["psi1"] + alpha / 2 - VALUES["geometry.pin_mount_angle"]
    assert math.degrees(alpha) == pytest.approx(56.5, abs=0.1)  # SPEC: alpha about 56.5 deg
    assert math.degrees(beta) == pytest.approx(46.8, abs=0.1)   # SPEC: beta about 46.8 deg
    g = machine.derived_geometry(VALUES)
    assert (g["sheave_x"], g["sheave_z"]) == pytest.approx((17.64, 18.64), abs=0.01)


def dynamics(t, x, payload, with_drum=True):
    q, qd = x[:3], x[3:]
    A = np.array(model.mass_matrix(P, q, payload)).reshape(3, 3)
    h = np.array(model.bias(P, q, qd, payload))
    if with_drum:  # rope held rigid by a free drum of inertia J: theta_h = k (l_ref - l(q))
        rope = model.rope(P, q, qd)
        grad = np.array(rope[1:4])
        A = A + HOIST_INERTIA * HOIST_RATIO ** 2 * np.outer(grad, grad)
        h = h + HOIST_INERTIA * HOIST_RATIO ** 2 * grad * rope[4]
    return np.concatenate([qd, np.linalg.solve(A, -h)])


def total_energy(x, payload):
    kinetic, potential = model.energy(P, x[:3], x[3:], payload)
    grad = np.array(model.rope(P, x[:3], x[3:])[1:4])
    drum = 0.5 * HOIST_INERTIA * (HOIST_RATIO * grad @ x[3:]) ** 2
    return kinetic + potential + drum


def test_energy_is_conserved_in_free_motion():
    payload = 90000.0
    x0 = np.array([0.0, 0.05, 8.0, 0.3, 0.02, -0.1])
    sol = solve_ivp(dynamics, (0.0, 10.0), x0, args=(payload,), method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=False, t_eval=np.linspace(0, 10, 201))
    assert sol.success
    energy = np.array([total_energy(x, payload) for x in sol.y.T])
    kinetic0 = model.energy(P, x0[:3], x0[3:], payload)[0]
    assert kinetic0 > 1e5  # it really moves
    assert np.ptp(sol.y[1]) > 0.01 and np.ptp(sol.y[0]) > 1.0
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) < 1e-6


def tangent_leg_direction(bail):
    """Hand-written: unit vector from the sheave's front tangent point to the bail pin (machine frame)."""
    sx, sz, r = P["sheave_x"], P["sheave_z"], P["sheave_radius"]
    dx, dz = bail[0] - sx, bail[1] - sz
    dist = math.hypot(dx, dz)
    angle = math.atan2(dz, dx) + math.acos(r / dist)
    tx, tz = sx + r * math.cos(angle), sz + r * math.sin(angle)
    length = math.hypot(bail[0] - tx, bail[1] - tz)
    return (bail[0] - tx) / length, (bail[1] - tz) / length


@pytest.mark.parametrize("theta2,d3,payload", [(0.0, 8.77, 100000.0), (0.15, 10.5, 60000.0), (-0.25, 6.0, 0.0),
                                               (0.3, 9.0, 120000.0)])
def test_held_rope_tension_equals_a_moment_balance_about_the_saddle(theta2, d3, payload):
    q = (0.0, theta2, d3)
    G = model.bias(P, q, (0, 0, 0), payload)           # gravity only, at rest
    grad = model.rope(P, q, (0, 0, 0))[1:4]
    tension_model = -G[1] / grad[1]                      # theta2 row: G = -Tp dl/dtheta2
    # hand-written: moments of gravity and rope pull about the saddle (the crowd force has none)
    e, n = (math.cos(theta2), math.sin(theta2)), (-math.sin(theta2), math.cos(theta2))
    O = (P["saddle_x"], P["saddle_z"])
    bail = (O[0] + d3 * e[0], O[1] + d3 * e[1])
    masses = [(P["handle_mass"], d3 - P["handle_length"] / 2, 0.0),
              (P["dipper_mass"], d3 + P["dipper_com_along"], P["dipper_com_normal"]),
              (payload, d3 + P["payload_com_along"], P["payload_com_normal"])]
    gravity_moment = sum(m * P["gravity"] * (a * e[0] + b * n[0]) for m, a, b in masses)  # clockwise
    u = tangent_leg_direction(bail)
    pull = (-u[0], -u[1])                                # the rope pulls the bail pin towards the sheave
    rope_arm = d3 * (e[0] * pull[1] - e[1] * pull[0])    # (B - O) x pull, counter-clockwise per newton
    tension_hand = gravity_moment / rope_arm
    assert tension_model == pytest.approx(tension_hand, rel=1e-10)
    assert tension_model > 0


def test_kinematics_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = (rng.uniform(-3, 3), rng.uniform(-0.4, 0.5), rng.uniform(3.5, 11.0))
        psi = kinematics.motors_from_q(P, q, HOIST_RATIO)
        back = kinematics.q_from_motors(P, psi, HOIST_RATIO, theta2_guess=0.0)
        assert np.allclose(back, q, atol=1e-9, rtol=0)
        again = kinematics.motors_from_q(P, back, HOIST_RATIO)
        assert np.allclose(again, psi, atol=1e-9 * max(1.0, np.max(np.abs(psi))), rtol=0)


def test_the_c_lanes_terms_are_the_models_lane_by_lane_and_their_partials_its_derivatives(tmp_path):
    """The estimator's C terms for LANES states at once (generated with the libm calls hoisted out of the vectorised
    loop) against the Python model at each lane's own state and payload, and the partial derivatives against
    central differences of the Python terms."""
    import ctypes
    import subprocess
    from shovelsim.codegen.build import SOURCES
    lanes = int(__import__("re").search(r"#define LANES (\d+)", (SOURCES / "lib" / "lanes.h").read_text()).group(1))
    so = tmp_path / "libshovel.so"
    subprocess.run(["gcc", "-std=c99", "-O3", "-fno-math-errno", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
                    "-DFMU_INTERNAL=", "-I", str(SOURCES), str(SOURCES / "lib" / "shovel_model.c"), "-o", str(so),
                    "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    params = (ctypes.c_double * len(shovel_model.PARAMETERS))(*[P[name] for name in shovel_model.PARAMETERS])
    rng = np.random.default_rng(8)
    q = np.ascontiguousarray([rng.uniform(-1, 2, lanes), rng.uniform(0, 0.6, lanes), rng.uniform(9, 13, lanes)])
    qd = np.ascontiguousarray(rng.uniform(-0.4, 0.4, (3, lanes)))
    payload = np.ascontiguousarray(rng.uniform(0, 150e3, lanes))
    n_terms, n_partials = (sum(n for _, n in outputs) for outputs in (shovel_model.TERM_OUTPUTS,
                                                                      shovel_model.PARTIAL_OUTPUTS))
    terms, partials = np.zeros((n_terms, lanes)), np.zeros((n_partials, lanes))
    dp = ctypes.POINTER(ctypes.c_double)
    for name, out in (("shovel_dynamics_terms_lanes", terms), ("shovel_dynamics_partials_lanes", partials)):
        getattr(lib, name)(params, *(a.ctypes.data_as(dp) for a in (q, qd, payload, out)))
    h, at = 1e-6, dict(shovel_model._offsets(shovel_model.PARTIAL_OUTPUTS))
    for lane in range(lanes):
        ql, qdl, M = q[:, lane], qd[:, lane], payload[lane]
        expected = np.array(model.dynamics_partials(P, ql, qdl, M))
        assert np.allclose(partials[:, lane], expected, rtol=1e-13, atol=1e-9 * np.abs(expected).max())
        assert np.allclose(terms[:, lane], expected[:n_terms], rtol=1e-13, atol=1e-9 * np.abs(expected).max())
        # dA/dq_k and dh/dq_k, dh/dq'_k against central differences of A and h
        for k in range(3):
            dq = np.eye(3)[k] * h
            diff_q = (np.array(model.dynamics_terms(P, ql + dq, qdl, M)) -
                      np.array(model.dynamics_terms(P, ql - dq, qdl, M))) / (2 * h)
            diff_qd = (np.array(model.dynamics_terms(P, ql, qdl + dq, M)) -
                       np.array(model.dynamics_terms(P, ql, qdl - dq, M))) / (2 * h)
            scale = np.abs(diff_q[:12]).max()
            dA, dh, dh_qd = at["dA_dq"] + 9 * k, at["dh_dq"] + k, at["dh_dqd"] + k
            assert np.allclose(partials[dA:dA + 9, lane], diff_q[:9], rtol=1e-6, atol=1e-7 * scale)
            assert np.allclose(partials[dh:dh + 9:3, lane], diff_q[9:12], rtol=1e-6, atol=1e-7 * scale)
            assert np.allclose(partials[dh_qd:dh_qd + 9:3, lane], diff_qd[9:12], rtol=1e-6, atol=1e-7 * scale)
