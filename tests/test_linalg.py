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
    dll.mat_expm.argtypes = [ctypes.c_int, dp, dp]
    dll.mat_expm.restype = ctypes.c_bool
    dll.mat_solve.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp, dp]
    dll.mat_solve.restype = ctypes.c_bool
    return dll


def ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


@pytest.mark.parametrize("scale", [1e-3, 0.1, 1.0, 10.0, 300.0])
def test_expm_matches_scipy(lib, scale):
    rng = np.random.default_rng(int(scale * 1000))
    for n in (1, 2, 6):
        a = np.ascontiguousarray(rng.normal(size=(n, n)) * scale / n)
        e = np.zeros((n, n))
        assert lib.mat_expm(n, ptr(a), ptr(e))
        ref = expm(a)
        assert np.allclose(e, ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())


def test_expm_of_a_shovel_like_jacobian(lib):
    # F dt of the CDEKF: [[0, I], [K, D]] dt with stiff and slow parts
    F = np.zeros((6, 6))
    F[:3, 3:] = np.eye(3)
    F[3:, :3] = [[0, 0, 0], [0, -40.0, 3.0], [0, 2.0, -900.0]]
    F[3:, 3:] = [[-0.05, 0, 0], [0, -2.0, 0.1], [0, 0.3, -60.0]]
    a = np.ascontiguousarray(F * 0.01)
    e = np.zeros((6, 6))
    assert lib.mat_expm(6, ptr(a), ptr(e))
    assert np.allclose(e, expm(a), rtol=1e-12, atol=1e-14)


def test_solve_and_log_determinant(lib):
    rng = np.random.default_rng(2)
    a = rng.normal(size=(6, 6)) + 6 * np.eye(6)
    b = rng.normal(size=(6, 2))
    x, logdet = np.zeros((6, 2)), ctypes.c_double()
    assert lib.mat_solve(6, 2, ptr(np.ascontiguousarray(a)), ptr(np.ascontiguousarray(b)), ptr(x), ctypes.byref(logdet))
    assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-12)
    assert logdet.value == pytest.approx(np.linalg.slogdet(a)[1], rel=1e-12)


@pytest.mark.parametrize("norm", [0.01, 0.0149, 0.016, 0.25, 0.26, 0.95, 0.96, 2.09, 2.1, 5.3, 5.4, 40.0])
def test_expm_of_every_pade_degree_matches_scipy_to_the_rounding(lib, norm):
    """Degrees 3, 5, 7, 9 and 13 with squaring, each side of the 1-norm bounds that choose them (Higham 2005);
    the estimator's F dt has 1-norms of 0.01..0.5 over its operating range (degrees 3..7)."""
    rng = np.random.default_rng(int(norm * 1000))
    a = rng.normal(size=(6, 6))
    a = np.ascontiguousarray(a * norm / np.abs(a).sum(axis=0).max())
    e = np.zeros((6, 6))
    assert lib.mat_expm(6, ptr(a), ptr(e))
    ref = expm(a)
    assert np.abs(e - ref).max() <= 1e-14 * max(1.0, np.abs(ref).max()) * max(1.0, norm)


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
