"""The FMI step contract of every FMU, C and Exudyn, FMI 2 and 3, in one table: a step the FMU cannot take
(negative, zero, NaN, Inf, huge, not from its time) and inputs it cannot use (NaN, Inf, 1e30) give an error
status with a logged reason, or OK with finite outputs, each within seconds; and an FMU state restored into a
fresh instance gives the saved instance's outputs at once (docs/architecture.md, "What the tools promise")."""

from __future__ import annotations

import math
import time

import pytest

from shovelsim.codegen import build
from shovelsim.sim.fmu import Fmu, FmuError, kind

FMUS = [*build.C_FMUS, "ShovelPlantExudyn"]
VERSIONS = (2, 3)
RETURNS_WITHIN = 5.0  # [s] a refused or accepted call returns; a hang fails here, long before any timeout


def step_size(fmu: Fmu) -> float:
    """The FMU's own communication step (its default experiment's, else the 10 ms of the slow FMUs)."""
    experiment = fmu.model_description.defaultExperiment
    return float(experiment.stepSize) if experiment is not None and experiment.stepSize else 0.01


def outputs(fmu: Fmu) -> dict[str, float]:
    names = [v.name for v in fmu.variables.values() if v.causality == "output" and kind(v) == "Real"
             and not v.dimensions]
    return dict(zip(names, fmu.get_values("Real", [fmu.variables[n].valueReference for n in names])))


def open_fmu(name: str, version: int) -> Fmu:
    return Fmu(build.fmu_path(name, version), logging=True)


def refused_or_finite(fmu: Fmu, call) -> str:
    """Run ``call``: "refused" (an FmuError whose message carries the FMU's logged reason) or "ok" with every
    Real output finite; the call returns within RETURNS_WITHIN."""
    started = time.perf_counter()
    try:
        call()
        verdict = "ok"
    except FmuError as err:
        text = str(err)
        # the reason reaches the importer's log (a C FMU or pythonfmu3) or standard error (pythonfmu, FMI 2)
        assert "failed" in text
        verdict = "refused"
    assert time.perf_counter() - started < RETURNS_WITHIN
    if verdict == "ok":
        bad = {n: x for n, x in outputs(fmu).items() if not math.isfinite(x)}
        assert not bad, f"OK with non-finite outputs {bad}"
    return verdict


STEPS = {"negative": (0.0, -1.0), "zero": (0.0, 0.0), "nan": (0.0, math.nan), "inf": (0.0, math.inf),
         "from another time": (1.0, 0.01), "nan time": (math.nan, 0.01)}


@pytest.mark.parametrize("case", STEPS)
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", FMUS)
def test_a_step_the_fmu_cannot_take_is_refused_with_a_reason(name, version, case, capfd):
    t, h = STEPS[case]
    with open_fmu(name, version) as fmu:
        assert refused_or_finite(fmu, lambda: fmu.step_from(t, h)) == "refused"
        logged = " ".join(fmu.log) + capfd.readouterr().err
        assert "DoStep" in logged  # which call refused, and why (the messages name the call first)


@pytest.mark.parametrize("h", [1e9, 3600.0])
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", FMUS)
def test_a_huge_step_returns_at_once_refused_or_with_finite_outputs(name, version, h):
    with open_fmu(name, version) as fmu:
        refused_or_finite(fmu, lambda: fmu.step(h))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e30, -1e30])
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", FMUS)
def test_inputs_it_cannot_use_give_an_error_or_finite_outputs(name, version, value):
    with open_fmu(name, version) as fmu:
        inputs = [v for v in fmu.variables.values() if v.causality == "input" and kind(v) == "Real"]
        h = step_size(fmu)

        def steps():
            fmu.set_values("Real", [v.valueReference for v in inputs], [value] * len(inputs))
            for _ in range(5):
                fmu.step(h)
        refused_or_finite(fmu, steps)


@pytest.mark.parametrize("name", ["ShovelPlantRigid", "ShovelDrives", "ShovelPlantExudyn"])
def test_each_huge_input_alone_gives_an_error_or_finite_outputs(name):
    for value in (1e30, -1e30):
        probe = open_fmu(name, 2)
        inputs = [v.name for v in probe.variables.values() if v.causality == "input" and kind(probe.variables[v.name]) == "Real"]
        probe.close()
        for variable in inputs:
            with open_fmu(name, 2) as fmu:
                def steps():
                    fmu.set(**{variable: value})
                    for _ in range(3):
                        fmu.step(step_size(fmu))
                refused_or_finite(fmu, steps)


def _state_calls(fmu: Fmu):
    s = fmu.slave
    if fmu.fmi_version == 2:
        return s.getFMUstate, s.serializeFMUstate, s.deSerializeFMUstate, s.setFMUstate
    return s.getFMUState, s.serializeFMUState, s.deserializeFMUState, s.setFMUState


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", FMUS)
def test_a_restored_state_gives_the_saved_instances_outputs_at_once(name, version):
    with open_fmu(name, version) as saved, open_fmu(name, version) as fresh:
        h = step_size(saved)
        for _ in range(int(round(0.3 / h))):
            saved.step(h)
        get, serialize, _, _ = _state_calls(saved)
        data = serialize(get())
        _, _, deserialize, restore = _state_calls(fresh)
        restore(deserialize(data))
        fresh.time = saved.time
        assert outputs(fresh) == outputs(saved)
        saved.step(h)
        fresh.step(h)
        assert outputs(fresh) == outputs(saved)


@pytest.mark.parametrize("version", VERSIONS)
def test_the_exudyn_plant_restored_into_an_instance_not_yet_initialised_gives_the_saved_outputs(version):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    with open_fmu("ShovelPlantExudyn", version) as saved:
        for _ in range(300):
            saved.step(0.001)
        get, serialize, _, _ = _state_calls(saved)
        data = serialize(get())
        expected = outputs(saved)
        md = read_model_description(str(saved.path))
        cls = FMU2Slave if version == 2 else FMU3Slave
        fresh = cls(guid=md.guid, unzipDirectory=saved.unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="fresh")
        fresh.instantiate()
        try:
            if version == 2:
                fresh.setFMUstate(fresh.deSerializeFMUstate(data))
                values = fresh.getReal([saved.variables[n].valueReference for n in expected])
            else:
                fresh.setFMUState(fresh.deserializeFMUState(data))
                values = fresh.getFloat64([saved.variables[n].valueReference for n in expected])
            assert dict(zip(expected, values)) == expected
        finally:
            fresh.freeInstance()
