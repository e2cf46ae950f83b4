"""The shared FMI glue, on both load-pin FMUs and both FMI versions: exports, validation,
state machine, NULL pointers, FMU state, independence of instances, sources that rebuild."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import fmpy
import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from shovelsim.codegen import build
from shovelsim.codegen import fmi_interface
from shovelsim.sim.fmu import Fmu, FmuError, _fmi2_callbacks

from conftest import fmu

ALL = [(n, v) for n in build.C_FMUS for v in (2, 3)]
HEADERS = Path(fmpy.__file__).parent / "c-code"


def api_functions(version: int) -> set[str]:
    text = (HEADERS / f"fmi{version}Functions.h").read_text()
    return set(re.findall(rf"FMI{version}_Export\s+fmi{version}\w+TYPE\s+(fmi{version}\w+);", text))


def exported(so: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


@pytest.mark.parametrize("name,version", ALL)
def test_exports_every_fmi_function_and_nothing_else(name, version):
    so = build.binary(build.BUILD / name / f"fmi{version}", name, version)
    expected = api_functions(version)
    assert len(expected) == (44 if version == 2 else 75)
    assert exported(so) == expected


@pytest.mark.parametrize("name,version", ALL)
def test_fmpy_validate_finds_no_problem(name, version):
    assert validate_fmu(str(build.fmu_path(name, version))) == []


def test_generated_docs_are_current():
    for name in build.C_FMUS:
        iface = fmi_interface.load(build.SOURCES / name / "interface.toml")
        committed = (build.DOCS / f"{name}.md").read_text()
        assert committed == fmi_interface.markdown(iface), f"docs/interfaces/{name}.md is stale: run make fmus"


def test_model_description_carries_units_and_display_units():
    md = fmpy.read_model_description(str(build.fmu_path("LoadPinSensor", 3)))
    units = {u.name: {d.name: d.factor for d in u.displayUnits} for u in md.unitDefinitions}
    assert units["rad"]["deg"] == pytest.approx(57.29577951308232)
    assert units["A"]["mA"] == 1e3 and units["V/V"]["mV/V"] == 1e3
    var = {v.name: v for v in md.modelVariables}
    assert var["mount_angle"].unit == "rad" and var["mount_angle"].displayUnit == "deg"


# Real variables whose values have no single unit: documented in their description.
MIXED_UNITS = {"PayloadEstimator": {"state"}}  # (q, q'): rad, rad, m, rad/s, rad/s, m/s


@pytest.mark.parametrize("name,version", ALL + [("ShovelPlantExudyn", 2), ("ShovelPlantExudyn", 3)])
def test_every_real_variable_declares_a_unit_that_the_model_description_defines(name, version):
    md = fmpy.read_model_description(str(build.fmu_path(name, version)), validate=False)
    defined = {u.name for u in md.unitDefinitions}
    reals = [v for v in md.modelVariables if v.type in ("Real", "Float64") and v.causality != "independent"]
    allowed = MIXED_UNITS.get(name, set())
    missing = [v.name for v in reals if not v.unit and v.name.split("[")[0] not in allowed]
    assert missing == [], f"{name} FMI {version}: Real variables without a unit: {missing}"
    assert {v.unit for v in reals if v.unit} <= defined


def test_the_estimator_declares_the_plant_model_parameters_by_including_the_plants_declaration():
    plant = {v.name: v for v in fmi_interface.load(build.SOURCES / "ShovelPlantRigid" / "interface.toml").variables}
    estimator = {v.name: v for v in fmi_interface.load(build.SOURCES / "PayloadEstimator" / "interface.toml").variables}
    shared = [name for name in plant if name in estimator and plant[name].causality == "parameter"]
    assert len(shared) >= 29
    for name in shared:  # one declaration: unit, start, bounds equal; the estimator says it is its model
        a, b = plant[name], estimator[name]
        assert (a.unit, a.start, a.min, a.max) == (b.unit, b.start, b.min, b.max), name
        assert b.description == "Estimator model: " + a.description
    assert plant["house_inertia"].min > 0 and plant["dipper_mass"].min > 0


def test_required_inputs_and_connector_groups_reach_both_model_descriptions():
    from shovelsim.sim.scenario import fmu_annotations
    declared = {g.name: g.members for g in fmi_interface.load(build.SOURCES / "ShovelPlantRigid" / "interface.toml").groups}
    for path in (build.fmu_path("ShovelPlantRigid", 2), build.fmu_path("ShovelPlantRigid", 3),
                 build.fmu_path("ShovelPlantExudyn", 2), build.fmu_path("ShovelPlantExudyn", 3)):
        required, groups = fmu_annotations(path)
        assert required == {"swing_torque", "crowd_torque", "hoist_torque"}, path
        assert groups == declared and groups["operator_view"]["swing_angle"] == "theta1", path
    terminals = {}
    for name in ("ShovelPlantRigid", "ShovelPlantExudyn"):
        with zipfile.ZipFile(build.fmu_path(name, 3)) as zf:  # FMI 3: the standard terminals file, the same
            terminals[name] = zf.read("terminalsAndIcons/terminalsAndIcons.xml")
    assert terminals["ShovelPlantRigid"] == terminals["ShovelPlantExudyn"]


def test_every_model_description_carries_the_licence_and_the_version():
    import tomllib
    version = tomllib.loads((build.ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert f"## {version}" in (build.ROOT / "CHANGELOG.md").read_text()
    for name, fmi in ALL + [("ShovelPlantExudyn", 2), ("ShovelPlantExudyn", 3)]:
        with zipfile.ZipFile(build.fmu_path(name, fmi)) as zf:
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
        assert root.get("license", "").startswith("BSD-3-Clause") and root.get("copyright"), name
        assert root.get("generationTool") == f"shovelsim {version}", name


@pytest.mark.parametrize("bad, key", [
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "a b"\ncausality = "input"\nstart = 0.0\ndescription = "d"\n',
     "variable[0].name"),
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "a"\ncausality = "input"\ndescription = "d"\n', "variable[0].start"),
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "a"\ncausality = "sideways"\nstart = 0.0\ndescription = "d"\n',
     "variable[0].causality"),
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "a"\ncausality = "input"\nunit = "furlong"\nstart = 0.0\n'
     'description = "d"\n', "variable[0].unit"),
    ('[fmu\n', "not valid TOML"),
    ('[fmu]\nmodel_name = "X"\n[[variable]]\ninclude = "nowhere.toml"\n', "variable[0].include"),
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "m"\ncausality = "parameter"\nunit = "kg"\n'
     'start = { machine = "dipper_mass" }\nmin = 1e9\ndescription = "d"\n',
     "models/ph4100.toml: dipper_mass = "),  # a machine value outside the declared physical bounds
    ('[fmu]\nmodel_name = "X"\n[[variable]]\nname = "a"\ncausality = "output"\nrequired = true\ndescription = "d"\n',
     "variable[0].required"),
    ('[fmu]\nmodel_name = "X"\ncompiler_options = "-O3 -march=native"\n', "compiler_options"),  # not portable
])
def test_broken_interface_declaration_names_file_and_key(tmp_path, bad, key):
    path = tmp_path / "interface.toml"
    path.write_text(bad)
    with pytest.raises(fmi_interface.InterfaceError, match=re.escape(key)) as err:
        fmi_interface.load(path)
    assert str(path) in str(err.value)


# ---- state machine and bad calls ---------------------------------------------------------------

@pytest.mark.parametrize("version", [2, 3])
def test_calls_out_of_order_are_errors_with_a_log(version):
    with fmu("LoadPinSensor", version) as s:
        with pytest.raises(FmuError, match="cannot be set in state StepMode"):
            s.set(mount_angle=0.3)  # a fixed parameter after initialization
        with pytest.raises(FmuError, match="cannot be set"):
            s.set(Vm_x=1.0)  # an output
        s.step(1e-3)
        with pytest.raises(Exception):
            s.slave.doStep(currentCommunicationPoint=5.0, communicationStepSize=1e-3)
        assert "differs from the FMU's time" in s.log[-1]
        with pytest.raises(Exception):
            s.slave.exitInitializationMode()
        assert "must not be called in state StepMode" in s.log[-1]
        s.step(1e-3)  # still usable after refused calls


@pytest.mark.parametrize("name,version", ALL)
def test_every_fmu_refuses_calls_out_of_order(name, version):
    with fmu(name, version) as s:
        variables = s.model_description.modelVariables
        parameter = next(v for v in variables if v.causality == "parameter" and v.type in ("Real", "Float64"))
        output = next(v for v in variables if v.causality == "output" and v.type in ("Real", "Float64"))
        with pytest.raises(FmuError, match="cannot be set in state StepMode"):
            s.set(**{parameter.name: float(parameter.start)})
        with pytest.raises(FmuError, match="cannot be set"):
            s.set(**{output.name: 0.0})
        with pytest.raises(Exception):
            s.slave.enterInitializationMode() if version == 2 else s.slave.enterInitializationMode(startTime=0.0)
        assert "must not be called in state StepMode" in s.log[-1]
        s.step(0.01)
        s.slave.terminate()
        with pytest.raises(Exception):
            s.slave.doStep(currentCommunicationPoint=s.time, communicationStepSize=0.01)
        assert "must not be called in state Terminated" in s.log[-1]


@pytest.mark.parametrize("version", [2, 3])
def test_parameter_out_of_range_is_refused(version):
    with pytest.raises(FmuError, match="noise_rms = 2 is outside its range"):
        fmu("LoadPinSensor", version, noise_rms=2.0)


def _raw(s: Fmu, name: str, restype, *argtypes):
    """A private ctypes binding of an exported function (fmpy's own binding is left alone)."""
    address = ctypes.cast(getattr(s.slave.dll, name), ctypes.c_void_p).value
    return ctypes.CFUNCTYPE(restype, *argtypes)(address)


def test_null_pointers_do_not_crash_fmi2():
    with fmu("LoadPinProcessor", 2) as s:
        c = s.slave.component
        vp = ctypes.c_void_p
        assert _raw(s, "fmi2DoStep", ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)(None, 0.0, 0.01, 1) == 3
        get = _raw(s, "fmi2GetReal", ctypes.c_int, vp, vp, ctypes.c_size_t, vp)
        assert get(c, None, 2, None) == 3
        assert get(None, None, 0, None) == 3
        assert _raw(s, "fmi2GetFMUstate", ctypes.c_int, vp, vp)(c, None) == 3
        assert _raw(s, "fmi2SetString", ctypes.c_int, vp, vp, ctypes.c_size_t, vp)(c, None, 1, None) == 3
        assert _raw(s, "fmi2DoStep", ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)(c, 0.0, float("nan"), 1) == 3
        assert _raw(s, "fmi2DoStep", ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)(c, 0.0, -1.0, 1) == 3
        _raw(s, "fmi2FreeInstance", None, vp)(None)
        assert any("is NULL" in m for m in s.log)
        s.step(0.01)


def test_null_pointers_do_not_crash_fmi3():
    with fmu("LoadPinProcessor", 3) as s:
        c = s.slave.component
        vp = ctypes.c_void_p
        get = _raw(s, "fmi3GetFloat64", ctypes.c_int, vp, vp, ctypes.c_size_t, vp, ctypes.c_size_t)
        assert get(c, None, 1, None, 1) == 3
        do = _raw(s, "fmi3DoStep", ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int, vp, vp, vp, vp)
        assert do(c, 0.0, 0.01, 1, None, None, None, None) == 3
        assert do(None, 0.0, 0.01, 1, None, None, None, None) == 3
        assert _raw(s, "fmi3EnterEventMode", ctypes.c_int, vp)(c) == 3
        s.step(0.01)


@pytest.mark.parametrize("version", [2, 3])
def test_a_wrong_token_is_refused_and_the_reason_reaches_the_importers_logger(version):
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    md = fmpy.read_model_description(str(build.fmu_path("LoadPinSensor", version)))
    unzip = fmpy.extract(str(build.fmu_path("LoadPinSensor", version)))
    try:
        slave = (FMU2Slave if version == 2 else FMU3Slave)(
            guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzip,
            modelIdentifier=md.coSimulation.modelIdentifier)
        log = []
        with pytest.raises(Exception):
            if version == 2:
                slave.instantiate(callbacks=_fmi2_callbacks(lambda env, name, status, cat, msg: log.append(msg.decode())))
            else:
                slave.instantiate(logMessage=lambda env, status, cat, msg: log.append(msg.decode()))
        assert any("does not match this FMU's" in m for m in log), log  # the reason, not a generic failure
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def _processor_events(version: int, categories: list[str] | None) -> tuple[int, list[str]]:
    """Instantiate the LoadPinProcessor with logging on, set the debug logging to `categories`, initialise:
    the SetDebugLogging status and the messages logged (it logs its calibration table as an event)."""
    md = fmpy.read_model_description(str(build.fmu_path("LoadPinProcessor", version)))
    unzip = fmpy.extract(str(build.fmu_path("LoadPinProcessor", version)))
    log: list[str] = []
    try:
        if version == 2:
            from fmpy.fmi2 import FMU2Slave
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
            callbacks = _fmi2_callbacks(lambda env, name, status, cat, msg: log.append(f"{cat.decode()}: {msg.decode()}"))
            slave.instantiate(loggingOn=True, callbacks=callbacks)
            set_logging, names = slave.fmi2SetDebugLogging, (ctypes.c_char_p * max(1, len(categories or [])))()
        else:
            from fmpy.fmi3 import FMU3Slave
            slave = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
            slave.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: log.append(f"{cat.decode()}: {msg.decode()}"))
            set_logging, names = slave.fmi3SetDebugLogging, (ctypes.c_char_p * max(1, len(categories or [])))()
        for i, c in enumerate(categories or []):
            names[i] = c.encode()
        try:
            status = set_logging(slave.component, True, len(categories or []), names)
        except Exception:  # fmpy raises on an error status
            status = 3
        if version == 2:
            slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.terminate()
        slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return status, log


@pytest.mark.parametrize("version", [2, 3])
def test_debug_logging_honours_the_categories_the_importer_chose(version):
    status, log = _processor_events(version, None)  # none named: every category
    assert status == 0 and any(m.startswith("logEvents: calibration table") for m in log)
    status, log = _processor_events(version, ["logEvents"])
    assert status == 0 and any(m.startswith("logEvents: calibration table") for m in log)
    status, log = _processor_events(version, ["logStatusError", "logStatusWarning"])
    assert status == 0 and not any(m.startswith("logEvents") for m in log)  # events left out
    status, log = _processor_events(version, ["logEverything"])
    assert status == 3
    assert any("unknown log category 'logEverything' (this FMU has logStatusError, logStatusWarning, logEvents)" in m
               for m in log)


def test_fmi2_copies_the_logger_the_importer_may_free_its_callback_struct():
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackLoggerTYPE
    md = fmpy.read_model_description(str(build.fmu_path("LoadPinSensor", 2)))
    unzip = fmpy.extract(str(build.fmu_path("LoadPinSensor", 2)))
    log = []
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
        callbacks = _fmi2_callbacks(lambda env, name, status, cat, msg: log.append(msg.decode()))
        slave.instantiate(callbacks=callbacks)
        keep = dict(callbacks._objects)  # the Python logger stays alive; only the struct's field changes
        callbacks.logger = fmi2CallbackLoggerTYPE()  # the importer reuses its struct: a NULL logger in it now
        vp = ctypes.c_void_p
        do_step = getattr(slave.dll, "fmi2DoStep")
        do_step.argtypes, do_step.restype = [vp, ctypes.c_double, ctypes.c_double, ctypes.c_int], ctypes.c_int
        assert do_step(slave.component, 0.0, 0.01, 1) == 3  # out of order: before initialisation
        assert any("must not be called in state Instantiated" in m for m in log)  # through the copied logger
        del keep
        slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


# ---- FMU state and instances ---------------------------------------------------------------------

def _noisy_run(s: Fmu, steps: int):
    out = []
    for k in range(steps):
        s.set(force_x=2e6 + 1e4 * k, force_y=3e6)
        s.step(1e-3)
        out.append(s.get("Vm_x", "Vm_y", "bridge_x"))
    return np.array(out)


@pytest.mark.parametrize("name,version", ALL)
def test_state_save_restore_and_serialize_continue_bit_identically(name, version):
    with fmu(name, version) as s:
        if name == "LoadPinSensor":
            run = lambda n: _noisy_run(s, n)
        elif name != "LoadPinProcessor":
            outputs = [v.name for v in s.model_description.modelVariables
                       if v.causality == "output" and v.type in ("Real", "Float64")]

            def run(n):
                out = []
                for k in range(n):
                    s.step(1e-3 if name != "PayloadEstimator" else 1e-2)
                    out.append(np.hstack([np.ravel(x) for x in s.get(*outputs)]))
                return np.array(out)
        else:
            def run(n):
                out = []
                for k in range(n):
                    s.set(Vm_x=2.2 + 0.01 * np.sin(k), Vm_y=3.0 + 0.01 * np.cos(3 * k))
                    s.step(0.01)
                    out.append(s.get("rope_tension", "rope_tension_filtered", "rope_angle_filtered", "status"))
                return np.array(out)
        run(5)
        state = s.slave.getFMUState() if version == 3 else s.slave.getFMUstate()
        t_saved = s.time
        first = run(20)
        blob = (s.slave.serializeFMUState(state) if version == 3 else s.slave.serializeFMUstate(state))
        (s.slave.setFMUState if version == 3 else s.slave.setFMUstate)(state)
        s.time = t_saved
        again = run(20)
        assert np.array_equal(first, again)
        restored = (s.slave.deserializeFMUState(blob) if version == 3 else s.slave.deSerializeFMUstate(blob))
        (s.slave.setFMUState if version == 3 else s.slave.setFMUstate)(restored)
        s.time = t_saved
        assert np.array_equal(first, run(20))
        with pytest.raises(Exception):
            (s.slave.deserializeFMUState if version == 3 else s.slave.deSerializeFMUstate)(bytes(blob[:-1]))
        (s.slave.freeFMUState if version == 3 else s.slave.freeFMUstate)(state)


@pytest.mark.parametrize("version", [2, 3])
def test_two_instances_in_one_process_do_not_interfere(version):
    with fmu("LoadPinSensor", version) as a:
        alone = _noisy_run(a, 50)
    with fmu("LoadPinSensor", version) as a, fmu("LoadPinSensor", version, seed=7, mount_angle=0.3) as b:
        together = []
        for k in range(50):
            a.set(force_x=2e6 + 1e4 * k, force_y=3e6)
            b.set(force_x=-1e6, force_y=5e6)
            a.step(1e-3)
            b.step(1e-3)
            together.append(a.get("Vm_x", "Vm_y", "bridge_x"))
        assert np.array_equal(alone, np.array(together))


@pytest.mark.parametrize("version", [2, 3])
def test_reset_returns_to_start_values(version):
    with fmu("LoadPinSensor", version) as s:
        first = _noisy_run(s, 10)
        s.slave.reset()
        if version == 2:
            s.slave.setupExperiment(startTime=0.0)
            s.slave.enterInitializationMode()
        else:
            s.slave.enterInitializationMode(startTime=0.0)
        s.slave.exitInitializationMode()
        s.time = 0.0
        assert np.array_equal(first, _noisy_run(s, 10))


# ---- sources shipped in the FMU -------------------------------------------------------------------

@pytest.mark.parametrize("version", [2, 3])
def test_fmu_rebuilds_from_its_own_sources_with_identical_outputs(tmp_path, version):
    from fmpy.build import build_platform_binary
    name = "LoadPinProcessor"
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(build.fmu_path(name, version)) as zf:
        zf.extractall(unzip)
    shutil.rmtree(unzip / "binaries")
    build_dir = tmp_path / "cmake"
    build_dir.mkdir()
    build_platform_binary(unzip, build_dir=build_dir)
    rebuilt = tmp_path / f"{name}.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for p in sorted(unzip.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(unzip).as_posix())
    inputs = np.array([(t, 2.0 + 0.5 * np.sin(t), 3.0 + 0.4 * np.cos(2 * t)) for t in np.arange(0, 2.0, 0.01)],
                      dtype=[("time", float), ("Vm_x", float), ("Vm_y", float)])
    outs = ["rope_tension", "rope_angle", "rope_tension_filtered", "status", "iterations"]
    a = simulate_fmu(str(build.fmu_path(name, version)), stop_time=2.0, step_size=0.01, input=inputs, output=outs)
    b = simulate_fmu(str(rebuilt), stop_time=2.0, step_size=0.01, input=inputs, output=outs)
    for col in outs:
        assert np.array_equal(a[col], b[col]), col
    assert np.count_nonzero(a["status"] == 0) > 100


def test_fmi2_fmus_run_in_libcosimpy():
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    execution = CosimExecution.from_step_size(step_size=int(1e7))  # 10 ms in ns
    sensor = execution.add_local_slave(CosimLocalSlave(fmu_path=str(build.fmu_path("LoadPinSensor", 2)), instance_name="pin"))
    proc = execution.add_local_slave(CosimLocalSlave(fmu_path=str(build.fmu_path("LoadPinProcessor", 2)), instance_name="proc"))
    def names(slave):
        return {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
                for v in execution.slave_variables(slave)}
    refs, prefs = names(sensor), names(proc)
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    execution.connect_real_variables(sensor, refs["Vm_x"], proc, prefs["Vm_x"])
    execution.connect_real_variables(sensor, refs["Vm_y"], proc, prefs["Vm_y"])
    for name, value in (("force_x", 2.0e6), ("force_y", 3.0e6), ("noise_rms", 0.0)):
        execution.real_initial_value(sensor, refs[name], value)
    assert execution.simulate_until(target_time=int(1e9))
    tension, status = observer.last_real_values(proc, [prefs["rope_tension"]]), observer.last_integer_values(proc, [prefs["status"]])
    assert status == [0]
    assert tension[0] > 1e6


@pytest.mark.parametrize("name", build.C_FMUS)
def test_restoring_a_state_from_before_initialization_returns_to_that_mode(name):
    """Found by the fuzzer: a pre-initialization state restored in step mode crashed the processor."""
    from fmpy.fmi2 import FMU2Slave
    md = fmpy.read_model_description(str(build.fmu_path(name, 2)))
    unzip = fmpy.extract(str(build.fmu_path(name, 2)))
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=name)
        log = []
        slave.instantiate(callbacks=_fmi2_callbacks(lambda env, n, status, cat, msg: log.append(msg.decode())))
        early = slave.getFMUstate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.setFMUstate(early)
        with pytest.raises(Exception):
            slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        assert "must not be called in state Instantiated" in log[-1]
        slave.freeFMUstate(early)
        slave.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
