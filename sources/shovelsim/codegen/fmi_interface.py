"""One interface declaration per FMU, and everything generated from it.

Each C FMU has ``sources/<Fmu>/interface.toml``: its variables (name, causality,
variability, type, unit, display unit, start, min/max, description) declared once.
From it this module writes

- the FMI 2.0 and FMI 3.0 ``modelDescription.xml`` (co-simulation),
- the FMI 3.0 ``buildDescription.xml`` (FMI 2 lists its sources in ``<SourceFiles>``),
- the C value-reference table ``variables.h`` / ``variables.c`` that the shared glue in
  ``sources/fmi`` uses for get/set, and
- ``docs/interfaces/<Fmu>.md``.

Value references are assigned in declaration order from 1; value reference 0 is the
independent variable ``time`` (declared in FMI 3 only, as FMI 3 requires).
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from shovelsim.errors import ShovelsimError

GENERATOR = "shovelsim.codegen.fmi_interface"
TOOL = "shovelsim"  # the name of the tool annotations in the model descriptions
COPYRIGHT = "Copyright (c) 2026 the shovelsim authors"
LICENSE = "BSD-3-Clause (the LICENSE file of the shovelsim sources)"


def generation_tool() -> str:
    """What every model description names as its generation tool: the package and its version (CHANGELOG.md)."""
    from shovelsim import version
    return f"shovelsim {version()}"

TYPES = ("Real", "Integer", "Boolean", "String")
CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local")
FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
C_TYPE = {"Real": "double", "Integer": "int32_t", "Boolean": "bool", "String": "char"}
C_ENUM = {"Real": "TYPE_FLOAT64", "Integer": "TYPE_INT32", "Boolean": "TYPE_BOOLEAN", "String": "TYPE_STRING"}

# SI base-unit exponents and the display units tools may show.
# Display value = factor * SI value + offset (the FMI convention). "1" is a dimensionless value (a
# ratio, a probability, a coefficient): every Real variable declares a unit, "1" included.
UNITS: dict[str, dict] = {
    "N": {"base": {"kg": 1, "m": 1, "s": -2}, "display": {"kN": 1e-3, "MN": 1e-6}},
    "kg": {"base": {"kg": 1}, "display": {"t": 1e-3}},
    "m": {"base": {"m": 1}, "display": {"mm": 1e3}},
    "s": {"base": {"s": 1}, "display": {"ms": 1e3}},
    "Hz": {"base": {"s": -1}, "display": {}},
    "rad": {"base": {"rad": 1}, "display": {"deg": 180.0 / math.pi}},
    "V": {"base": {"kg": 1, "m": 2, "s": -3, "A": -1}, "display": {"mV": 1e3}},
    "A": {"base": {"A": 1}, "display": {"mA": 1e3}},
    "Ohm": {"base": {"kg": 1, "m": 2, "s": -3, "A": -2}, "display": {}},
    "V/V": {"base": {}, "display": {"mV/V": 1e3}},
    "V/V/s": {"base": {"s": -1}, "display": {"mV/V/s": 1e3}},
    "1": {"base": {}, "display": {"%": 100.0}},
    "rad/s": {"base": {"rad": 1, "s": -1}, "display": {"rpm": 30.0 / math.pi}},
    "rad/s2": {"base": {"rad": 1, "s": -2}, "display": {}},
    "m/s": {"base": {"m": 1, "s": -1}, "display": {}},
    "m/s2": {"base": {"m": 1, "s": -2}, "display": {}},
    "1/s": {"base": {"s": -1}, "display": {}},
    "rad/m": {"base": {"rad": 1, "m": -1}, "display": {}},
    "rad/(m.s)": {"base": {"rad": 1, "m": -1, "s": -1}, "display": {}},
    "kg.m2": {"base": {"kg": 1, "m": 2}, "display": {"t.m2": 1e-3}},
    "N.m": {"base": {"kg": 1, "m": 2, "s": -2}, "display": {"kN.m": 1e-3}},
    "N.m.s/rad": {"base": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "display": {}},
    "N/m": {"base": {"kg": 1, "s": -2}, "display": {"kN/mm": 1e-6}},
    "N.s/m": {"base": {"kg": 1, "s": -1}, "display": {}},
    "N.m/A": {"base": {"kg": 1, "m": 2, "s": -2, "A": -1}, "display": {}},
    "N/(V/V)": {"base": {"kg": 1, "m": 1, "s": -2}, "display": {}},
    "H": {"base": {"kg": 1, "m": 2, "s": -2, "A": -2}, "display": {"mH": 1e3}},
    "A.s/rad": {"base": {"A": 1, "s": 1, "rad": -1}, "display": {}},
    "A/rad": {"base": {"A": 1, "rad": -1}, "display": {}},
    # Spectral densities: FMI base-unit exponents are integers, so these carry a name and no base unit.
    "rad/(s2.Hz0.5)": {"base": None, "display": {}},
    "m/(s2.Hz0.5)": {"base": None, "display": {}},
}


class InterfaceError(ShovelsimError, ValueError):
    """A broken interface declaration; the message names the file and the key."""


@dataclass
class Variable:
    name: str
    vr: int
    causality: str
    type: str
    description: str
    variability: str
    unit: str | None = None
    display_unit: str | None = None
    start: object = None
    min: float | None = None
    max: float | None = None
    dimension: int = 1  # > 1: an array (Real outputs only); FMI 3 declares it as one, FMI 2 flattens it
    required: bool = False  # an input a scenario must connect (its start value is no working default)

    def elements(self) -> list[tuple[str, int, int]]:
        """(FMI 2 name, value reference, element index) of each element."""
        if self.dimension == 1:
            return [(self.name, self.vr, 0)]
        return [(f"{self.name}[{i + 1}]", self.vr + i, i) for i in range(self.dimension)]

    @property
    def has_start(self) -> bool:
        return self.start is not None


@dataclass
class Group:
    """A named group of inputs or of outputs (an FMI 3 terminal): ``members`` maps the member name, by
    which two groups pair up in a connection, to the variable; all members share one causality."""
    name: str
    description: str
    members: dict[str, str]
    causality: str


@dataclass
class Interface:
    model_name: str
    description: str
    version: str
    source: Path
    token: str
    variables: list[Variable] = field(default_factory=list)
    default_step: float = 1e-3
    default_stop: float = 10.0
    sources: list[str] = field(default_factory=list)
    compiler_options: str = ""  # beyond the build's common flags, e.g. "-O3" (never machine-specific)
    groups: list[Group] = field(default_factory=list)

    def by_causality(self, *causalities: str) -> list[Variable]:
        return [v for v in self.variables if v.causality in causalities]

    def required_inputs(self) -> list[str]:
        return [v.name for v in self.variables if v.required]

    def units(self) -> list[str]:
        return sorted({v.unit for v in self.variables if v.unit})


def load(path: str | Path) -> Interface:
    """Read and check ``interface.toml``; raise InterfaceError naming file and key."""
    path = Path(path)
    raw = path.read_bytes()
    try:
        doc = tomllib.loads(raw.decode())
    except tomllib.TOMLDecodeError as err:
        raise InterfaceError(f"{path}: not valid TOML: {err}") from err
    fmu = doc.get("fmu")
    if not isinstance(fmu, dict) or "model_name" not in fmu:
        raise InterfaceError(f"{path}: [fmu] model_name is missing")
    items, included = _expand_includes(path, doc.get("variable", []))
    for source in included:
        raw += source.read_bytes()  # the token changes with anything included
    machine_defaults = None
    if b"machine =" in raw:  # start values from models/ph4100.toml: they are part of the declaration
        from shovelsim import machine
        machine_defaults = machine.fmu_defaults()
        raw += machine.MACHINE_FILE.read_bytes()
    token = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, hashlib.sha256(raw).hexdigest())) + "}"
    iface = Interface(
        model_name=fmu["model_name"],
        description=fmu.get("description", ""),
        version=fmu.get("version", "0.1.0"),
        source=path,
        token=token,
        default_step=float(fmu.get("default_step", 1e-3)),
        default_stop=float(fmu.get("default_stop", 10.0)),
        sources=list(fmu.get("sources", [])),
        compiler_options=str(fmu.get("compiler_options", "")),
    )
    if "-march" in iface.compiler_options or "-mtune" in iface.compiler_options or "native" in iface.compiler_options:
        raise InterfaceError(f"{path}: [fmu] compiler_options: {iface.compiler_options!r} is machine-specific; a "
                             "shipped FMU runs on any x86-64")
    seen = set()
    for where, item in items:
        name = item.get("name")
        if not isinstance(name, str) or not name.isidentifier():
            raise InterfaceError(f"{where}.name: {name!r} is not a C identifier")
        if name in seen:
            raise InterfaceError(f"{where}.name: {name!r} is declared twice")
        seen.add(name)
        vr = iface.variables[-1].vr + iface.variables[-1].dimension if iface.variables else 1
        iface.variables.append(_variable(where, item, name, vr, machine_defaults))
    if not iface.variables:
        raise InterfaceError(f"{path}: no [[variable]] declared")
    iface.groups = _groups(path, doc.get("group", []), {v.name: v for v in iface.variables})
    return iface


def _variable(where: str, item: dict, name: str, vr: int, machine_defaults: dict | None) -> Variable:
    """One [[variable]] declaration, checked: type, causality, variability, unit, start (a machine value
    resolved) within [min, max], dimension, required."""
    vtype = item.get("type", "Real")
    if vtype not in TYPES:
        raise InterfaceError(f"{where}.type: {vtype!r} is not one of {TYPES}")
    causality = item.get("causality")
    if causality not in CAUSALITIES:
        raise InterfaceError(f"{where}.causality: {causality!r} is not one of {CAUSALITIES}")
    if "description" not in item:
        raise InterfaceError(f"{where}.description: every variable needs a description")
    variability = item.get("variability")
    if variability is None:
        if causality in ("parameter", "calculatedParameter"):
            variability = "fixed"
        elif vtype == "Real":
            variability = "continuous"
        else:
            variability = "discrete"
    unit = item.get("unit")
    if unit is not None and unit not in UNITS:
        raise InterfaceError(f"{where}.unit: {unit!r} is not in the unit table of {GENERATOR}")
    if vtype != "Real" and unit is not None:
        raise InterfaceError(f"{where}.unit: only Real variables carry units")
    display = item.get("display_unit")
    if display is not None and (unit is None or display not in UNITS[unit]["display"]):
        raise InterfaceError(f"{where}.display_unit: {display!r} is not a display unit of {unit!r}")
    start = item.get("start")
    if isinstance(start, dict):
        key = start.get("machine")
        if machine_defaults is None or key not in machine_defaults:
            raise InterfaceError(f"{where}.start: machine value {key!r} is not in models/ph4100.toml "
                                 "nor derived from it (shovelsim.machine.fmu_defaults)")
        start = machine_defaults[key]
        if vtype == "Real":
            start = float(start)
    if causality in ("parameter", "input") and start is None:
        raise InterfaceError(f"{where}.start: parameters and inputs need a start value")
    if causality in ("output", "calculatedParameter") and start is not None:
        raise InterfaceError(f"{where}.start: outputs and calculated parameters are calculated, give no start")
    if start is not None:
        start = _check_start(where, vtype, start)
    dimension = item.get("dimension", 1)
    if not isinstance(dimension, int) or dimension < 1 or (dimension > 1 and (vtype != "Real" or causality != "output")):
        raise InterfaceError(f"{where}.dimension: arrays must be Real outputs with a positive integer dimension")
    required = item.get("required", False)
    if not isinstance(required, bool) or (required and causality != "input"):
        raise InterfaceError(f"{where}.required: only inputs can be required, as true or false")
    v = Variable(
        name=name, vr=vr, causality=causality, type=vtype,
        description=item["description"], variability=variability, unit=unit,
        display_unit=display, start=start, min=item.get("min"), max=item.get("max"), dimension=dimension,
        required=required,
    )
    if v.start is not None and vtype in ("Real", "Integer"):
        if (v.min is not None and v.start < v.min) or (v.max is not None and v.start > v.max):
            bounds = f"[{'-inf' if v.min is None else _fmt(v.min)}, {'inf' if v.max is None else _fmt(v.max)}]"
            unit = f" {v.unit}" if v.unit else ""
            if isinstance(item.get("start"), dict):  # the machine file's value: name its key first
                from shovelsim.machine import MACHINE_FILE
                raise InterfaceError(f"{MACHINE_FILE.relative_to(MACHINE_FILE.parents[1])}: {item['start']['machine']} = {_fmt(v.start)}{unit} is not "
                                     f"physical: {name} must lie in {bounds} ({where})")
            raise InterfaceError(f"{where}.start: {v.start} lies outside {bounds}")
    return v


def _groups(path: Path, items, variables: dict[str, Variable]) -> list[Group]:
    """The ``[[group]]`` declarations: a name no variable has, a description and ``[group.members]``
    (member name = variable), all inputs or all outputs."""
    if not isinstance(items, list):
        raise InterfaceError(f"{path}: group: expected [[group]] tables")
    groups, seen = [], set()
    for i, item in enumerate(items):
        where = f"{path}: group[{i}]"
        if not isinstance(item, dict):
            raise InterfaceError(f"{where}: expected a table")
        unknown = sorted(set(item) - {"name", "description", "members"})
        if unknown:
            raise InterfaceError(f"{where}.{unknown[0]}: unknown key (expected name, description, members)")
        name = item.get("name")
        if not isinstance(name, str) or not name.isidentifier() or name in variables or name in seen:
            raise InterfaceError(f"{where}.name: {name!r} must be an identifier that no variable or other group has")
        seen.add(name)
        if not isinstance(item.get("description"), str):
            raise InterfaceError(f"{where}.description: every group needs a description")
        members = item.get("members")
        if not isinstance(members, dict) or not members:
            raise InterfaceError(f"{where}.members: give a table of member = \"variable\"")
        causalities = set()
        for member, variable in members.items():
            if not isinstance(variable, str) or variable not in variables:
                raise InterfaceError(f"{where}.members.{member}: {variable!r} is not a variable of this FMU")
            causalities.add(variables[variable].causality)
        if len(causalities) != 1 or not causalities <= {"input", "output"}:
            raise InterfaceError(f"{where}.members: all inputs or all outputs, not {', '.join(sorted(causalities))}")
        groups.append(Group(name, item["description"], dict(members), causalities.pop()))
    return groups


def _expand_includes(path: Path, items: list) -> tuple[list[tuple[str, dict]], list[Path]]:
    """The declared variables as (where, item), a ``{ include = "file.toml" }`` entry replaced in place
    by that file's variables (parameters several FMUs share, declared once); ``description_prefix``
    is put before each included description. Also returns the included files."""
    out, files = [], []
    for i, item in enumerate(items):
        where = f"{path}: variable[{i}]"
        if not isinstance(item, dict):
            raise InterfaceError(f"{where}: expected a table")
        if "include" not in item:
            out.append((where, item))
            continue
        extra = set(item) - {"include", "description_prefix"}
        if extra:
            raise InterfaceError(f"{where}.{sorted(extra)[0]}: an include takes only include and description_prefix")
        source = (path.parent / str(item["include"])).resolve()
        try:
            included = tomllib.loads(source.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
            raise InterfaceError(f"{where}.include: {source} cannot be read: {err}") from err
        files.append(source)
        prefix = str(item.get("description_prefix", ""))
        for j, sub in enumerate(included.get("variable", [])):
            if not isinstance(sub, dict) or "include" in sub:
                raise InterfaceError(f"{source}: variable[{j}]: expected a variable (includes do not nest)")
            sub = dict(sub)
            if prefix and "description" in sub:
                sub["description"] = prefix + sub["description"]
            out.append((f"{source}: variable[{j}]", sub))
    return out, files


def _check_start(where: str, vtype: str, start):
    if vtype == "Real" and isinstance(start, (int, float)) and not isinstance(start, bool):
        return float(start)
    if vtype == "Integer" and isinstance(start, int) and not isinstance(start, bool):
        return start
    if vtype == "Boolean" and isinstance(start, bool):
        return start
    if vtype == "String" and isinstance(start, str):
        return start
    raise InterfaceError(f"{where}.start: {start!r} is not a {vtype}")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _unit_definitions(iface: Interface) -> list[str]:
    lines = ["  <UnitDefinitions>"]
    for name in iface.units():
        spec = UNITS[name]
        lines.append(f"    <Unit name={quoteattr(name)}>")
        if spec["base"] is not None:
            base = " ".join(f'{k}="{e}"' for k, e in spec["base"].items())
            lines.append(f"      <BaseUnit {base}/>" if base else "      <BaseUnit/>")
        for dname, factor in spec["display"].items():
            lines.append(f"      <DisplayUnit name={quoteattr(dname)} factor=\"{factor!r}\"/>")
        lines.append("    </Unit>")
    lines.append("  </UnitDefinitions>")
    return lines


LOG_CATEGORIES = (
    ("logStatusError", "Errors: calls out of order, invalid arguments, failed initialisation"),
    ("logStatusWarning", "Warnings"),
    ("logEvents", "Model events: faults detected, resources loaded"),
)


def _initial(v: Variable) -> str:
    if v.causality in ("output", "calculatedParameter", "local") and v.start is None:
        return ' initial="calculated"'
    return ""


def _common_attrs(v: Variable) -> str:
    return (f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}" '
            f'variability="{v.variability}"')


def _value_attrs(v: Variable) -> str:
    """unit, displayUnit, min, max: the same attributes in FMI 2 and FMI 3."""
    attrs = ""
    if v.type == "Real":
        if v.unit:
            attrs += f" unit={quoteattr(v.unit)}"
        if v.display_unit:
            attrs += f" displayUnit={quoteattr(v.display_unit)}"
    if v.type in ("Real", "Integer"):
        if v.min is not None:
            attrs += f' min="{_fmt(v.min)}"'
        if v.max is not None:
            attrs += f' max="{_fmt(v.max)}"'
    return attrs


def tool_annotation(required: list[str], groups: list[Group]) -> str:
    """The shovelsim tool annotation (read by shovelsim.sim.scenario), one element as FMI 2 allows: the inputs
    a scenario must connect and, for FMI 2, which has no terminals, the groups in the terminals' terms."""
    terminals = "".join(
        f"<Terminal name={quoteattr(g.name)} matchingRule=\"plug\" description={quoteattr(g.description)}>"
        + "".join(f"<TerminalMemberVariable variableName={quoteattr(v)} memberName={quoteattr(m)} "
                  'variableKind="signal"/>' for m, v in g.members.items())
        + "</Terminal>" for g in groups)
    return f'<Declarations><Inputs required={quoteattr(" ".join(required))}/>{terminals}</Declarations>'


def fmi3_terminals(iface: Interface) -> str:
    """The FMI 3.0 ``terminalsAndIcons/terminalsAndIcons.xml``: each group a terminal, members matched by name."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<fmiTerminalsAndIcons fmiVersion="3.0">', "  <Terminals>"]
    for g in iface.groups:
        out.append(f'    <Terminal name={quoteattr(g.name)} matchingRule="plug" description={quoteattr(g.description)}>')
        out += [f"      <TerminalMemberVariable variableName={quoteattr(v)} memberName={quoteattr(m)} "
                'variableKind="signal"/>' for m, v in g.members.items()]
        out.append("    </Terminal>")
    out += ["  </Terminals>", "</fmiTerminalsAndIcons>"]
    return "\n".join(out) + "\n"


def _legal_attrs() -> str:
    return f' author="shovelsim" copyright={quoteattr(COPYRIGHT)} license={quoteattr(LICENSE)}'


def fmi2_model_description(iface: Interface, source_files: list[str]) -> str:
    """The FMI 2.0 co-simulation modelDescription.xml."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(iface.model_name)} '
        f'guid="{iface.token}" description={quoteattr(iface.description)} '
        f'version="{iface.version}" generationTool="{generation_tool()}"{_legal_attrs()} '
        'variableNamingConvention="flat" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{iface.model_name}" canHandleVariableCommunicationStepSize="true" '
        'canInterpolateInputs="false" canBeInstantiatedOnlyOncePerProcess="false" '
        'canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
        'providesDirectionalDerivative="false">',
        "    <SourceFiles>",
        *[f"      <File name={quoteattr(f)}/>" for f in source_files],
        "    </SourceFiles>",
        "  </CoSimulation>",
        *_unit_definitions(iface),
        "  <LogCategories>",
        *[f"    <Category name=\"{n}\" description={quoteattr(d)}/>" for n, d in LOG_CATEGORIES],
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="0.0" stopTime="{iface.default_stop!r}" stepSize="{iface.default_step!r}"/>',
        f'  <VendorAnnotations><Tool name="{TOOL}">{tool_annotation(iface.required_inputs(), iface.groups)}'
        "</Tool></VendorAnnotations>",
        "  <ModelVariables>",
    ]
    index, outputs, unknowns = 0, [], []
    for v in iface.variables:
        for element_name, vr, _ in v.elements():
            index += 1
            if v.causality == "output":
                outputs.append(index)
            if v.causality in ("output", "calculatedParameter"):
                unknowns.append(index)
            out.append(f"    <!-- index {index} -->")
            attrs = (f'name={quoteattr(element_name)} valueReference="{vr}" causality="{v.causality}" '
                     f'variability="{v.variability}"')
            out.append(f"    <ScalarVariable {attrs}{_initial(v)} description={quoteattr(v.description)}>")
            value_attrs = _value_attrs(v)
            if v.start is not None:
                value_attrs += f" start={quoteattr(_fmt(v.start))}"
            out.append(f"      <{v.type}{value_attrs}/>")
            out.append("    </ScalarVariable>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    out.append("    <Outputs>")
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out.append("    </Outputs>")
    out.append("    <InitialUnknowns>")
    out += [f'      <Unknown index="{i}"/>' for i in unknowns]
    out.append("    </InitialUnknowns>")
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


def fmi3_model_description(iface: Interface) -> str:
    """The FMI 3.0 co-simulation modelDescription.xml."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="3.0" modelName={quoteattr(iface.model_name)} '
        f'instantiationToken="{iface.token}" description={quoteattr(iface.description)} '
        f'version="{iface.version}" generationTool="{generation_tool()}"{_legal_attrs()} '
        'variableNamingConvention="flat">',
        f'  <CoSimulation modelIdentifier="{iface.model_name}" canHandleVariableCommunicationStepSize="true" '
        'canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" '
        'providesAdjointDerivatives="false" canBeInstantiatedOnlyOncePerProcess="false" '
        'hasEventMode="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"/>',
        *_unit_definitions(iface),
        "  <LogCategories>",
        *[f"    <Category name=\"{n}\" description={quoteattr(d)}/>" for n, d in LOG_CATEGORIES],
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="0.0" stopTime="{iface.default_stop!r}" stepSize="{iface.default_step!r}"/>',
        "  <ModelVariables>",
        '    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" '
        'description="Simulation time"/>',
    ]
    for v in iface.variables:
        tag = FMI3_TYPE[v.type]
        attrs = f"{_common_attrs(v)}{_initial(v)} description={quoteattr(v.description)}{_value_attrs(v)}"
        if v.type == "String":
            if v.start is not None:
                out.append(f"    <String {attrs}><Start value={quoteattr(v.start)}/></String>")
            else:
                out.append(f"    <String {attrs}/>")
            continue
        if v.start is not None:
            attrs += f" start={quoteattr(_fmt(v.start))}"
        if v.dimension > 1:
            out.append(f'    <{tag} {attrs}><Dimension start="{v.dimension}"/></{tag}>')
        else:
            out.append(f"    <{tag} {attrs}/>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    out += [f'    <Output valueReference="{v.vr}"/>' for v in iface.by_causality("output")]
    out += [f'    <InitialUnknown valueReference="{v.vr}"/>'
            for v in iface.by_causality("output", "calculatedParameter")]
    out.append("  </ModelStructure>")
    out.append(f'  <Annotations><Annotation type="{TOOL}">{tool_annotation(iface.required_inputs(), [])}'
               "</Annotation></Annotations>")  # FMI 3: the groups are its terminals
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


def fmi3_build_description(iface: Interface, source_files: list[str]) -> str:
    """The FMI 3.0 sources/buildDescription.xml (include directory: sources/)."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier="{iface.model_name}">',
        f'    <SourceFileSet language="C99"{f" compilerOptions={quoteattr(iface.compiler_options)}" if iface.compiler_options else ""}>',
        *[f"      <SourceFile name={quoteattr(f)}/>" for f in source_files],
        "    </SourceFileSet>",
        "  </BuildConfiguration>",
        "</fmiBuildDescription>",
    ]
    return "\n".join(out) + "\n"


def _c_literal(v: Variable) -> str:
    if v.type == "Real":
        return repr(float(v.start if v.start is not None else 0.0))
    if v.type == "Integer":
        return str(int(v.start or 0))
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return '"' + (v.start or "").replace("\\", "\\\\").replace('"', '\\"') + '"'


def log_category_enum(name: str) -> str:
    """C enumerator of a log category: logStatusError -> LOG_STATUS_ERROR."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).upper()


def c_header(iface: Interface) -> str:
    """variables.h: the Variables struct and the value-reference enum."""
    lines = [
        f"/* Generated by {GENERATOR} from {iface.source.name} of {iface.model_name}: do not edit. */",
        "#ifndef MODEL_VARIABLES_H",
        "#define MODEL_VARIABLES_H",
        "",
        "#include <stdbool.h>",
        "#include <stdint.h>",
        "",
        f'#define MODEL_IDENTIFIER "{iface.model_name}"',
        f'#define INSTANTIATION_TOKEN "{iface.token}"',
        f"#define N_VARIABLES {iface.variables[-1].vr + iface.variables[-1].dimension}  /* value references 0 (time) .. */",
        "#define FMU_STRING_MAX 1024",
        "",
        "/* The model description's log categories, in its order (fmi_interface.LOG_CATEGORIES). */",
        "enum {",
        *[f"    {log_category_enum(n)} = {i}," for i, (n, _) in enumerate(LOG_CATEGORIES)],
        f"    N_LOG_CATEGORIES = {len(LOG_CATEGORIES)}",
        "};",
        f"#define LOG_CATEGORY_NAMES {{{', '.join(chr(34) + n + chr(34) for n, _ in LOG_CATEGORIES)}}}",
        "",
        "enum {",
        "    VR_time = 0,",
        *[f"    VR_{v.name} = {v.vr},{'' if not v.unit else '  /* [' + v.unit + '] */'}" for v in iface.variables],
        "};",
        "",
        "/* Every variable of the interface, by name; units are SI as declared. */",
        "typedef struct {",
    ]
    for v in iface.variables:
        suffix = "[FMU_STRING_MAX]" if v.type == "String" else (f"[{v.dimension}]" if v.dimension > 1 else "")
        unit = f" [{v.unit}]" if v.unit else ""
        lines.append(f"    {C_TYPE[v.type]} {v.name}{suffix};  /* {v.causality}{unit} */")
    lines += ["} Variables;", "", "#endif", ""]
    return "\n".join(lines)


def c_source(iface: Interface, fmi_version: int) -> str:
    """variables.c: the value-reference table (per FMI version: FMI 2 flattens arrays) and start values."""
    def bound(x):
        return repr(float(x)) if x is not None else "0.0"

    lines = [
        f"/* Generated by {GENERATOR} from {iface.source.name} of {iface.model_name} for FMI {fmi_version}: "
        "do not edit. */",
        '#include <stddef.h>',
        '#include <string.h>',
        '#include "fmi/fmu_glue.h"',
        "",
        "/* name, type, causality, tunable, offset, count (array elements behind the value reference),",
        " * has_min, min, has_max, max; a NULL name is a value reference this FMI version does not use. */",
        "const VariableInfo VARIABLE_INFO[N_VARIABLES] = {",
        '    {"time", TYPE_FLOAT64, CAUSALITY_INDEPENDENT, false, 0, 1, false, 0.0, false, 0.0},',
    ]
    caus = {"parameter": "CAUSALITY_PARAMETER", "calculatedParameter": "CAUSALITY_CALCULATED_PARAMETER",
            "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT", "local": "CAUSALITY_LOCAL"}
    for v in iface.variables:
        tunable = "true" if v.variability == "tunable" else "false"
        limits = (f"{'true' if v.min is not None else 'false'}, {bound(v.min)}, "
                  f"{'true' if v.max is not None else 'false'}, {bound(v.max)}")
        for element_name, vr, i in v.elements():
            if fmi_version == 3 and i > 0:
                lines.append(f"    {{NULL, {C_ENUM[v.type]}, {caus[v.causality]}, false, 0, 0, false, 0.0, false, 0.0}},"
                             f"  /* vr {vr}: part of {v.name} in FMI 3 */")
                continue
            count = v.dimension if fmi_version == 3 else 1
            offset = f"offsetof(Variables, {v.name})" + (f" + {i} * sizeof(double)" if i else "")
            lines.append(f'    {{"{element_name}", {C_ENUM[v.type]}, {caus[v.causality]}, {tunable}, {offset}, {count}, '
                         f"{limits}}},")
    lines += ["};", "", "void variables_set_start(Variables *v)", "{"]
    for v in iface.variables:
        if v.type == "String":
            lines.append(f"    strncpy(v->{v.name}, {_c_literal(v)}, FMU_STRING_MAX - 1);")
        elif v.dimension > 1:
            lines.append(f"    for (int i = 0; i < {v.dimension}; i++) v->{v.name}[i] = {_c_literal(v)};")
        else:
            lines.append(f"    v->{v.name} = {_c_literal(v)};")
    lines += ["}", ""]
    return "\n".join(lines)


def markdown(iface: Interface) -> str:
    """docs/interfaces/<Fmu>.md: one table of the variables."""
    def start(v):
        if v.start is None:
            return ""
        if v.type == "Real" and v.display_unit:
            factor = UNITS[v.unit]["display"][v.display_unit]
            return f"{_fmt(v.start)} ({v.start * factor:.6g} {v.display_unit})"
        if v.type == "String":
            return f'"{v.start}"'
        return _fmt(v.start)

    def unit(v):
        if not v.unit:
            return ""
        return v.unit + (f" (display {v.display_unit})" if v.display_unit else "")

    lines = [
        f"# {iface.model_name}",
        "",
        f"<!-- Generated by {GENERATOR} from sources/{iface.model_name}/interface.toml: do not edit. -->",
        "",
        iface.description,
        "",
        f"FMI 2.0 and 3.0 co-simulation; model identifier `{iface.model_name}`; "
        f"instantiation token `{iface.token}`. Value reference 0 is `time` (declared in FMI 3 only). "
        "FMU state get/set and serialization are supported. An input marked *required* must be connected in a "
        "scenario (its start value is no working default; the model description lists them in its shovelsim "
        "annotation).",
        "",
        "| name | vr | causality | variability | type | unit | start | min | max | description |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in iface.variables:
        name = v.name if v.dimension == 1 else f"{v.name}[{v.dimension}]"
        lines.append(
            f"| `{name}` | {v.vr} | {v.causality}{' (*required*)' if v.required else ''} | {v.variability} | {v.type} | {unit(v)} | {start(v)} | "
            f"{'' if v.min is None else _fmt(v.min)} | {'' if v.max is None else _fmt(v.max)} | "
            f"{escape(v.description).replace('|', '/')} |")
    if iface.groups:
        lines += ["", "## Connector groups", "",
                  "Wired whole in a scenario (`\"a.group -> b.group\"`; members pair up by member name; FMI 3 "
                  "terminals, FMI 2 the shovelsim annotation).", "",
                  "| group | causality | members (member = variable) | description |", "|---|---|---|---|"]
        for g in iface.groups:
            members = ", ".join(m if m == v else f"{m} = `{v}`" for m, v in g.members.items())
            lines.append(f"| `{g.name}` | {g.causality} | {members} | {escape(g.description)} |")
    return "\n".join(lines) + "\n"
