"""A scenario as one FMI co-simulation FMU, built with fmu-manipulation-toolbox's FMU containers.

Why that engine: it builds FMI 2.0 and 3.0 containers from the FMUs as they are (no recompilation),
nests containers (the 1 ms group of drives, plant and load pin inside a 10 ms container with the
operator, the processor and the estimators: the master's multi-rate exchange, in C), sets start values
and exposes parameters, inputs and outputs by name. fmpy's container_fmu (0.1.0) has one fixed step
for every component and is configured through a hand-built model description; it cannot express the
two rates.

The container's exchange is the master's: at each communication point of an FMU its inputs are set
from the outputs at that point, and a slower FMU's outputs are held between its points; the per-pass
estimates equal the Python master's (0.003 % here; tests/test_export_fmu.py).

What the FMU exposes: every parameter the scenario sets, as a parameter named ``instance.parameter``
(its start value the scenario's); every recorded variable as ``instance.variable``, an output, or, where
the variable also feeds another FMU of the same group, the container's local of that name.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

from shovelsim import files
from shovelsim.sim.scenario import Scenario, ScenarioError

FAST = "fast.fmu"  # the nested container of the base-step FMUs


def _fast_group(sc: Scenario) -> set[str]:
    """The instances the nested container holds: those at the base step, where the scenario has two rates."""
    rates = sorted({s.step for s in sc.fmus.values()})
    return {n for n, s in sc.fmus.items() if s.step == sc.base_step} if len(rates) == 2 else set()


def profile_variables(sc: Scenario) -> dict[str, str]:
    """Each FMU instance's profiling counter in the scenario's container exported with ``profiling=True``: the
    container's local variable of the instance's real-time factor so far, its simulated time over the wall time of
    its doSteps (fmu-manipulation-toolbox's ``rt_ratio``; its runtime 2.0 counts that wall time in whole
    milliseconds, each step's end less its start, so only a long run resolves a cheap FMU)."""
    fast = _fast_group(sc)
    nested = Path(FAST).stem
    return {name: f"container.{nested + '.' if name in fast else ''}{name}.rt_ratio" for name in sc.fmus}


def containable(sc: Scenario) -> str | None:
    """Why the scenario cannot be one container, or None when it can. A Python FMU (the Exudyn plant) can be
    contained: no Python runs inside its solver's step, so the container's C code may step it; a C host then
    needs the Python environment the FMU needs alone (docs/plant-exudyn.md)."""
    rates = sorted({s.step for s in sc.fmus.values()})
    if len(rates) > 2 or (len(rates) == 2 and rates[0] != sc.base_step):
        return f"the FMUs step at {', '.join(f'{r:g}' for r in rates)} s: a container nests two rates, the base step and one other"
    return None


def _assemble(sc: Scenario, stage: Path, name: str, profiling: bool = False):
    """The container's assembly: the FMUs copied into ``stage``, the base-step ones nested in a container
    of their own, the scenario's parameters, connections and record exposed by name; with ``profiling`` the
    container engine's profiling counters (profile_variables)."""
    from fmu_manipulation_toolbox.assembly import AssemblyNode

    fast = _fast_group(sc)
    wiring = dict(auto_link=False, auto_input=False, auto_output=False, profiling=profiling)
    outer = AssemblyNode(name, step_size=max(s.step for s in sc.fmus.values()), **wiring)
    inner = AssemblyNode(FAST, step_size=sc.base_step, **wiring)
    if fast:
        outer.add_sub_node(inner)

    def node(instance):
        return inner if instance in fast else outer

    exposed_out, exposed_in = set(), set()

    def from_inner(instance, variable):  # an inner FMU's output, exposed by the inner container once
        if (instance, variable) not in exposed_out:
            inner.add_output(f"{instance}.fmu", variable, f"{instance}.{variable}")
            exposed_out.add((instance, variable))
        return FAST, f"{instance}.{variable}"

    def into_inner(instance, variable):  # an inner FMU's input or parameter, exposed by the inner container once
        if (instance, variable) not in exposed_in:
            inner.add_input(f"{instance}.{variable}", f"{instance}.fmu", variable)
            exposed_in.add((instance, variable))
        return FAST, f"{instance}.{variable}"

    for name, spec in sc.fmus.items():
        shutil.copy2(spec.path, stage / f"{name}.fmu")
        packed = _pack_files(stage / f"{name}.fmu", spec)
        node(name).add_fmu(f"{name}.fmu")
        for parameter, value in {**spec.parameters, **packed}.items():
            node(name).add_start_value(f"{name}.fmu", parameter, value if isinstance(value, bool) else str(value))
            if spec.variables[parameter].causality == "parameter":  # the scenario's parameters, the FMU's
                target = into_inner(name, parameter) if name in fast else (f"{name}.fmu", parameter)
                outer.add_input(f"{name}.{parameter}", *target)
    for c in sc.connections:
        if c.source in fast and c.target in fast:
            inner.add_link(f"{c.source}.fmu", c.output, f"{c.target}.fmu", c.input)
        elif c.source in fast:
            outer.add_link(*from_inner(c.source, c.output), f"{c.target}.fmu", c.input)
        elif c.target in fast:
            outer.add_link(f"{c.source}.fmu", c.output, *into_inner(c.target, c.input))
        else:
            outer.add_link(f"{c.source}.fmu", c.output, f"{c.target}.fmu", c.input)
    linked = {(c.source, c.output) for c in sc.connections if c.source not in fast}
    for instance, variable in dict.fromkeys(recorded_port(sc, *entry) for entry in sc.record):
        if instance in fast:
            outer.add_output(*from_inner(instance, variable), f"{instance}.{variable}")
        elif (instance, variable) not in linked:  # a linked one is the container's local of that name
            outer.add_output(f"{instance}.fmu", variable, f"{instance}.{variable}")
    return outer


def _pack_files(fmu: Path, spec) -> dict[str, str]:
    """Into the staged copy of a contained FMU, the files its String parameters name (the cycle table, a
    calibration table) and, for the Operator, the project's cycle library (scenarios/cycles): each in its
    resources, the parameter set to the bare file name (which the C FMUs read there), so the system FMU carries no
    host path and runs on another machine; a cycle is selectable by name. Returns the parameters so rewritten."""
    import zipfile

    from shovelsim.paths import SCENARIOS
    with zipfile.ZipFile(fmu) as zf:
        present = {info.filename.removeprefix("resources/"): zf.read(info) for info in zf.infolist()
                   if info.filename.startswith("resources/") and not info.is_dir()}
    adding = {}

    def place(path: Path) -> str:
        """Its name in the resources: its own, unless a different file (the FMU's, or one placed) holds that."""
        data, name = path.read_bytes(), path.name
        while name in present and present[name] != data:
            name = f"scenario-{name}"
        if name not in present:
            present[name] = adding[name] = data
        return name

    if spec.variables.get("cycle_file") is not None:
        for path in sorted((SCENARIOS / "cycles").glob("*.csv")):
            place(path)
    rewritten = {}
    for parameter, value in spec.parameters.items():
        variable = spec.variables[parameter]
        if variable.type == "String" and variable.causality == "parameter" and value and Path(value).is_file():
            rewritten[parameter] = place(Path(value))
    if adding:
        with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as zf:
            for name, data in adding.items():
                zf.writestr(f"resources/{name}", data)
    return rewritten


def recorded_port(sc: Scenario, instance: str, variable: str) -> tuple[str, str]:
    """The container's port that records ``instance.variable``: the variable itself, or for a connected input
    the output that feeds it (a container exposes outputs only; an input holds what its source gave)."""
    for c in sc.connections:
        if (c.target, c.input) == (instance, variable):
            return c.source, c.output
    return instance, variable


def export(sc: Scenario, out: Path, profiling: bool = False) -> Path:
    """Build ``out`` (an FMI 2.0 .fmu) from the scenario; ScenarioError when it cannot be contained. With
    ``profiling`` the container also counts each FMU's wall time (profile_variables; for ``make bench``).

    FMI 2.0 only: the toolbox's FMI 3.0 container does not find the nested container's Boolean inputs
    ("Port 'fast.fmu/drives.hoist_brake' does not exist"), so an FMI 3.0 export waits for that."""
    from fmu_manipulation_toolbox.assembly import AssemblyError
    from fmu_manipulation_toolbox.container.errors import FMUContainerError

    reason = containable(sc)
    if reason:
        raise ScenarioError(f"{sc.path}: cannot be exported as one FMU: {reason}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ScenarioError(f"{out}: the FMU to write must end in .fmu")
    with tempfile.TemporaryDirectory(prefix="shovelsim-export-") as folder:
        stage = Path(folder)
        outer = _assemble(sc, stage, f"{out.stem}.fmu", profiling)
        log = logging.getLogger("fmu_manipulation_toolbox")
        level = log.level
        log.setLevel(logging.CRITICAL)  # it lists every port left unconnected: most of them, by design
        try:
            outer.make_fmu(stage, fmi_version=2)
        except (AssemblyError, FMUContainerError) as err:
            raise ScenarioError(f"{sc.path}: the FMU container cannot be built: {err}") from err
        finally:
            log.setLevel(level)
        _describe(stage / f"{out.stem}.fmu", sc)
        with files.replacing(out) as temporary:  # a failed write leaves an earlier file as it was
            shutil.copyfile(stage / f"{out.stem}.fmu", temporary)
    return out


def _units(sc: Scenario) -> tuple[dict[tuple[str, str], str], dict]:
    """Every contained FMU's Real variables' units, by (instance, variable), and their unit definitions (the XML
    elements, by name)."""
    import xml.etree.ElementTree as ET
    import zipfile
    units, definitions = {}, {}
    for name, spec in sc.fmus.items():
        with zipfile.ZipFile(spec.path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        for unit in root.iterfind("UnitDefinitions/Unit"):
            definitions.setdefault(unit.get("name"), unit)
        for variable in root.iterfind("ModelVariables/ScalarVariable"):
            real = variable.find("Real")
            if real is not None and real.get("unit"):
                units[name, variable.get("name")] = real.get("unit")
    return units, definitions


def _describe(fmu: Path, sc: Scenario) -> None:
    """The container's model description as a vendor tool reads it: the project's author, copyright, licence and
    version (the toolbox writes its host's user, "Proprietary" and "See Embedded FMU's copyrights."), the scenario's
    stop time as the default experiment, on every Real the unit its FMU declares, with the unit definitions, and
    string start values without the newline the toolbox puts before them.
    Attributes only: the container's binary reads its own resources, not this file."""
    import xml.etree.ElementTree as ET
    import zipfile
    from importlib.metadata import version

    from shovelsim.codegen.fmi_interface import COPYRIGHT, LICENSE, generation_tool
    with zipfile.ZipFile(fmu) as zf:
        members = {info.filename: zf.read(info) for info in zf.infolist()}
    root = ET.fromstring(members["modelDescription.xml"])
    root.set("author", "shovelsim")
    root.set("copyright", COPYRIGHT)
    root.set("license", LICENSE)
    root.set("version", version("shovelsim"))
    root.set("generationTool", f"{generation_tool()} (an FMU container: {root.get('generationTool', '?')})")
    experiment = root.find("DefaultExperiment")
    if experiment is not None:
        experiment.set("stopTime", repr(float(sc.stop_time)))
    units, definitions = _units(sc)
    used = set()
    for variable in root.iterfind("ModelVariables/ScalarVariable"):
        real, name = variable.find("Real"), variable.get("name")
        text = variable.find("String")
        if text is not None and text.get("start"):  # the toolbox writes a string's start after a newline
            text.set("start", text.get("start").strip())
        if real is None:
            continue
        if name == "time":
            unit = "s"
        else:
            instance, _, rest = name.removeprefix(FAST.removesuffix(".fmu") + ".").partition(".")
            unit = units.get((instance, rest))
        if unit:
            real.set("unit", unit)
            used.add(unit)
    if used and root.find("UnitDefinitions") is None:
        block = ET.Element("UnitDefinitions")
        for unit in sorted(used):
            block.append(definitions.get(unit, ET.Element("Unit", name=unit)))
        after = root.find("CoSimulation")  # FMI 2.0's order: CoSimulation, UnitDefinitions, TypeDefinitions, ...
        root.insert(list(root).index(after) + 1 if after is not None else 0, block)
    members["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
