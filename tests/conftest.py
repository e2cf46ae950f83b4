"""Shared fixtures: the built FMUs (built once if missing), and small helpers."""

from __future__ import annotations

import math

import pytest

from shovelsim.codegen import build
from shovelsim.sim.fmu import Fmu

PSI1 = math.radians(33.496)
PSI2 = math.radians(15.0)
PHI = PSI1 - PSI2


@pytest.fixture(scope="session", autouse=True)
def fmus_built():
    missing = [n for n in build.C_FMUS for v in (2, 3) if not build.fmu_path(n, v).exists()]
    if missing:
        assert build.main([]) == 0
    return {(n, v): build.fmu_path(n, v) for n in build.C_FMUS for v in (2, 3)}


def fmu(name: str, version: int = 2, **parameters) -> Fmu:
    return Fmu(build.fmu_path(name, version), parameters=parameters)


def vm_from_bridge(bridge, current_min=4e-3, current_max=20e-3, span=0.02, excitation=10.0, resistance=250.0):
    """Hand-written inverse of stage I: bridge output [V/V] to input voltage [V]."""
    return (current_min + (current_max - current_min) * bridge * excitation / span) * resistance
