"""The estimator's C numerics (sources/lib/linalg.c) against numpy and scipy, through ctypes."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest
from scipy.linalg import expm

from shovelsim.codegen.build import SOURCES


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = tmp_path_factory.mktemp("linalg") / "liblinalg.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-DFMU_INTERNAL=",
                    "-I", str(SOURCES), str(SOURCES / "lib" / "linalg.c"), "-o", str(so), "-lm"], check=True)
    dll = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    dll.mat_expm_second_order.argtypes = [ctypes.c_int, dp, dp, ctypes.c_double, ctypes.c_double, dp, dp]
    dll.mat_expm_second_order.restype = ctypes.c_bool
    return dll


def ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def expm_second_order(lib, lower, dt, tol):
    """The C kernel's expm(dt [[0, I], [a, b]]) from lower = [a b]."""
    m = lower.shape[0]
    e = np.zeros((2 * m, 2 * m))
    assert lib.mat_expm_second_order(m, ptr(np.ascontiguousarray(lower, dtype=float)), None, dt, tol, ptr(e), None)
    return e


def expm_and_step(lib, lower, f, dt, tol):
    """The C kernel's expm(dt F) and phi1(dt F) dt f, the step of x' = F x + f over dt from 0."""
    m = lower.shape[0]
    e, v = np.zeros((2 * m, 2 * m)), np.zeros(2 * m)
    assert lib.mat_expm_second_order(m, ptr(np.ascontiguousarray(lower, dtype=float)),
                                     ptr(np.ascontiguousarray(f, dtype=float)), dt, tol, ptr(e), ptr(v))
    return e, v


def first_order_form(lower):
    m = lower.shape[0]
    return np.block([[np.zeros((m, m)), np.eye(m)], [lower]])


@pytest.mark.parametrize("norm", [1e-4, 0.01, 0.05, 0.3, 0.5, 0.51, 2.0, 40.0])
@pytest.mark.parametrize("tol", [1e-6, 1e-10, 1e-13])
def test_second_order_expm_meets_its_tolerance_against_scipy(lib, norm, tol):
    """The estimator's Phi: Taylor to the degree the tolerance needs, with squaring above a 1-norm of 1/2; its
    error against scipy's expm is within the tolerance (plus the rounding) at every 1-norm and tolerance, and
    a looser tolerance is a lower degree, so the error grows with it (the series is not summed to the end)."""
    rng = np.random.default_rng(int(norm * 1e4))
    lower = rng.normal(size=(3, 6))
    F = first_order_form(lower)
    dt = norm / np.abs(F).sum(axis=0).max()  # the 1-norm of dt F is norm
    ref = expm(F * dt)
    error = np.abs(expm_second_order(lib, lower, dt, tol) - ref).max() / np.abs(ref).max()
    rounding = 1e-15 * max(1.0, norm) ** 2
    assert error <= tol + rounding
    if norm >= 0.01 and tol == 1e-13:
        assert np.abs(expm_second_order(lib, lower, dt, 1e-6) - ref).max() / np.abs(ref).max() > 10 * error


@pytest.mark.parametrize("norm", [1e-4, 0.05, 0.3, 0.51, 2.0, 40.0])
def test_the_linearised_step_is_the_augmented_matrix_exponentials_last_column(lib, norm):
    """With f, the kernel also returns phi1(dt F) dt f: against scipy, the last column of expm(dt [[F, f], [0, 0]])
    (the exact step of x' = F x + f), with and without squarings, to the tolerance; and Phi as without f."""
    rng = np.random.default_rng(int(norm * 1e4) + 1)
    lower, f = rng.normal(size=(3, 6)), rng.normal(size=6)
    F = first_order_form(lower)
    dt = norm / np.abs(F).sum(axis=0).max()
    augmented = np.zeros((7, 7))
    augmented[:6, :6], augmented[:6, 6] = F, f
    ref = expm(augmented * dt)[:6, 6]
    e, v = expm_and_step(lib, lower, f, dt, 1e-12)
    assert np.abs(v - ref).max() <= (1e-12 + 1e-15 * max(1.0, norm) ** 2) * np.abs(ref).max()
    assert np.abs(e - expm(F * dt)).max() <= (1e-12 + 1e-15 * max(1.0, norm) ** 2) * np.abs(expm(F * dt)).max()


def test_second_order_expm_of_a_stiff_shovel_like_jacobian(lib):
    """F dt of the CDEKF, [[0, I], [K, D]] dt with stiff and slow parts (1-norm 9.0: five squarings)."""
    lower = np.array([[0, 0, 0, -0.05, 0, 0], [0, -40.0, 3.0, 0, -2.0, 0.1], [0, 2.0, -900.0, 0, 0.3, -60.0]])
    ref = expm(first_order_form(lower) * 0.01)
    assert np.allclose(expm_second_order(lib, lower, 0.01, 1e-13), ref, rtol=1e-12, atol=1e-14)


def test_second_order_expm_over_the_estimators_operating_range(lib):
    """Phi = expm(F dt) at the estimator's own F (Methods II and III, the numpy reference's Jacobian by
    differences) over the operating range: swing angles -1..2 rad, handle 0..0.6 rad, crowd 9..13 m, speeds up
    to 0.4 rad/s and 0.5 m/s, payloads 0..150 t, rope tensions 0.8..2.5 MN, dt = 10 ms (1-norms 0.01..0.3)."""
    from shovelsim.qa import estimator_reference as reference
    rng = np.random.default_rng(11)
    dt, worst, checked = 0.01, 0.0, 0
    while checked < 200:
        method = 2 + checked % 2
        f = reference.f_method_ii if method == 2 else reference.f_method_iii
        x = np.array([rng.uniform(-1, 2), rng.uniform(0.0, 0.6), rng.uniform(9, 13),
                      rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5)])
        u = {"swing": 3.0e4, "crowd": 2.0e3, "tension": rng.uniform(0.8e6, 2.5e6), "hoist": 2.0e4}
        M = rng.uniform(0.0, 150e3)
        try:
            F = reference.jacobian(lambda y: f(y, u, M), x)
        except ValueError:  # outside the linkage's reach
            continue
        ref = expm(F * dt)
        worst = max(worst, np.abs(expm_second_order(lib, F[3:], dt, 1e-12) - ref).max() / np.abs(ref).max())
        checked += 1
    assert worst <= 1e-12


def test_cholesky_solve_and_log_determinant(lib):
    dp = ctypes.POINTER(ctypes.c_double)
    lib.mat_cholesky.argtypes = [ctypes.c_int, dp, dp, dp]
    lib.mat_cholesky.restype = ctypes.c_bool
    lib.mat_cholesky_solve.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    rng = np.random.default_rng(3)
    g = rng.normal(size=(7, 7))
    a = np.ascontiguousarray(g @ g.T + 0.5 * np.eye(7))
    b = np.ascontiguousarray(rng.normal(size=(7, 6)))
    factor, x, logdet = np.zeros((7, 7)), np.zeros((7, 6)), ctypes.c_double()
    assert lib.mat_cholesky(7, ptr(a), ptr(factor), ctypes.byref(logdet))
    assert np.allclose(factor, np.linalg.cholesky(a), rtol=1e-12, atol=1e-14)
    lib.mat_cholesky_solve(7, 6, ptr(factor), ptr(b), ptr(x))
    assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-11)
    assert logdet.value == pytest.approx(np.linalg.slogdet(a)[1], rel=1e-12)
    a[3, 3] = -1.0  # not positive definite
    assert not lib.mat_cholesky(7, ptr(a), ptr(factor), None)


def test_forward_solve_and_symmetric_product(lib):
    """The estimator's update: W = L^-1 B with L lower triangular (scipy's triangular solve), and the product
    a b^T computed from its upper triangle when it is symmetric (numpy's product)."""
    from scipy.linalg import solve_triangular
    dp = ctypes.POINTER(ctypes.c_double)
    lib.mat_forward_solve.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    lib.mat_mul_bt_symmetric.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    rng = np.random.default_rng(4)
    lower = np.ascontiguousarray(np.tril(rng.normal(size=(7, 7))) + 4 * np.eye(7))
    b = np.ascontiguousarray(rng.normal(size=(7, 6)))
    w = np.zeros((7, 6))
    lib.mat_forward_solve(7, 6, ptr(lower), ptr(b), ptr(w))
    assert np.allclose(w, solve_triangular(lower, b, lower=True), rtol=1e-12, atol=1e-14)
    phi, p = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))
    p = p @ p.T
    t1 = np.ascontiguousarray(phi @ p)
    c = np.full((6, 6), np.nan)
    lib.mat_mul_bt_symmetric(6, 6, ptr(t1), ptr(np.ascontiguousarray(phi)), ptr(c))
    assert np.allclose(c, phi @ p @ phi.T, rtol=1e-12) and np.array_equal(c, c.T)
