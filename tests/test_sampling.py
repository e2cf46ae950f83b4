"""Sampled FMUs (Operator, LoadPinProcessor, PayloadEstimator) run their own sample period inside: a host
that steps them at 1 ms, 10 ms or 20 ms gets the same samples.

The oracle: each FMU alone, fed the input signals it sees in the closed loop (recorded from the rigid
truck-loading scenario) held over 20 ms, so that every step size sees the same input at every sample
instant; its outputs at every 20 ms must then be identical, bit for bit, whatever the step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shovelsim.sim import master
from shovelsim.sim import scenario
from shovelsim.sim.fmu import Fmu

HOLD = 0.02  # [s] the inputs' hold: the longest step tried
STOP = 24.0  # [s] the first dig, the loaded swing, the dump


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    base = scenario.load(scenario.default_scenario())
    sources = sorted({f"{c.source}.{c.output}" for c in base.connections})
    path = tmp_path_factory.mktemp("sampling") / "record.toml"
    path.write_text(f'extends = "{scenario.default_scenario()}"\n[scenario]\nname = "sampling"\nstop_time = {STOP}\n'
                    f"[record]\nvariables = {sources!r}\n".replace("'", '"'))
    sc = scenario.load(path)
    return sc, master.run(sc, progress=False)


def _run_alone(sc, result, instance: str, step: float) -> dict[str, np.ndarray]:
    spec = sc.fmus[instance]
    feeds = [(c.input, result[f"{c.source}.{c.output}"]) for c in sc.connections if c.target == instance]
    outputs = [name for name, v in spec.variables.items() if v.causality == "output"]
    index = {round(t, 6): k for k, t in enumerate(result.time)}
    grid = [k * HOLD for k in range(int(round(STOP / HOLD)))]
    out = {name: [] for name in outputs}
    with Fmu(spec.path, parameters=dict(spec.parameters)) as fmu:
        t, n_steps = 0.0, int(round(HOLD / step))
        for t_hold in grid:
            k = index[round(t_hold, 6)]
            fmu.set(**{name: (bool(values[k]) if spec.variables[name].type == "Boolean" else
                              int(values[k]) if spec.variables[name].type in ("Integer", "Int32") else float(values[k]))
                       for name, values in feeds})
            for _ in range(n_steps):
                fmu.step(step)
                t += step
            for name, value in zip(outputs, fmu.get(*outputs)):
                out[name].append(value)
    return {name: np.array(v, dtype=float) for name, v in out.items()}


@pytest.mark.parametrize("instance", ["operator", "processor", "method_ii"])
def test_the_same_samples_at_1_10_and_20_ms_steps(loop, instance):
    sc, result = loop
    runs = {step: _run_alone(sc, result, instance, step) for step in (0.001, 0.01, 0.02)}
    reference = runs[0.01]
    moving = [name for name, values in reference.items() if np.ptp(values[np.isfinite(values)]) > 0]
    assert len(moving) >= 3, moving  # the FMU does something in these 24 s
    for step in (0.001, 0.02):
        for name in reference:
            assert np.array_equal(runs[step][name], reference[name], equal_nan=True), (instance, step, name)
    assert not math.isnan(float(reference[moving[0]][-1]))
