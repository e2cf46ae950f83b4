"""Regression suites: named cases of scripted operator cycles and what each compares with its golden result.

    [suite]
    name = "cycles"
    description = "..."
    golden = "cycles.golden"        # the goldens' folder, relative to the suite (default <file stem>.golden)
    signal_interval = 0.1           # [s] the compared signals are kept every 0.1 s in the goldens

    [compare]                       # every case's tolerances; a case's own [cases.<name>.compare] replaces keys
    payload = { sigmas = 4.0, abs = 100.0, rel = 0.0 }   # per pass and estimator [kg]
    payload_sigma = { abs = 20.0, rel = 0.1 }            # the stated sigma [kg]
    truck = { sigmas = 4.0, abs = 200.0, rel = 0.0 }     # each truck's reported total [kg]
    flags = true                                         # pass flags, trusted verdict, reporting estimator
    estimators.motor_current = { payload_sigma = { abs = 20.0, rel = 0.4 } }  # an estimator's own tolerances
    [compare.signals]               # a recorded variable = its tolerance tube (csv-compare style)
    "plant.rope_tension" = { time = 0.1, value = 500.0, rel = 0.0 }  # [s], [the variable's unit], of its range

    [cases.truck-loading]
    description = "the shipped truck loading"
    scenario = "../truck-loading.toml"     # relative to the suite file
    cycle = "../cycles/truck-loading.csv"  # the Operator's cycle table
    plant = "ShovelPlantExudyn"            # optional: the plant role played by another built FMU
    set = { "loadpin.noise_rms" = 0.05 }   # optional: parameter overrides
    stop_time = 110.0                      # optional [s] (default: the scenario's)
    quick = true                           # in the quick subset (shovelsim regress --quick; make test)
    [cases.truck-loading-exudyn]
    extends = "truck-loading"              # every key of that case, then this case's own
    plant = "ShovelPlantExudyn"

An estimate is unchanged when |new - golden| <= max(abs, rel |golden|, sigmas * hypot(sigma_new, sigma_golden)):
the noise of a pass is not a regression, a change beyond its stated uncertainty is. A signal is unchanged while
the new curve stays inside the golden's tube: at each instant between the lowest and highest golden value within
``time`` of it, widened by max(``value``, ``rel`` x the golden's range).
"""

from __future__ import annotations

import csv
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from shovelsim.errors import ShovelsimError
from shovelsim.sim import scenario as scenario_mod
from shovelsim.sim.scenario import SAFE_NAME, ScenarioError, read_toml
from shovelsim.studies.campaign import PLANTS, with_plant
from shovelsim.studies.report_run import check_record

CASE_KEYS = {"description", "scenario", "cycle", "plant", "set", "stop_time", "quick", "extends", "compare"}
COMPARE_DEFAULTS = {
    "payload": {"sigmas": 4.0, "abs": 100.0, "rel": 0.0},
    "payload_sigma": {"abs": 20.0, "rel": 0.1},
    "truck": {"sigmas": 4.0, "abs": 200.0, "rel": 0.0},
    "flags": True,
    "estimators": {},  # an estimator's own payload, payload_sigma or flags tolerances
    "signals": {},
}
TOLERANCE_KEYS = {"payload": {"sigmas", "abs", "rel"}, "payload_sigma": {"abs", "rel"},
                  "truck": {"sigmas", "abs", "rel"}}
TUBE_KEYS = {"time", "value", "rel"}
SIGNAL_INTERVAL = 0.1  # [s]
CYCLE_HEADER = "pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck"


class SuiteError(ShovelsimError, ValueError):
    """A broken suite file: one line naming the file and the key."""


@dataclass
class Case:
    """One case: a scenario run with a cycle, a plant and overrides, and the tolerances it is compared with."""
    name: str
    description: str
    scenario: Path
    cycle: Path
    plant: str | None
    overrides: dict
    stop_time: float
    quick: bool
    compare: dict
    trucks: list[list[int]]  # the cycle's passes (1-based) per truck, from its new_truck column

    def spec(self) -> dict:
        """What a worker needs to run the case (plain data: it crosses process boundaries)."""
        return {"case": self.name, "scenario": str(self.scenario), "cycle": str(self.cycle),
                "plant": self.plant, "overrides": self.overrides, "stop_time": self.stop_time,
                "signals": sorted(self.compare["signals"]), "trucks": self.trucks}


@dataclass
class Suite:
    path: Path
    name: str
    description: str
    golden: Path
    signal_interval: float
    cases: dict[str, Case] = field(default_factory=dict)

    def golden_file(self, case: str) -> Path:
        return self.golden / f"{case}.json"


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_compare(path: Path, where: str, compare: dict) -> dict:
    """A [compare] table (or a case's): known keys, non-negative finite tolerances."""
    if not isinstance(compare, dict):
        raise SuiteError(f"{path}: {where}: must be a table")
    for key, value in compare.items():
        if key in TOLERANCE_KEYS:
            if not isinstance(value, dict) or not set(value) <= TOLERANCE_KEYS[key] or not all(
                    _number(v) and v >= 0 for v in value.values()):
                raise SuiteError(f"{path}: {where}.{key}: a table of {', '.join(sorted(TOLERANCE_KEYS[key]))} "
                                 "(non-negative numbers)")
        elif key == "flags":
            if not isinstance(value, bool):
                raise SuiteError(f"{path}: {where}.flags: true or false")
        elif key == "estimators":
            if not isinstance(value, dict):
                raise SuiteError(f"{path}: {where}.estimators: a table of estimator = {{ payload, payload_sigma, "
                                 "flags }}")
            for estimator, own in value.items():
                if not isinstance(own, dict) or not set(own) <= {"payload", "payload_sigma", "flags"}:
                    raise SuiteError(f"{path}: {where}.estimators.{estimator}: a table of payload, payload_sigma, "
                                     "flags")
                _check_compare(path, f"{where}.estimators.{estimator}", own)
        elif key == "signals":
            if not isinstance(value, dict):
                raise SuiteError(f"{path}: {where}.signals: a table of \"instance.variable\" = {{ time, value, rel }}")
            for name, tube in value.items():
                if "." not in name:
                    raise SuiteError(f"{path}: {where}.signals.{name}: expected \"instance.variable\"")
                if not isinstance(tube, dict) or not set(tube) <= TUBE_KEYS or "time" not in tube or not all(
                        _number(v) and v >= 0 for v in tube.values()):
                    raise SuiteError(f"{path}: {where}.signals.{name}: a tube {{ time = s, value = ..., rel = ... }} "
                                     "(time given; non-negative numbers)")
        else:
            raise SuiteError(f"{path}: {where}.{key}: unknown key (expected payload, payload_sigma, truck, flags, "
                             "estimators, signals)")
    return compare


def _merged(base: dict, own: dict) -> dict:
    """A case's compare table over the suite's: a tolerance table replaced key by key, signals name by name."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in own.items():
        out[key] = {**out.get(key, {}), **value} if isinstance(value, dict) else value
    return out


def read_cycle(path: Path, where: str) -> list[list[int]]:
    """The cycle table's passes grouped per truck (its new_truck column; the first pass starts one), checked
    as the Operator will read it (header, numbers)."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = [line for line in f if line.strip() and not line.startswith("#")]
    except (OSError, UnicodeDecodeError) as err:
        raise SuiteError(f"{where}: cycle {path}: cannot be read ({getattr(err, 'strerror', None) or err})") from err
    if not lines or lines[0].strip() != CYCLE_HEADER:
        raise SuiteError(f"{where}: cycle {path}: its first line must be the header {CYCLE_HEADER}")
    trucks: list[list[int]] = []
    for k, row in enumerate(csv.reader(lines[1:]), start=1):
        try:
            values = [float(v) for v in row]
        except ValueError:
            values = []
        if len(values) != 8 or not all(math.isfinite(v) for v in values):
            raise SuiteError(f"{where}: cycle {path}: pass {k}: expected 8 numbers")
        if not trucks or values[7] != 0.0:
            trucks.append([])
        trucks[-1].append(k)
    if not trucks:
        raise SuiteError(f"{where}: cycle {path}: no passes")
    return trucks


def load(path: str | Path) -> Suite:
    """Read and check a suite, every case's scenario, cycle, overrides and signals, before any run."""
    path = Path(path)
    doc = read_toml(path, SuiteError, "suite")
    unknown = sorted(set(doc) - {"suite", "compare", "cases"})
    if unknown:
        raise SuiteError(f"{path}: {unknown[0]}: unknown key (expected suite, compare, cases)")
    head = doc.get("suite")
    if not isinstance(head, dict):
        raise SuiteError(f"{path}: suite is missing")
    unknown = sorted(set(head) - {"name", "description", "golden", "signal_interval"})
    if unknown:
        raise SuiteError(f"{path}: suite.{unknown[0]}: unknown key (expected name, description, golden, "
                         "signal_interval)")
    name = head.get("name")
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
        raise SuiteError(f"{path}: suite.name: give a folder name (letters, digits, '.', '_', '-'), not {name!r}")
    golden = head.get("golden", f"{path.stem}.golden")
    if not isinstance(golden, str) or not golden:
        raise SuiteError(f"{path}: suite.golden: a folder relative to the suite, not {golden!r}")
    interval = head.get("signal_interval", SIGNAL_INTERVAL)
    if not _number(interval) or not 0.001 <= interval <= 10.0:
        raise SuiteError(f"{path}: suite.signal_interval: 0.001..10 s, not {interval!r}")
    compare = _merged(COMPARE_DEFAULTS, _check_compare(path, "compare", doc.get("compare", {})))
    cases = doc.get("cases")
    if not isinstance(cases, dict) or not cases:
        raise SuiteError(f"{path}: cases: give at least one [cases.<name>]")
    suite = Suite(path, name, str(head.get("description", "")), path.parent / golden, float(interval))
    for case in cases:
        suite.cases[case] = _case(path, case, _resolved(path, cases, case), compare)
    return suite


def _resolved(path: Path, cases: dict, name: str, chain: tuple = ()) -> dict:
    """A case's keys with those of the case it extends (transitively) underneath."""
    if not SAFE_NAME.fullmatch(name):
        raise SuiteError(f"{path}: cases.{name}: a case's name is a file name (letters, digits, '.', '_', '-')")
    own = cases.get(name)
    if not isinstance(own, dict):
        raise SuiteError(f"{path}: cases.{name}: must be a table")
    unknown = sorted(set(own) - CASE_KEYS)
    if unknown:
        raise SuiteError(f"{path}: cases.{name}.{unknown[0]}: unknown key (expected one of "
                         f"{', '.join(sorted(CASE_KEYS))})")
    parent = own.get("extends")
    if parent is None:
        return dict(own)
    if not isinstance(parent, str) or parent not in cases:
        raise SuiteError(f"{path}: cases.{name}.extends: {parent!r} is not a case of the suite")
    if parent in chain or parent == name:
        raise SuiteError(f"{path}: cases.{name}.extends: a chain of extends that comes back to {parent!r}")
    base = _resolved(path, cases, parent, chain + (name,))
    merged = {**base, **{k: v for k, v in own.items() if k not in ("set", "compare")}}
    merged["set"] = {**base.get("set", {}), **own.get("set", {})}
    merged["compare"] = _merged(base.get("compare", {}), own.get("compare", {}))
    merged.pop("extends", None)
    merged["quick"] = own.get("quick", False)  # the quick subset names its cases one by one
    return merged


def _case(path: Path, name: str, doc: dict, compare: dict) -> Case:
    """One resolved case, checked: its scenario loads with its plant and overrides and records its signals."""
    where = f"{path}: cases.{name}"
    if not isinstance(doc.get("scenario"), str):
        raise SuiteError(f"{where}.scenario: give the scenario file, relative to the suite")
    scenario = (path.parent / doc["scenario"]).resolve()
    if not scenario.is_file():
        raise SuiteError(f"{where}.scenario: no such scenario {scenario}")
    if not isinstance(doc.get("cycle"), str):
        raise SuiteError(f"{where}.cycle: give the Operator's cycle table (a CSV file, relative to the suite)")
    cycle = (path.parent / doc["cycle"]).resolve()
    trucks = read_cycle(cycle, where)
    plant = doc.get("plant")
    if plant is not None and plant not in PLANTS:
        raise SuiteError(f"{where}.plant: one of {', '.join(PLANTS)}, not {plant!r}")
    overrides = doc.get("set", {})
    if not isinstance(overrides, dict):
        raise SuiteError(f"{where}.set: a table of \"instance.parameter\" = value")
    if not isinstance(doc.get("quick", False), bool):
        raise SuiteError(f"{where}.quick: true or false")
    compare = _merged(compare, _check_compare(path, f"cases.{name}.compare", doc.get("compare", {})))
    try:
        sc = scenario_of(scenario, plant, cycle, overrides)
        check_record(sc)
    except ScenarioError as err:
        raise SuiteError(f"{where}: {err}") from err
    recorded = {f"{i}.{v}" for i, v in sc.record}
    missing = [s for s in compare["signals"] if s not in recorded]
    if missing:
        raise SuiteError(f"{where}.compare.signals: {missing[0]} is not recorded by {scenario.name} (its [record])")
    stop_time = doc.get("stop_time", sc.stop_time)
    if not _number(stop_time) or not 0 < stop_time <= 24 * 3600.0:
        raise SuiteError(f"{where}.stop_time: a positive number of seconds, at most 86400, not {stop_time!r}")
    return Case(name, str(doc.get("description", "")), scenario, cycle, plant, dict(overrides), float(stop_time),
                bool(doc.get("quick", False)), compare, trucks)


def scenario_of(scenario: Path, plant: str | None, cycle: Path, overrides: dict):
    """The loaded (checked) scenario a case runs: its plant swapped in, its cycle and overrides applied."""
    base = scenario_mod.load(scenario)
    with tempfile.TemporaryDirectory() as scratch:
        swapped = with_plant(base, scenario, plant, Path(scratch)) if plant else scenario
        return scenario_mod.load(swapped, {**overrides, base.column("operator", "cycle_file"): str(cycle)})


def check_overrides(suite: Suite, cases: list[str], overrides: dict) -> None:
    """``--set`` overrides, checked against every case's scenario (as run would) before any case runs."""
    for name in cases:
        case = suite.cases[name]
        try:
            scenario_of(case.scenario, case.plant, case.cycle, {**case.overrides, **overrides})
        except ScenarioError as err:
            raise SuiteError(f"--set: case {name}: {err}") from err
