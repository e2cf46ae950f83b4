"""Scenario files: which FMUs, their parameters, connections, rates, stop time, what to record.

    extends = "truck-loading.toml"   # optional: start from that scenario (relative to this file); the
                                     # tables here merge into its tables, any other value replaces
    [scenario]
    name = "truck-loading"
    stop_time = 120.0        # [s]
    base_step = 0.001        # [s]; every FMU's step is an integer multiple of it
    record_interval = 0.01   # [s]
    reported = "method_ii"   # optional: the PayloadEstimator whose pass estimates are the reported payload
    roles = { plant = "plant" }  # optional: the instance of each role (ROLES) the report and campaigns read;
                             # by default the instance of the role's name

    [fmus.plant]
    fmu = "ShovelPlantRigid"  # a built FMU (fmus/fmi<N>/<name>.fmu) or a path relative to the scenario
    fmi_version = 2           # optional, default 2
    step = 0.001
    parameters = { payload_mass = 0.0 }

    [wiring]
    connections = ["drives.torques -> plant.torques",               # connector group -> group
                   "operator.hoist_brake -> drives.hoist_brake", ...]  # output -> input

    [record]
    variables = ["plant.theta1", "processor.rope_tension", ...]

Every problem is one line naming the file and the key (:class:`ScenarioError`).
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from xml.etree import ElementTree

from fmpy import read_model_description

from shovelsim.errors import ShovelsimError
from shovelsim.paths import ROOT, fmu_path
from shovelsim.codegen.fmi_interface import TOOL
from shovelsim.sim.fmu import binary_problem, kind


SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # a name that is one folder, never a path
MAX_TICKS = 1e9  # base steps in a run: 11.6 days at 1 ms; beyond, a typo (base_step = 1e-300) would run for ever
MAX_RECORD_BYTES = 4 * 2**30  # the record held in memory: rows x columns x 8 bytes
MAX_EXTENDS = 32  # scenarios in an extends chain


class ScenarioError(ShovelsimError, ValueError):
    """A broken scenario: the message is one line that names the file and the key."""


@dataclass
class FmuSpec:
    name: str
    path: Path
    step: float
    ratio: int                      # step / base_step
    parameters: dict = field(default_factory=dict)
    variables: dict = field(default_factory=dict)  # name -> fmpy ScalarVariable
    required: set = field(default_factory=set)     # inputs the FMU declares must be connected
    groups: dict = field(default_factory=dict)     # connector group -> {member name: variable}


@dataclass
class Connection:
    source: str
    output: str
    target: str
    input: str
    kind: str  # Real, Integer, Boolean, String


@dataclass
class Scenario:
    path: Path
    name: str
    description: str
    stop_time: float
    base_step: float
    record_interval: float
    fmus: dict[str, FmuSpec]
    connections: list[Connection]
    record: list[tuple[str, str]]
    raw: dict
    roles: dict[str, str] = field(default_factory=dict)  # role -> the instance that plays it

    def role(self, role: str) -> str:
        """The instance that plays ``role`` (one of ROLES); ScenarioError if none does."""
        if role not in self.roles:
            raise ScenarioError(f"{self.path}: no instance plays the {role} role ({ROLES[role]}): name one under "
                                f"[scenario.roles] ({role} = \"instance\")")
        return self.roles[role]

    def column(self, role: str, variable: str) -> str:
        """The record's name of a variable of the instance that plays ``role``: "instance.variable"."""
        return f"{self.role(role)}.{variable}"


# The roles the run report, the campaigns and the studies read, and who plays them. A scenario names the
# instance of each under [scenario.roles]; a role it does not name is played by the instance of the role's
# own name, where there is one.
ROLES = {
    "plant": "the shovel plant: truth motions, rope tension, payload",
    "operator": "the Operator: the cycle table, the truth phases",
    "drives": "the ShovelDrives: the armature currents, a noise seed",
    "loadpin": "the LoadPinSensor: its noise, its mounting angle",
    "processor": "the LoadPinProcessor: the measured rope tension, the mounting offset",
}


def _roles(head: dict, fmus: dict, path: Path) -> dict[str, str]:
    named = _require(head, "roles", dict, "scenario.", path) if "roles" in head else {}
    for role, instance in named.items():
        if role not in ROLES:
            raise ScenarioError(f"{path}: scenario.roles.{role}: unknown role (known: {', '.join(ROLES)})")
        if not isinstance(instance, str) or instance not in fmus:
            raise ScenarioError(f"{path}: scenario.roles.{role}: {instance!r} is not an instance of [fmus] "
                                f"(known: {', '.join(fmus)})")
    return {role: named.get(role, role) for role in ROLES if role in named or role in fmus}


def _require(doc: dict, key: str, types, where: str, path: Path):
    if key not in doc:
        raise ScenarioError(f"{path}: {where}{key} is missing")
    value = doc[key]
    if not isinstance(value, types) or isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        kind = types.__name__ if isinstance(types, type) else " or ".join(t.__name__ for t in types)
        raise ScenarioError(f"{path}: {where}{key} must be a {kind}, not {value!r}")
    return value


def _known_keys(doc: dict, known: set, where: str, path: Path) -> None:
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ScenarioError(f"{path}: {where}{unknown[0]}: unknown key (expected one of {', '.join(sorted(known))})")


def as_float(value) -> float:
    """A TOML number as a float: an integer too large for a float (400 digits) is infinite, not an OverflowError."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _finite_positive(value, key: str, path: Path) -> float:
    value = as_float(value)
    if not (math.isfinite(value) and value > 0):
        raise ScenarioError(f"{path}: {key} must be a positive finite number, not {value!r}")
    return value


def check_value(var, value, key: str, path: Path):
    """A parameter or start value against its variable's declaration: type, finite, [min, max]."""
    type_ = kind(var)
    expected = {"Real": (int, float), "Integer": int, "Boolean": bool, "String": str}[type_]
    if not isinstance(value, expected) or (isinstance(value, bool) and type_ != "Boolean"):
        raise ScenarioError(f"{path}: {key}: {value!r} is not a {type_}")
    if type_ in ("Real", "Integer"):
        unit = f" {var.unit}" if getattr(var, "unit", None) else ""
        if not math.isfinite(as_float(value)):
            raise ScenarioError(f"{path}: {key}: {_short(value)} is not finite")
        if type_ == "Integer" and not -2**31 <= value < 2**31:
            raise ScenarioError(f"{path}: {key}: {_short(value)} is beyond a 32-bit Integer")
        low = None if var.min is None else float(var.min)
        high = None if var.max is None else float(var.max)
        if low is not None and value < low:
            raise ScenarioError(f"{path}: {key}: {value!r}{unit} is below its minimum {low:g}{unit}")
        if high is not None and value > high:
            raise ScenarioError(f"{path}: {key}: {value!r}{unit} is above its maximum {high:g}{unit}")


def _short(value) -> str:
    """A value for a message: a 400-digit integer as its first digits."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def fmu_annotations(fmu_file: Path) -> tuple[set[str], dict[str, dict[str, str]]]:
    """What the FMU declares beyond its variables: the inputs a scenario must connect (the shovelsim tool
    annotation) and its connector groups (FMI 3 terminals, or FMI 2 terminals in that annotation), each
    group as member name -> variable. Nothing for an FMU that declares neither."""
    required, groups = set(), {}
    try:
        with zipfile.ZipFile(fmu_file) as zf:
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
            names = set(zf.namelist())
            terminals = (ElementTree.fromstring(zf.read("terminalsAndIcons/terminalsAndIcons.xml"))
                         if "terminalsAndIcons/terminalsAndIcons.xml" in names else None)
    except (OSError, KeyError, zipfile.BadZipFile, ElementTree.ParseError):
        return required, groups
    tools = [*root.iterfind(f"VendorAnnotations/Tool[@name='{TOOL}']"),
             *root.iterfind(f"Annotations/Annotation[@type='{TOOL}']")]
    for tool in tools:
        for inputs in tool.iterfind("Declarations/Inputs"):
            required.update(inputs.get("required", "").split())
    found = [*(terminals.iterfind("Terminals/Terminal") if terminals is not None else []),
             *(t for tool in tools for t in tool.iterfind("Declarations/Terminal"))]
    for terminal in found:
        groups[terminal.get("name")] = {m.get("memberName") or m.get("variableName"): m.get("variableName")
                                        for m in terminal.iterfind("TerminalMemberVariable")}
    return required, groups


def _pairs(left: str, right: str, path: Path, where: str, fmus: dict) -> list[tuple[str, str, str, str]]:
    """(source, output, target, input) of a connection: one variable to one, or a connector group to a
    group, whose members pair up by member name (both groups must have the same members)."""
    src, out = _split(left, path, where, fmus, groups=True)
    dst, inp = _split(right, path, where, fmus, groups=True)
    group_o, group_i = fmus[src].groups.get(out), fmus[dst].groups.get(inp)
    if group_o is None and group_i is None:
        return [(src, out, dst, inp)]
    if group_o is None or group_i is None:
        raise ScenarioError(f"{path}: {where}: {left if group_o else right} is a connector group: connect it to a "
                            "group, or connect its variables one by one")
    for ref, spec, group, causality in ((left, fmus[src], group_o, "output"), (right, fmus[dst], group_i, "input")):
        if spec.variables[next(iter(group.values()))].causality != causality:
            raise ScenarioError(f"{path}: {where}: {ref} is a group of {'inputs' if causality == 'output' else 'outputs'}, "
                                f"not of {causality}s")
    if set(group_o) != set(group_i):
        lacks = [f"{name} lacks {', '.join(sorted(set(other) - set(group)))}"
                 for name, group, other in ((left, group_o, group_i), (right, group_i, group_o)) if set(other) - set(group)]
        raise ScenarioError(f"{path}: {where}: the groups' members differ: {'; '.join(lacks)}")
    return [(src, group_o[member], dst, group_i[member]) for member in group_i]


def _connect(src: str, out: str, dst: str, inp: str, connections: list, path: Path, where: str,
             fmus: dict) -> Connection:
    """One checked connection: direction, type, unit, the input not yet connected."""
    left, right = f"{src}.{out}", f"{dst}.{inp}"
    vo, vi = fmus[src].variables[out], fmus[dst].variables[inp]
    if vo.causality != "output":
        raise ScenarioError(f"{path}: {where}: {left} is a {vo.causality}, not an output")
    if vi.causality != "input":
        raise ScenarioError(f"{path}: {where}: {right} is a {vi.causality}, not an input")
    if kind(vo) != kind(vi):
        raise ScenarioError(f"{path}: {where}: type mismatch, {left} is {kind(vo)} but {right} is {kind(vi)}")
    if (vo.unit or vi.unit) and vo.unit != vi.unit and kind(vo) == "Real":
        raise ScenarioError(f"{path}: {where}: unit mismatch, {left} is [{vo.unit or '-'}] but {right} is "
                            f"[{vi.unit or '-'}]")
    if any(c.target == dst and c.input == inp for c in connections):
        raise ScenarioError(f"{path}: {where}: {right} is already connected")
    return Connection(src, out, dst, inp, kind(vo))


def _multiple(step: float, base: float) -> int | None:
    if not step / base < 2**53:  # beyond, no integer multiple is exact (and inf or NaN has none)
        return None
    ratio = round(step / base)
    return ratio if ratio >= 1 and abs(ratio * base - step) <= 1e-9 * step else None


def _split(ref, path: Path, where: str, fmus: dict, groups: bool = False) -> tuple[str, str]:
    """``fmu.variable`` (or, with ``groups``, ``fmu.group``) checked against the scenario's FMUs."""
    if not isinstance(ref, str) or "." not in ref:
        raise ScenarioError(f"{path}: {where}: {ref!r} is not 'fmu.variable'")
    instance, variable = ref.split(".", 1)
    if instance not in fmus:
        raise ScenarioError(f"{path}: {where}: unknown FMU {instance!r} (known: {', '.join(fmus)})")
    if variable not in fmus[instance].variables and not (groups and variable in fmus[instance].groups):
        raise ScenarioError(f"{path}: {where}: {instance} has no variable {variable!r}"
                            + (f" nor connector group (groups: {', '.join(fmus[instance].groups) or 'none'})"
                               if groups else ""))
    return instance, variable


def read_toml(path: Path, error: type[ValueError], what: str) -> dict:
    """The TOML document at path, or one line naming the file (error: the exception class to raise)."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder, not a {what} file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise error(f"{path}: no such {what} file") from err
    except UnicodeDecodeError as err:
        raise error(f"{path}: not a text file (not UTF-8 at byte {err.start})") from err
    except OSError as err:
        raise error(f"{path}: cannot be read: {err.strerror or err}") from err
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from err


def merge(base: dict, override: dict) -> dict:
    """``override`` laid over ``base``: tables merge key by key, anything else (lists too) replaces."""
    out = dict(base)
    for key, value in override.items():
        out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _anchor_paths(doc: dict, folder: Path) -> None:
    """A scenario's relative FMU paths made absolute against its own folder, so that a scenario extending it
    from elsewhere finds the same FMUs."""
    fmus = doc.get("fmus")
    for spec in fmus.values() if isinstance(fmus, dict) else ():
        ref = spec.get("fmu") if isinstance(spec, dict) else None
        if isinstance(ref, str) and ref.endswith(".fmu") and not Path(ref).is_absolute():
            spec["fmu"] = str((folder / ref).resolve())


def read_document(path: Path, seen: tuple = ()) -> dict:
    """The scenario document with its ``extends = "other.toml"`` chain resolved (relative to the file); a
    relative FMU path is relative to the file that names it."""
    doc = read_toml(path, ScenarioError, "scenario")
    _anchor_paths(doc, Path(path).parent)
    parent = doc.pop("extends", None)
    if parent is None:
        return doc
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: extends must be a file name, not {parent!r}")
    base_path = (path.parent / parent).resolve()
    if base_path in seen:
        raise ScenarioError(f"{path}: extends {parent}: the chain of extends comes back to {base_path.name}")
    if len(seen) + 1 >= MAX_EXTENDS:
        raise ScenarioError(f"{path}: extends {parent}: a chain of more than {MAX_EXTENDS} scenarios")
    if not base_path.is_file():
        raise ScenarioError(f"{path}: extends: no such scenario {base_path}")
    return merge(read_document(base_path, seen + (Path(path).resolve(),)), doc)


def load(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Read and check a scenario; ``overrides`` maps ``fmu.parameter`` to a value."""
    path = Path(path)
    doc = read_document(path)
    _known_keys(doc, {"scenario", "fmus", "wiring", "record"}, "", path)
    head = _require(doc, "scenario", dict, "", path)
    name = _require(head, "name", str, "scenario.", path)
    if not SAFE_NAME.fullmatch(name):
        raise ScenarioError(f"{path}: scenario.name: {name!r} is not a folder name (letters, digits, '.', '_', '-'; "
                            "it names the output folder)")
    _known_keys(head, {"name", "description", "stop_time", "base_step", "record_interval", "truck_target", "reported",
                       "roles"}, "scenario.", path)
    stop_time = _finite_positive(_require(head, "stop_time", (int, float), "scenario.", path), "scenario.stop_time", path)
    base = _finite_positive(_require(head, "base_step", (int, float), "scenario.", path), "scenario.base_step", path)
    record_interval = _finite_positive(_require(head, "record_interval", (int, float), "scenario.", path)
                                       if "record_interval" in head else base, "scenario.record_interval", path)
    description = _require(head, "description", str, "scenario.", path) if "description" in head else ""
    if "truck_target" in head:
        _finite_positive(_require(head, "truck_target", (int, float), "scenario.", path), "scenario.truck_target", path)
    if _multiple(record_interval, base) is None:
        raise ScenarioError(f"{path}: scenario.record_interval {record_interval} is not a multiple of base_step {base}")
    if record_interval > stop_time:
        raise ScenarioError(f"{path}: scenario.record_interval {record_interval:g} s is longer than stop_time "
                            f"{stop_time:g} s")
    if stop_time / base > MAX_TICKS:
        raise ScenarioError(f"{path}: scenario.stop_time {stop_time:g} s is {stop_time / base:.3g} base steps of "
                            f"{base:g} s, more than the {MAX_TICKS:.0e} a run takes")

    declared = _require(doc, "fmus", dict, "", path)
    if not declared:
        raise ScenarioError(f"{path}: fmus: no FMU declared (a [fmus.<instance>] table each)")
    fmus = {instance: _fmu_spec(instance, spec, base, path) for instance, spec in declared.items()}
    for ref, value in (overrides or {}).items():  # --set: the same checks as the file's parameters
        instance, variable = _split(ref, path, f"--set {ref}", fmus)
        var = fmus[instance].variables[variable]
        if var.causality not in ("parameter", "input"):
            raise ScenarioError(f"{path}: --set {ref}: is a {var.causality}, not a parameter or input")
        check_value(var, value, f"--set {ref}", path)
        if variable in fmus[instance].required:
            raise ScenarioError(f"{path}: --set {ref}: input {variable} must be connected (its FMU declares it "
                                "required), not set")
        fmus[instance].parameters[variable] = value
    connections = _wiring(doc, fmus, path)
    _check_inputs(fmus, connections, path)

    reported = head.get("reported")
    if reported is not None and (not isinstance(reported, str) or reported not in fmus
                                 or fmus[reported].path.stem != "PayloadEstimator"):
        raise ScenarioError(f"{path}: scenario.reported: {reported!r} is not a PayloadEstimator of the scenario "
                            f"(known: {', '.join(n for n, f in fmus.items() if f.path.stem == 'PayloadEstimator')})")

    record_doc = _require(doc, "record", dict, "", path) if "record" in doc else {}
    _known_keys(record_doc, {"variables"}, "record.", path)
    refs = _require(record_doc, "variables", list, "record.", path) if "variables" in record_doc else []
    record = [_split(ref, path, f"record.variables[{i}]", fmus) for i, ref in enumerate(refs)]
    size = (stop_time / record_interval + 1) * max(len(record), 1) * 8
    if size > MAX_RECORD_BYTES:
        raise ScenarioError(f"{path}: record: {len(record)} variables every {record_interval:g} s over {stop_time:g} s "
                            f"are {size / 2**30:.3g} GiB, more than the {MAX_RECORD_BYTES / 2**30:.0f} GiB a run "
                            "holds: record fewer variables or a longer record_interval")
    return Scenario(path, name, description, stop_time, base, record_interval, fmus, connections,
                    record, doc, _roles(head, fmus, path))


def _fmu_spec(instance: str, spec, base: float, path: Path) -> FmuSpec:
    """One [fmus.<instance>] table: the FMU file, its step against the base step, its checked parameters."""
    where = f"fmus.{instance}."
    if not isinstance(spec, dict):
        raise ScenarioError(f"{path}: fmus.{instance} must be a table")
    _known_keys(spec, {"fmu", "fmi_version", "step", "parameters"}, where, path)
    ref = _require(spec, "fmu", str, where, path)
    version = spec.get("fmi_version", 2)
    if version not in (2, 3):
        raise ScenarioError(f"{path}: {where}fmi_version must be 2 or 3, not {version!r}")
    fmu_file = (path.parent / ref) if ref.endswith(".fmu") else fmu_path(ref, version)
    if not fmu_file.exists():
        raise ScenarioError(f"{path}: {where}fmu: no FMU {ref!r} ({fmu_file}; run 'make fmus')")
    step = _finite_positive(_require(spec, "step", (int, float), where, path), f"{where}step", path)
    ratio = _multiple(step, base)
    if ratio is None:
        raise ScenarioError(f"{path}: {where}step {step} s is not an integer multiple of scenario.base_step {base} s")
    params = dict(_require(spec, "parameters", dict, where, path)) if "parameters" in spec else {}
    try:  # validated here with the project's own checks, so that a problem names the scenario key
        stat = fmu_file.stat()
        variables, required, groups, problem = _declarations(str(fmu_file.resolve()), stat.st_mtime_ns, stat.st_size)
    except Exception as err:
        raise ScenarioError(f"{path}: {where}fmu: {fmu_file} has no readable modelDescription.xml: "
                            f"{(str(err) or type(err).__name__).splitlines()[0]}") from err
    if problem:
        raise ScenarioError(f"{path}: {where}fmu: {fmu_file.name} {problem}")
    for pname, value in params.items():
        var = variables.get(pname)
        if var is None:
            raise ScenarioError(f"{path}: {where}parameters.{pname}: {instance} has no variable {pname!r}")
        if var.causality not in ("parameter", "input"):
            raise ScenarioError(f"{path}: {where}parameters.{pname}: is a {var.causality}, not a parameter or input")
        check_value(var, value, f"{where}parameters.{pname}", path)
    return FmuSpec(instance, fmu_file, step, ratio, params, dict(variables), set(required),
                   {name: dict(members) for name, members in groups.items()})


@functools.lru_cache(maxsize=64)
def _declarations(fmu_file: str, modified_ns: int, size: int) -> tuple[dict, set, dict, str | None]:
    """An FMU's variables by name, its required inputs, connector groups and why its binary could not load here
    (fmu.binary_problem), read once per version of the file (its path, modification time and size): a campaign
    loads its scenario for every run."""
    md = read_model_description(fmu_file, validate=False)
    problem = binary_problem(Path(fmu_file), md.coSimulation.modelIdentifier, int(md.fmiVersion[0]))
    return ({v.name: v for v in md.modelVariables}, *fmu_annotations(Path(fmu_file)), problem)


def _wiring(doc: dict, fmus: dict, path: Path) -> list[Connection]:
    """[wiring] connections, each one pair or a connector group's pairs, every pair checked."""
    connections = []
    wiring = _require(doc, "wiring", dict, "", path) if "wiring" in doc else {}
    _known_keys(wiring, {"connections"}, "wiring.", path)
    for i, text in enumerate(_require(wiring, "connections", list, "wiring.", path) if "connections" in wiring else []):
        where = f"wiring.connections[{i}]"
        if not isinstance(text, str) or "->" not in text:
            raise ScenarioError(f"{path}: {where}: {text!r} is not 'fmu.output -> fmu.input'")
        left, right = (part.strip() for part in text.split("->", 1))
        for pair in _pairs(left, right, path, where, fmus):
            connections.append(_connect(*pair, connections, path, where, fmus))
    return connections


def _check_inputs(fmus: dict, connections: list[Connection], path: Path) -> None:
    """Every required input connected; every other input connected, set or given a start value."""
    for instance, spec in fmus.items():
        connected = {c.input for c in connections if c.target == instance}
        for name in sorted(spec.required & set(spec.parameters) - connected):
            raise ScenarioError(f"{path}: fmus.{instance}.parameters.{name}: input {name} must be connected (its FMU "
                                "declares it required), not set")
        for name in sorted(spec.required - connected):
            raise ScenarioError(f"{path}: fmus.{instance}: input {name} must be connected (its FMU declares it "
                                "required: its start value is no working default)")
        for var in spec.variables.values():
            if var.causality == "input" and var.name not in connected and var.name not in spec.parameters \
                    and var.start is None:
                raise ScenarioError(f"{path}: fmus.{instance}: input {var.name} is neither connected nor given "
                                    "a start value")


def default_scenario() -> Path:
    return ROOT / "scenarios" / "truck-loading.toml"
