"""The payload estimator's filter step in numpy, written from docs/theory.md and docs/estimator.md
independently of the C FMU: its test oracle (tests/test_estimator.py) and, in ``make bench``, the
reference its cost is compared with.

One continuous-discrete EKF step for payload hypothesis M: with a covariance of its own, the dynamics linearised
at the state, x- = x + phi1(F dt) dt f(x) (the last column of scipy's expm of the augmented matrix) and Method III's
predicted tension T(x) + dT/dx (x- - x); sharing one, Ralston's third-order Runge-Kutta method over dt and the
tension at x-; Phi = scipy's expm(F dt) with F by Richardson-extrapolated central differences (not the generated partial
derivatives the FMU uses, nor its Taylor series for Phi), the exact white-noise-acceleration Qd plus the input
noise through A^-1 at a reference mass and the measured state, the Kalman update with the Joseph form (Method III:
the tension's row of H at the state before the prediction). SI units throughout.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from shovelsim import machine
from shovelsim.machine import shovel_model_generated as model

P = machine.model_parameters()
V = machine.load()
D = machine.fmu_defaults()
ACCEL_NOISE = (0.003, 0.001, 0.015)  # the FMU's accel_noise_swing, _handle, _crowd defaults [rad/s^2, rad/s^2, m/s^2]


def friction(w, coulomb, viscous, smoothing=0.5):
    """Smoothed Coulomb plus viscous friction at motor speed w [rad/s]: torque [N m]."""
    return coulomb * math.tanh(w / smoothing) + viscous * w


def swing_crowd_torques(qd, u):
    """Generalized forces of the swing and crowd drives less their friction [N m, N]."""
    return np.array([P["swing_ratio"] * (u["swing"] - friction(P["swing_ratio"] * qd[0], D["swing_coulomb"], D["swing_viscous"])),
                     0.0,
                     P["crowd_ratio"] * (u["crowd"] - friction(P["crowd_ratio"] * qd[2], D["crowd_coulomb"], D["crowd_viscous"]))])


def f_method_ii(x, u, M):
    """Method II: A q'' + h = tau, tau from swing, crowd and the measured rope tension u["tension"] [N]."""
    q, qd = x[:3], x[3:]
    A = np.array(model.mass_matrix(P, q, M)).reshape(3, 3)
    h = np.array(model.bias(P, q, qd, M))
    grad = np.array(model.rope(P, q, qd)[1:4])
    qdd = np.linalg.solve(A, swing_crowd_torques(qd, u) - h - u["tension"] * grad)
    return np.concatenate([qd, qdd])


def method_iii(x, u, M):
    """Method III: the hoist drive's torque u["hoist"] [N m] through the drum (inertia J_h, friction f_h) on the
    rope, A q'' + h = tau - k grad (T_h - f_h - J_h k (grad . q'' + curvature)); returns (x', rope tension)."""
    q, qd = x[:3], x[3:]
    k, jh = D["hoist_ratio"], D["hoist_inertia"]
    rope = model.rope(P, q, qd)
    grad, curvature = np.array(rope[1:4]), rope[4]
    fh = friction(-k * grad @ qd, D["hoist_coulomb"], D["hoist_viscous"])
    A = np.array(model.mass_matrix(P, q, M)).reshape(3, 3) + jh * k * k * np.outer(grad, grad)
    rhs = (swing_crowd_torques(qd, u) - np.array(model.bias(P, q, qd, M)) - k * grad * (u["hoist"] - fh)
           - jh * k * k * grad * curvature)
    qdd = np.linalg.solve(A, rhs)
    return np.concatenate([qd, qdd]), k * (u["hoist"] - fh + jh * k * (grad @ qdd + curvature))


def f_method_iii(x, u, M):
    return method_iii(x, u, M)[0]


def jacobian(f, x):
    """df/dx by Richardson-extrapolated central differences (error ~1e-10 relative)."""
    columns = []
    for c in range(len(x)):
        def central(e):
            xp, xm = x.copy(), x.copy()
            xp[c] += e
            xm[c] -= e
            return (np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * e)
        e = 1e-4 * max(1.0, abs(x[c]))
        columns.append((4 * central(e / 2) - central(e)) / 3)
    return np.array(columns).T


def rk3(f, x, u, M, dt):
    """x(t + dt) by Ralston's third-order Runge-Kutta method for x' = f(x, u, M) (the FMU's prediction)."""
    k1 = f(x, u, M)
    k2 = f(x + dt / 2 * k1, u, M)
    k3 = f(x + 3 * dt / 4 * k2, u, M)
    return x + dt / 9 * (2 * k1 + 3 * k2 + 4 * k3)


def linearised_step(F, f0, x, dt):
    """x(t + dt) of the dynamics linearised at x, y' = f0 + F (y - x) with f0 = f(x) and F = df/dx there:
    x + phi1(F dt) dt f0, from the matrix exponential of the augmented system [[F, f0], [0, 0]] dt (the FMU's
    prediction for a filter with its own covariance)."""
    n = len(x)
    augmented = np.zeros((n + 1, n + 1))
    augmented[:n, :n], augmented[:n, n] = F, f0
    return x + expm(augmented * dt)[:n, n]


def rk4(f, x, u, M, dt):
    """x(t + dt) by the classical fourth-order Runge-Kutta method (what the prediction was: its test compares)."""
    k1 = f(x, u, M)
    k2 = f(x + dt / 2 * k1, u, M)
    k3 = f(x + dt / 2 * k2, u, M)
    k4 = f(x + dt * k3, u, M)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def dynamics_of(method):
    return f_method_ii if method == 2 else f_method_iii


def process_noise(z, u, method, dt, reference_mass, hoist_gain=0.0, tension_noise=0.035, current_noise=5.0,
                  friction_uncertainty=0.5, friction_time=5.0):
    """Qd over dt, the same for every filter: white acceleration (ACCEL_NOISE) plus the input noise through A at
    reference_mass (the bank's middle hypothesis) and the measured state z[:6]. hoist_gain: d torque / d current
    of the hoist [N m/A]. The swing and crowd torque inputs' noise has the current's and their friction's:
    friction_uncertainty (relative) of the model's friction, persisting friction_time [s] (density
    2 sigma^2 tau, per sample / dt)."""
    measured = np.asarray(z[:6], dtype=float)
    A = np.array(model.mass_matrix(P, measured[:3], reference_mass)).reshape(3, 3)
    grad = np.array(model.rope(P, measured[:3], measured[3:])[1:4])
    qd, k = measured[3:], D["hoist_ratio"]
    persist = 2.0 * friction_time / dt * friction_uncertainty ** 2

    def torque_sigma(gain, drive_friction):
        return math.sqrt((gain * current_noise) ** 2 + persist * drive_friction ** 2)

    inputs = [(np.array([P["swing_ratio"], 0, 0]), torque_sigma(D["swing.motors"] * V["swing.torque_constant"], friction(
                  P["swing_ratio"] * qd[0], D["swing_coulomb"], D["swing_viscous"]))),
              (np.array([0, 0, P["crowd_ratio"]]), torque_sigma(D["crowd.motors"] * V["crowd.torque_constant"], friction(
                  P["crowd_ratio"] * qd[2], D["crowd_coulomb"], D["crowd_viscous"])))]
    if method == 2:
        inputs.append((-grad, tension_noise * u["tension"]))
    else:  # the drum's inertia on the rope, and the hoist current's noise
        A = A + D["hoist_inertia"] * k ** 2 * np.outer(grad, grad)
        inputs.append((-k * grad, hoist_gain * current_noise))  # the hoist's friction not inflated
    Qc = np.diag(np.square(ACCEL_NOISE))
    for force, sigma in inputs:
        b = np.linalg.solve(A, force)
        Qc = Qc + sigma ** 2 * dt * np.outer(b, b)
    return np.block([[Qc * dt ** 3 / 3, Qc * dt ** 2 / 2], [Qc * dt ** 2 / 2, Qc * dt]])


def linearised(x, u, M, method, dt, with_step=False):
    """Phi = expm(F dt) and H at x (Method III: the tension's row, at the state before the prediction); with_step:
    also the linearised dynamics' x(t + dt) (linearised_step)."""
    F = jacobian(lambda y: dynamics_of(method)(y, u, M), x)
    H = np.eye(6)
    if method == 3:
        H = np.vstack([H, jacobian(lambda y: [method_iii(y, u, M)[1]], x)])
    if with_step:
        return expm(F * dt), H, linearised_step(F, np.asarray(dynamics_of(method)(x, u, M)), x, dt)
    return expm(F * dt), H


def predicted_measurement(x_pred, u, M, method):
    return x_pred if method == 2 else np.append(x_pred, method_iii(x_pred, u, M)[1])


def kalman_update(x_pred, P_pred, H, hx, z, R):
    """The update with the Joseph form; returns (x, P, log-likelihood)."""
    S = H @ P_pred @ H.T + np.diag(R)
    r = z - hx
    K = P_pred @ H.T @ np.linalg.inv(S)
    IKH = np.eye(len(x_pred)) - K @ H
    P_new = IKH @ P_pred @ IKH.T + K @ np.diag(R) @ K.T
    loglik = -0.5 * (r @ np.linalg.solve(S, r) + np.linalg.slogdet(S)[1] + len(r) * math.log(2 * math.pi))
    return x_pred + K @ r, P_new, loglik


def cdekf_step(x, Pcov, z, R, u, M, method, dt, reference_mass, **noise):
    """One predict-update of the filter for payload M [kg] with its own covariance (the FMU's covariance_groups =
    n_filters) from state x, covariance Pcov to measurement z (q, q', and for Method III the rope tension) with noise
    variances R; the process noise as process_noise (its keywords in noise). Returns (x, P, log-likelihood)."""
    Phi, H, x_pred = linearised(x, u, M, method, dt, with_step=True)
    P_pred = Phi @ Pcov @ Phi.T + process_noise(z, u, method, dt, reference_mass, **noise)
    hx = x_pred if method == 2 else np.append(x_pred, method_iii(x, u, M)[1] + H[6] @ (x_pred - x))
    return kalman_update(x_pred, P_pred, H, hx, z, R)


def shared_bank_step(states, Pcov, z, R, u, hypotheses, reference, method, dt, reference_mass, **noise):
    """One predict-update of a bank sharing one covariance (the FMU's covariance_groups = 1): Pcov propagated with Phi
    and H of filter `reference` (its state and payload), one gain, every filter's own prediction and
    innovation. Returns (states, P, log-likelihoods)."""
    Phi, H = linearised(states[reference], u, hypotheses[reference], method, dt)
    P_pred = Phi @ Pcov @ Phi.T + process_noise(z, u, method, dt, reference_mass, **noise)
    updated, logliks, P_new = [], [], None
    for x, M in zip(states, hypotheses):
        x_pred = rk3(dynamics_of(method), x, u, M, dt)
        x_new, P_new, loglik = kalman_update(x_pred, P_pred, H, predicted_measurement(x_pred, u, M, method), z, R)
        updated.append(x_new)
        logliks.append(loglik)
    return updated, P_new, logliks
