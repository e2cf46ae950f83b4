"""The Cramér-Rao bound of each pass's payload: how well any unbiased estimator could weigh the pass with these
sensors, under the estimator's own model of Method II (shovelsim.machine.estimator_reference: the rigid dynamics with the
payload M as an unknown constant, the swing and crowd drives' torques and the measured rope tension as inputs, the
resolvers and motor speeds as measurements).

Posterior CRLB (Tichavsky, Muravchik and Nehorai 1998) for additive Gaussian noise, the model linearised along the
true trajectory: the information of the state y = (q, q', M) follows

    J_{k+1} = (Q_k + G_k J_k^-1 G_k^T)^-1 + H^T R_k^-1 H,

G_k the transition's Jacobian (the dynamics' F = df/dq and df/dM through the augmented system's matrix exponential
over the step), Q_k the process noise the filters assume (white acceleration, the tension's and the currents' noise
and the frictions' uncertainty through A^-1: estimator_reference.process_noise), H = [I 0] and R_k the resolvers'
quantisation and angle noise and the speeds' noise at the motor shafts (the estimator's R without its bounce
allowance, which is a plant's, not a sensor's). The bound on the payload is sqrt of (J^-1)_MM at the latch, from a
prior of the hypotheses' uniform range (0..payload_max: nearly no information). It is computed in the covariance
form B = J^-1 (an EKF's covariance recursion evaluated at the truth), M in tonnes for the conditioning.

The recursion steps every STEP (0.1 s: ten estimator samples a step, their measurements' information summed and the
process noise integrated over the step, which keeps the information while the sensitivities change little within
it: on the truck loading's passes 0.1 s and 10 ms agree to 0.5 %, tests/test_crlb.py; 0.1 s a pass here). What the bound leaves out, and the estimator's sigma carries, is systematic:
the tare, the model error, a friction's bias (docs/estimator.md).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

STEP = 0.1  # [s] the bound's step (the estimator samples every 10 ms)
SAMPLE = 0.01  # [s] the estimator's sample period: its noise densities are per sample
TONNE = 1000.0  # [kg] M's unit inside the recursion
# what the bound reads from a run's record, by role (the estimator's truth: the plant's state and the drives' torques)
RECORD = (("plant", "theta1"), ("plant", "theta2"), ("plant", "d3"), ("plant", "theta1_dot"),
          ("plant", "theta2_dot"), ("plant", "d3_dot"), ("plant", "rope_tension"), ("drives", "swing_torque"),
          ("drives", "crowd_torque"))
# the estimator's parameters the bound takes (its instance's values, as the run had them)
PROCESS_NOISE = ("tension_noise", "current_noise", "friction_uncertainty", "friction_time")
NOISE_PARAMETERS = ("resolver_counts_per_rev", "angle_noise", "speed_noise", "payload_max", *PROCESS_NOISE)
MEASURED_NOISE = "rope_tension_noise"  # the processor's output the bound takes the pin's noise from, where recorded


def noise_of(spec) -> dict:
    """NOISE_PARAMETERS of an estimator instance (a scenario's FmuSpec): its parameters, else its starts."""
    return {name: float(spec.parameters.get(name, spec.variables[name].start)) for name in NOISE_PARAMETERS}


def information_step(B: np.ndarray, G: np.ndarray, Q: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """One step of the bound's recursion in covariance form: B -> ((G B G^T + Q)^-1 + H^T R^-1 H)^-1, written as
    a Kalman update of the prediction (R a vector of variances)."""
    predicted = G @ B @ G.T + Q
    S = H @ predicted @ H.T + np.diag(R)
    K = np.linalg.solve(S, H @ predicted).T
    I_KH = np.eye(len(B)) - K @ H
    B = I_KH @ predicted @ I_KH.T + K @ np.diag(R) @ K.T  # Joseph form: symmetric, positive
    return 0.5 * (B + B.T)


def measurement_variances(x: np.ndarray, noise: dict) -> np.ndarray:
    """The resolvers' and speeds' noise in the joint coordinates [rad, rad, m, rad/s, rad/s, m/s]^2 (the estimator's
    measure(): quantisation uniform over one count plus angle_noise at the motors; the handle's through the rope).
    ``noise``: the estimator's resolver_counts_per_rev, angle_noise [rad] and speed_noise [rad/s]."""
    from shovelsim.machine import shovel_model_generated as model
    from shovelsim.machine.estimator_reference import D, P
    to_rad = 2.0 * math.pi / noise["resolver_counts_per_rev"]
    angle = to_rad ** 2 / 12.0 + noise["angle_noise"] ** 2
    speed = noise["speed_noise"] ** 2
    k, swing, crowd = D["hoist_ratio"], P["swing_ratio"], P["crowd_ratio"]
    rope = model.rope(P, x[:3], np.zeros(3))
    g2, g3 = rope[2], rope[3]
    return np.array([angle / swing ** 2, angle / (k * g2) ** 2, angle / crowd ** 2, speed / swing ** 2,
                     speed / (k * g2) ** 2 + g3 ** 2 * speed / (crowd * g2) ** 2, speed / crowd ** 2])


def _transition(x: np.ndarray, u: dict, mass: float, step: float, noise: dict) -> tuple[np.ndarray, np.ndarray]:
    """G (7 x 7) over ``step`` for y = (q, q', M [t]) and the process noise's density Qc (3 x 3, per second) at the
    true state x and payload ``mass`` [kg]."""
    from shovelsim.machine import estimator_reference as ref
    f0 = np.asarray(ref.f_method_ii(x, u, mass))
    F = np.empty((6, 6))
    for c in range(6):  # forward differences: the bound needs the sensitivities, not their last digits
        h = 1e-6 * max(1.0, abs(x[c]))
        xp = x.copy()
        xp[c] += h
        F[:, c] = (np.asarray(ref.f_method_ii(xp, u, mass)) - f0) / h
    dm = 1e-4 * max(mass, 1000.0)
    fm = (np.asarray(ref.f_method_ii(x, u, mass + dm)) - f0) / dm * TONNE
    augmented = np.zeros((7, 7))
    augmented[:6, :6], augmented[:6, 6] = F, fm
    Qd = ref.process_noise(x, u, 2, SAMPLE, mass, **{k: noise[k] for k in PROCESS_NOISE})
    return expm(augmented * step), Qd[3:, 3:] / SAMPLE


def _noise(Qc: np.ndarray, step: float) -> np.ndarray:
    """White acceleration of density Qc over ``step``, for (q, q', M): M has none."""
    Q = np.zeros((7, 7))
    Q[:3, :3], Q[:3, 3:6] = Qc * step ** 3 / 3, Qc * step ** 2 / 2
    Q[3:6, :3], Q[3:6, 3:6] = Qc * step ** 2 / 2, Qc * step
    return Q


def pass_bound(time: np.ndarray, columns: dict[str, np.ndarray], start: float, end: float, mass: float,
               noise: dict, step: float = STEP) -> float:
    """The payload's CRLB [kg] over [start, end] of a run's record (``columns``: RECORD's variables by (role,
    variable)), for a pass of true payload ``mass`` [kg], with the estimator's noise parameters (NOISE_PARAMETERS:
    its instance's values), from a prior uniform over its hypotheses' range 0..payload_max [kg]."""
    at = np.arange(start, end + 1e-9, step)
    if len(at) < 2:
        return math.nan
    values = {key: np.interp(at, time, np.asarray(series, dtype=float)) for key, series in columns.items()}
    states = np.column_stack([values[("plant", v)] for v in ("theta1", "theta2", "d3", "theta1_dot", "theta2_dot",
                                                             "d3_dot")])
    H = np.hstack([np.eye(6), np.zeros((6, 1))])
    per_step = step / SAMPLE  # measurements a step: their information adds up
    B = np.diag(np.append(measurement_variances(states[0], noise), (noise["payload_max"] / TONNE) ** 2 / 12.0))
    for k in range(1, len(at)):
        x = states[k - 1]
        u = {"swing": values[("drives", "swing_torque")][k - 1], "crowd": values[("drives", "crowd_torque")][k - 1],
             "tension": values[("plant", "rope_tension")][k - 1]}
        G, Qc = _transition(x, u, mass, step, noise)
        B = information_step(B, G, _noise(Qc, step), H, measurement_variances(states[k], noise) / per_step)
    return math.sqrt(B[6, 6]) * TONNE


def recorded(result) -> bool:
    """Whether the run's record has what the bound reads (RECORD) and a PayloadEstimator to take the noise from."""
    sc = result.scenario
    return all(role in sc.roles and sc.column(role, v) in result.columns for role, v in RECORD) and any(
        spec.path.stem == "PayloadEstimator" for spec in sc.fmus.values())


def measured_noise(result, start: float, end: float) -> float | None:
    """The load pin's tension noise as the processor measured it over [start, end] (its median there): the filtered
    tension's white equivalent, relative per sample; None where the record lacks it or it has no figure yet."""
    sc = result.scenario
    if "processor" not in sc.roles or sc.column("processor", MEASURED_NOISE) not in result.columns:
        return None
    window = (result.time >= start) & (result.time <= end)
    values = np.asarray(result.by_role("processor", MEASURED_NOISE), dtype=float)[window]
    figure = float(np.median(values)) if values.size else 0.0
    return figure if figure > 0.0 else None


def window_bound(result, start: float, end: float, mass: float, estimator: str) -> float:
    """The bound [kg] of a pass swung over [start, end] with true payload ``mass`` [kg] in ``result``, with the noise
    parameters of the estimator instance ``estimator``, but the load pin's noise as the processor measured it where
    the record has it (measured_noise: the filtered tension's white equivalent, the noise the pin really has; the
    estimator's tension_noise takes the filtered samples as independent)."""
    columns = {key: result.by_role(*key) for key in RECORD}
    noise = noise_of(result.scenario.fmus[estimator])
    measured = measured_noise(result, start, end)
    if measured is not None:
        noise["tension_noise"] = measured
    return pass_bound(result.time, columns, start, end, mass, noise)


def windows(result, rows: list[dict]) -> list[tuple[float, float, float, str] | None]:
    """Each pass's window for the bound: from its swing's start to the reported estimator's latch (else the swing's
    end), its true payload and the estimator whose noise parameters it takes; None for an empty pass."""
    sc = result.scenario
    reported = sc.raw["scenario"].get("reported")
    estimators = [n for n, spec in sc.fmus.items() if spec.path.stem == "PayloadEstimator"]
    name = reported if reported in estimators else estimators[0]
    out = []
    for row in rows:
        entry = row["estimates"].get(name, {})
        end = entry.get("detected_swing_end_s") or row["swing_end_s"]
        out.append((row["swing_start_s"], end, row["payload_true"], name) if row["payload_true"] > 0 else None)
    return out
