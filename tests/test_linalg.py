"""The estimator's C numerics (sources/lib/linalg.c) against numpy and scipy, through ctypes: the kernels over
LANES independent problems (sources/lib/lanes.h), each lane checked, and the scalar ones the process noise uses."""

from __future__ import annotations

import ctypes
import re
import subprocess

import numpy as np
import pytest
from scipy.linalg import expm

from shovelsim.codegen.build import SOURCES


LANES = int(re.search(r"#define LANES (\d+)", (SOURCES / "lib" / "lanes.h").read_text()).group(1))


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = tmp_path_factory.mktemp("linalg") / "liblinalg.so"
    subprocess.run(["gcc", "-std=c99", "-O3", "-fno-math-errno", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
                    "-DFMU_INTERNAL=", "-I", str(SOURCES), str(SOURCES / "lib" / "linalg.c"), "-o", str(so), "-lm"],
                   check=True)
    dll = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    dll.lanes_expm_second_order.argtypes = [ctypes.c_int, dp, dp, ctypes.c_double, ctypes.c_double, dp, dp]
    dll.lanes_expm_second_order.restype = ctypes.c_bool
    return dll


def ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def to_lanes(arrays):
    """LANES arrays of one shape as the kernels' [element][lane] layout."""
    assert len(arrays) == LANES
    return np.ascontiguousarray(np.stack([np.asarray(a, dtype=float).ravel() for a in arrays], axis=-1))


def from_lanes(a, shape):
    return [a[:, lane].reshape(shape) for lane in range(LANES)]


def expm_lanes(lib, lowers, dt, tol, fs=None):
    """The C kernel's expm(dt [[0, I], [a, b]]) for each lane's lower = [a b], and with fs phi1(dt F) dt f."""
    m = lowers[0].shape[0]
    e, v = np.zeros((4 * m * m, LANES)), np.zeros((2 * m, LANES))
    assert lib.lanes_expm_second_order(m, ptr(to_lanes(lowers)), None if fs is None else ptr(to_lanes(fs)), dt, tol,
                                       ptr(e), None if fs is None else ptr(v))
    return from_lanes(e, (2 * m, 2 * m)), from_lanes(v, (2 * m,))


def expm_second_order(lib, lower, dt, tol):
    """One problem's Phi, in lane 0, the other lanes holding smaller ones (the lanes share the degree and the
    scaling of the largest 1-norm)."""
    return expm_lanes(lib, [lower] + [lower * 0.5 ** k for k in range(1, LANES)], dt, tol)[0][0]


def expm_and_step(lib, lower, f, dt, tol):
    e, v = expm_lanes(lib, [lower] + [lower * 0.5 ** k for k in range(1, LANES)], dt, tol,
                      [f] + [f * k for k in range(1, LANES)])
    return e[0], v[0]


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
    from shovelsim.machine import estimator_reference as reference
    rng = np.random.default_rng(11)
    dt, worst, checked, batch = 0.01, 0.0, 0, []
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
        batch.append(F)
        checked += 1
        if len(batch) == LANES:  # each lane its own state and payload, as in the estimator's blocks
            for F, e in zip(batch, expm_lanes(lib, [F[3:] for F in batch], dt, 1e-12)[0]):
                ref = expm(F * dt)
                worst = max(worst, np.abs(e - ref).max() / np.abs(ref).max())
            batch = []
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


def test_lanes_cholesky_solve_and_log_determinant_each_lane_its_own(lib):
    """The update's S = L L^T lane by lane: each lane's factor, solve and log det against numpy; a lane that is not
    positive definite gets NaN, and only that lane."""
    dp = ctypes.POINTER(ctypes.c_double)
    for name, args in (("lanes_cholesky", [ctypes.c_int, dp, dp, dp]), ("lanes_log_det", [ctypes.c_int, dp, dp, dp]),
                       ("lanes_cholesky_solve", [ctypes.c_int, ctypes.c_int, dp, dp, dp])):
        getattr(lib, name).argtypes = args
    rng = np.random.default_rng(5)
    a = [g @ g.T + 0.5 * np.eye(7) for g in rng.normal(size=(LANES, 7, 7))]
    a[0] = a[0] * 1e-60  # det 1e-420: below the double range, the log det from the pivots
    a[2] = a[2].copy()
    a[2][3, 3] = -1.0  # not positive definite
    b = list(rng.normal(size=(LANES, 7, 6)))
    factor, det, logdet, x = np.zeros((49, LANES)), np.zeros(LANES), np.zeros(LANES), np.zeros((42, LANES))
    lib.lanes_cholesky(7, ptr(to_lanes(a)), ptr(factor), ptr(det))
    lib.lanes_log_det(7, ptr(factor), ptr(det), ptr(logdet))
    lib.lanes_cholesky_solve(7, 6, ptr(factor), ptr(to_lanes(b)), ptr(x))
    for lane, (l, xl) in enumerate(zip(from_lanes(factor, (7, 7)), from_lanes(x, (7, 6)))):
        if lane == 2:
            assert np.isnan(l[3:, 3]).all() and np.isnan(logdet[lane]) and np.isnan(xl).all()
            continue
        assert np.allclose(l, np.linalg.cholesky(a[lane]), rtol=1e-12, atol=1e-14 * np.abs(l).max())
        assert np.allclose(xl, np.linalg.solve(a[lane], b[lane]), rtol=1e-10, atol=1e-12 * np.abs(xl).max())
        assert logdet[lane] == pytest.approx(np.linalg.slogdet(a[lane])[1], rel=1e-12)


def test_forward_solve_and_symmetric_product(lib):
    """The estimator's update: W = L^-1 B with L lower triangular (scipy's triangular solve), and the product
    a b^T computed from its upper triangle when it is symmetric (numpy's product), lane by lane; and the scalar
    forward solve of the process noise's solves."""
    from scipy.linalg import solve_triangular
    dp = ctypes.POINTER(ctypes.c_double)
    lib.mat_forward_solve.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    lib.lanes_forward_solve.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    lib.lanes_mat_mul.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, dp, dp, dp]
    lib.lanes_mat_mul_bt_symmetric.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp]
    rng = np.random.default_rng(4)
    lower = [np.tril(rng.normal(size=(7, 7))) + 4 * np.eye(7) for _ in range(LANES)]
    b = list(rng.normal(size=(LANES, 7, 6)))
    w = np.zeros((42, LANES))
    lib.lanes_forward_solve(7, 6, ptr(to_lanes(lower)), ptr(to_lanes(b)), ptr(w))
    for l, bl, wl in zip(lower, b, from_lanes(w, (7, 6))):
        assert np.allclose(wl, solve_triangular(l, bl, lower=True), rtol=1e-12, atol=1e-14)
    w1 = np.zeros((7, 6))
    lib.mat_forward_solve(7, 6, ptr(np.ascontiguousarray(lower[0])), ptr(np.ascontiguousarray(b[0])), ptr(w1))
    assert np.allclose(w1, solve_triangular(lower[0], b[0], lower=True), rtol=1e-12, atol=1e-14)
    phi = list(rng.normal(size=(LANES, 6, 6)))
    p = [g @ g.T for g in rng.normal(size=(LANES, 6, 6))]
    t1, c = np.zeros((36, LANES)), np.full((36, LANES), np.nan)
    lib.lanes_mat_mul(6, 6, 6, ptr(to_lanes(phi)), ptr(to_lanes(p)), ptr(t1))
    lib.lanes_mat_mul_bt_symmetric(6, 6, ptr(t1), ptr(to_lanes(phi)), ptr(c))
    for ph, pl, cl in zip(phi, p, from_lanes(c, (6, 6))):
        assert np.allclose(cl, ph @ pl @ ph.T, rtol=1e-12) and np.array_equal(cl, cl.T)
