"""Regression campaigns: many runs of a scenario over sampled conditions.

    [campaign]
    name = "default"
    scenario = "../truck-loading.toml"   # relative to the campaign file
    runs = 100                            # (sampling = "grid": every combination of the [vary] lists)
    seed = 2026
    passes_per_run = 4                    # a run loads this many passes: 4 = a whole truck
    lead_in_swings = 1                    # empty swings before them: the previous truck's last return
    stop_time = 100.0                     # [s] per run (default 24 s per pass)
    passes_per_truck = 4                  # single-pass runs only: consecutive runs make a truck

    [vary]                                # a list: uniform choice; a table {min, max}: uniform range
    payload_kg = { min = 20000, max = 130000 }     # per pass
    swing_deg = { min = 45, max = 150 }            # per pass
    brake_in_swing = [false, true]                 # per pass
    dig_resistance_N = [100000, 150000]            # per pass
    mount_error_deg = { min = -2.0, max = 2.0 }    # per run, as every key below
    noise_seed = { min = 1, max = 1000000 }
    plant = ["ShovelPlantRigid", "ShovelPlantExudyn"]  # the scenario's plant swapped (scenario extends)
    noise_rms = [0.05, 0.09]              # load-pin bridge noise (default: the sensor's)
    "plant.rope_damping_ratio" = [0.02, 0.05, 0.1]  # any parameter of any FMU of the scenario
    "plant.dipper_mass" = { min = 48500.0, max = 51500.0 }

    [thresholds]    # "<method>[@<plant>][.<condition>].<statistic>" = limit [%], or [low, high]
    "reported@ShovelPlantExudyn.pass_p95" = 1.0
    "reported.coverage" = [90.0, 98.0]

``lead_in_swings`` (default 0) starts each run with that many empty swings (truck and back, 90 deg),
as every truck but a shift's first starts after the previous truck's last return swing: the estimator's
tare has its first empty swing before the first pass. They are not passes of the run and take
``STOP_TIME_PER_PASS`` each on top of ``stop_time``. 0 is a shift's cold start. ``[vary]`` may draw it per run
instead (``lead_in_swings = [0, 1, 1, 1]``: a quarter of the runs a cold start).

``method`` is an estimator instance of the scenario or ``reported`` (the scenario's reported payload);
``condition`` is ``all``, ``brake``, ``nobrake``; statistics are listed in
:data:`shovelsim.studies.campaign_report.STATISTICS`.

``shovelsim campaign FILE [--out DIR] [--runs N] [--workers N] [--dask ADDRESS]`` runs it on all local cores
(or on an existing Dask cluster) with a progress bar. A run's identity is a hash of everything it
depends on (its conditions, the scenario documents, the FMU binaries, the stop time), so a changed
campaign never reuses a stale result; a finished run (a readable ``runs/<id>/result.json``, written
atomically) is not run again; a failing run writes ``runs/<id>/error.txt`` and the others go on.
Then it writes the report and exits non-zero when a threshold is breached, naming it and the
condition that breaks it.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import math
import multiprocessing
import os
import socket
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shovelsim import files
from shovelsim.errors import ShovelsimError, check_interrupted, exit_reason
from shovelsim.sim.scenario import SAFE_NAME, _short

PASS_VARIABLES = ("payload_kg", "swing_deg", "brake_in_swing", "dig_resistance_N")
RUN_VARIABLES = ("mount_error_deg", "noise_seed", "plant", "noise_rms", "lead_in_swings")
VARIABLES = PASS_VARIABLES + RUN_VARIABLES
DEFAULTS = {"payload_kg": 100000.0, "swing_deg": 90.0, "brake_in_swing": False, "dig_resistance_N": 150000.0,
            "mount_error_deg": 0.0, "noise_seed": 1, "plant": None, "noise_rms": None,
            "lead_in_swings": None}  # None: the campaign's lead_in_swings
PLANTS = ("ShovelPlantRigid", "ShovelPlantExudyn")
STOP_TIME_PER_PASS = 24.0  # [s] dig, loaded swing, dump, return and a margin
LEAD_IN_ROW = "0.0,3.0,0.0,90.0,0,1.0"  # an empty swing: payload, dig_s, resistance, swing_deg, brake, dump_s
CYCLE_HEADER = "pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck"
MAX_RUNS = 1_000_000  # runs in one campaign: their specs are held in memory and in campaign.json
MAX_PASSES_PER_RUN = 60  # the Operator's cycle table holds 64 rows (sources/Operator/model.h), lead-in swings too
MAX_LEAD_IN_SWINGS = 4


def _payload_limit() -> float:
    """[kg] the heaviest pass a campaign may ask for: the Operator's payload_limit (from the machine file)."""
    from shovelsim import machine
    return machine.fmu_defaults()["payload_limit"]


# What each built-in variable may take: (kind, low, high, unit); bool for a flag, int for a seed, else a number.
# The bounds are the Operator's and the sensor's own (a value outside fails every run), checked before any run.
VALUE_RULES = {
    "payload_kg": (float, 0.0, _payload_limit, "kg"),
    "swing_deg": (float, 1.0, 360.0, "deg"),  # the Operator's cycle table: |swing_deg| <= 360
    "brake_in_swing": (bool, None, None, ""),
    "dig_resistance_N": (float, 0.0, 2.0e6, "N"),  # the hoist's stall pull is about 1.5 MN
    "mount_error_deg": (float, -30.0, 30.0, "deg"),
    "noise_seed": (int, 0, 2**31 - 1, ""),
    "noise_rms": (float, 0.0, 1.0, ""),  # the LoadPinSensor's noise_rms bounds
    "lead_in_swings": (int, 0, MAX_LEAD_IN_SWINGS, ""),  # per run: 0 is a shift's cold start
}


@dataclass
class Campaign:
    path: Path
    name: str
    scenario: Path
    runs: int
    seed: int
    stop_time: float
    passes_per_truck: int
    vary: dict
    thresholds: dict[str, object]  # key -> limit (|value| <= limit) or (low, high)
    sampling: str = "random"  # or "grid": every combination of the lists in [vary]
    passes_per_run: int = 1
    lead_in_swings: int = 0  # empty swings before each run's passes (the previous truck's last return)

    @property
    def parameters(self) -> list[str]:
        """The varied FMU parameters ("instance.variable")."""
        return [k for k in self.vary if "." in k]


class CampaignError(ShovelsimError, ValueError):
    """A broken campaign file: one line naming the file and the key."""


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a campaign (the signal's exception is its cause): queued runs cancelled,
    running ones ended, finished ones kept; the message says how to resume."""


def claim_folder(out_dir: Path, name: str) -> Path:
    """The campaign's output folder, checked before any run: absent, empty, or this campaign's (its campaign.json
    names it). Another campaign's folder, or one with other files, is refused (nothing in it would be safe)."""
    from shovelsim.studies.campaign_report import ReportError, campaign_info

    real, entries = files.output_folder(out_dir)
    if not entries or entries == [files.LOCK]:
        return real
    if "campaign.json" not in entries:
        raise files.foreign_files(Path(out_dir), [e for e in entries if e != files.LOCK], "a campaign's")
    try:
        info = campaign_info(real)
    except ReportError as err:
        raise CampaignError(f"--out {out_dir}: {err}") from err
    if info["name"] != name:
        raise CampaignError(f"--out {out_dir}: holds the runs of campaign {info['name']!r}, not {name!r}: choose "
                            "another folder")
    return real


def _check_value(path: Path, key: str, value) -> None:
    """One value of a built-in variable against VALUE_RULES (one line naming the key)."""
    from shovelsim.sim.scenario import as_float
    kind, low, high, unit = VALUE_RULES[key]
    if kind is bool:
        if not isinstance(value, bool):
            raise CampaignError(f"{path}: vary.{key}: {value!r} is not true or false")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and not isinstance(value, int)):
        raise CampaignError(f"{path}: vary.{key}: {value!r} is not {'an integer' if kind is int else 'a number'}")
    high = high() if callable(high) else high
    number = as_float(value)
    if not math.isfinite(number) or not low <= number <= high:
        raise CampaignError(f"{path}: vary.{key}: {_short(value)} {unit} is outside {low:g}..{high:g} {unit}".replace("  ", " ").rstrip())


def _check_vary(path: Path, vary: dict, sc) -> None:
    """The varied variables against the loaded scenario ``sc`` and the plants the campaign swaps in."""
    from shovelsim.sim.scenario import FmuSpec, ScenarioError, check_value

    parameters = [k for k in vary if "." in k]
    variants = []  # the scenario with each plant the campaign runs: a parameter must exist in one of them
    if parameters:
        from shovelsim.paths import fmu_path
        variants.append(sc.fmus)
        for plant in vary.get("plant", []) if isinstance(vary.get("plant"), list) else []:
            if plant in PLANTS and "plant" in sc.roles:
                from fmpy import read_model_description
                md = read_model_description(str(fmu_path(plant, 2)), validate=False)
                variables = {v.name: v for v in md.modelVariables}
                instance = sc.role("plant")
                variants.append({**sc.fmus, instance: FmuSpec(instance, fmu_path(plant, 2), 0.0, 1, {}, variables)})
    for key, spec in vary.items():
        if key not in VARIABLES and "." not in key:
            raise CampaignError(f"{path}: vary.{key}: unknown variable (known: {', '.join(VARIABLES)}, or "
                                "\"instance.parameter\" of the scenario)")
        ok = (isinstance(spec, list) and spec) or (isinstance(spec, dict) and set(spec) == {"min", "max"}
                                                    and all(isinstance(spec[k], (int, float))
                                                            and not isinstance(spec[k], bool) for k in spec)
                                                    and spec["min"] <= spec["max"])
        if not ok:
            raise CampaignError(f"{path}: vary.{key}: give a non-empty list or {{ min = ..., max = ... }}")
        if key in VALUE_RULES:
            if isinstance(spec, dict) and VALUE_RULES[key][0] is bool:
                raise CampaignError(f"{path}: vary.{key}: a flag takes a list ([false, true]), not a range")
            for value in spec if isinstance(spec, list) else (spec["min"], spec["max"]):
                _check_value(path, key, value)
        if key == "plant" and (not isinstance(spec, list) or any(v not in PLANTS for v in spec)):
            raise CampaignError(f"{path}: vary.plant: a list of {', '.join(PLANTS)}")
        if "." in key:
            instance, name = key.split(".", 1)
            if instance not in variants[0]:
                raise CampaignError(f"{path}: vary.{key}: the scenario has no FMU {instance!r} "
                                    f"(known: {', '.join(variants[0])})")
            found = [f[instance].variables[name] for f in variants if name in f[instance].variables
                     and f[instance].variables[name].causality in ("parameter", "input")]
            if not found:
                raise CampaignError(f"{path}: vary.{key}: {instance} has no parameter {name!r}")
            values = spec if isinstance(spec, list) else [spec["min"], spec["max"]]
            for value in values:  # type, finite and [min, max] of every FMU the campaign applies it to
                for var in found:
                    try:
                        check_value(var, value, f"vary.{key}", path)
                    except ScenarioError as err:
                        raise CampaignError(str(err)) from err


def _check_thresholds(path: Path, thresholds: dict, methods: set[str], plants: list[str]) -> dict:
    """Each threshold's method (an estimator of the scenario, or "reported"), plant (one the campaign
    runs), condition and statistic, and its value: a number or [low, high]."""
    from shovelsim.studies.campaign_report import CONDITIONS, STATISTICS

    out = {}
    for key, value in thresholds.items():
        parts = key.split(".")
        ok_value = (isinstance(value, (int, float)) and not isinstance(value, bool)) or (
            isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                                 for v in value) and value[0] <= value[1])
        if not ok_value or len(parts) not in (2, 3):
            raise CampaignError(f"{path}: thresholds.{key}: expected \"method[.condition].statistic\" = number "
                                "or [low, high]")
        from shovelsim.sim.scenario import as_float
        limits = [as_float(v) for v in (value if isinstance(value, list) else [value])]
        if not all(math.isfinite(v) for v in limits) or (not isinstance(value, list) and limits[0] < 0):
            raise CampaignError(f"{path}: thresholds.{key}: {value!r}: a limit is a finite number, an upper limit "
                                "not negative")
        statistic = parts[-1]
        if statistic not in STATISTICS:
            raise CampaignError(f"{path}: thresholds.{key}: unknown statistic {statistic!r} "
                                f"(known: {', '.join(STATISTICS)})")
        if len(parts) == 3 and parts[1] not in CONDITIONS:
            raise CampaignError(f"{path}: thresholds.{key}: unknown condition {parts[1]!r} "
                                f"(known: {', '.join(CONDITIONS)})")
        method, _, plant = parts[0].partition("@")
        if plant and plant not in PLANTS:
            raise CampaignError(f"{path}: thresholds.{key}: unknown plant {plant!r} (known: {', '.join(PLANTS)})")
        if plant and plant not in plants:
            raise CampaignError(f"{path}: thresholds.{key}: the campaign runs no {plant} (it runs {', '.join(plants)}; "
                                "vary.plant chooses)")
        if method not in methods:
            raise CampaignError(f"{path}: thresholds.{key}: {method!r} is not an estimator of the scenario "
                                f"(known: {', '.join(sorted(methods))})")
        out[key] = tuple(float(v) for v in value) if isinstance(value, list) else float(value)
    return out


def load(path: str | Path) -> Campaign:
    from shovelsim.sim.scenario import read_toml

    path = Path(path)
    doc = read_toml(path, CampaignError, "campaign")
    head = doc.get("campaign")
    if not isinstance(head, dict):
        raise CampaignError(f"{path}: campaign is missing")
    unknown = sorted(set(doc) - {"campaign", "vary", "thresholds"})
    if unknown:
        raise CampaignError(f"{path}: {unknown[0]}: unknown key (expected campaign, vary, thresholds)")

    known = {"name", "scenario", "runs", "seed", "stop_time", "passes_per_truck", "passes_per_run", "lead_in_swings",
             "sampling"}
    unknown = sorted(set(head) - known)
    if unknown:  # a misspelt key would silently be its default
        raise CampaignError(f"{path}: campaign.{unknown[0]}: unknown key (expected one of {', '.join(sorted(known))})")

    def need(key, kind, default=None):
        if key not in head and default is None:
            raise CampaignError(f"{path}: campaign.{key} is missing")
        value = head.get(key, default)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise CampaignError(f"{path}: campaign.{key} must be a {kind.__name__ if isinstance(kind, type) else 'number'}, not {value!r}")
        return value

    name = need("name", str)
    if not SAFE_NAME.fullmatch(name):
        raise CampaignError(f"{path}: campaign.name: {name!r} is not a folder name (letters, digits, '.', '_', '-'; "
                            "it names the output folder)")
    scenario = path.parent / need("scenario", str)
    if not scenario.is_file():
        raise CampaignError(f"{path}: campaign.scenario: no such scenario {scenario}")
    sampling = head.get("sampling", "random")
    if sampling not in ("random", "grid"):
        raise CampaignError(f"{path}: campaign.sampling must be \"random\" or \"grid\", not {sampling!r}")
    vary = doc.get("vary", {})
    if not isinstance(vary, dict):
        raise CampaignError(f"{path}: vary must be a table")
    if sampling == "grid":
        ranges = [k for k, v in vary.items() if not isinstance(v, list)]
        if ranges:
            raise CampaignError(f"{path}: vary.{ranges[0]}: a grid needs lists of values, not a range")
        runs = math.prod(len(v) for v in vary.values()) if vary else 1
    else:
        runs = need("runs", int)
    if not 1 <= runs <= MAX_RUNS:
        raise CampaignError(f"{path}: campaign.runs must be 1..{MAX_RUNS}, not {_short(runs)}")
    passes_per_run = need("passes_per_run", int, 1)
    if not 1 <= passes_per_run <= MAX_PASSES_PER_RUN:
        raise CampaignError(f"{path}: campaign.passes_per_run must be 1..{MAX_PASSES_PER_RUN} (the Operator's cycle "
                            f"table), not {_short(passes_per_run)}")
    lead_in_swings = need("lead_in_swings", int, 0)
    if not 0 <= lead_in_swings <= MAX_LEAD_IN_SWINGS:
        raise CampaignError(f"{path}: campaign.lead_in_swings must be 0 or more, at most {MAX_LEAD_IN_SWINGS}, not "
                            f"{_short(lead_in_swings)}")
    seed = need("seed", int, 1)
    if not 0 <= seed < 2**63:
        raise CampaignError(f"{path}: campaign.seed must be 0 or more (below 2**63), not {_short(seed)}")
    passes_per_truck = need("passes_per_truck", int, 4)
    if not 1 <= passes_per_truck <= MAX_PASSES_PER_RUN:
        raise CampaignError(f"{path}: campaign.passes_per_truck must be 1..{MAX_PASSES_PER_RUN}, not "
                            f"{_short(passes_per_truck)}")
    from shovelsim.sim.scenario import as_float
    stop_time = as_float(need("stop_time", (int, float), STOP_TIME_PER_PASS * passes_per_run))
    if not (math.isfinite(stop_time) and 0 < stop_time <= 24 * 3600.0):
        raise CampaignError(f"{path}: campaign.stop_time must be a positive number of seconds, at most 86400 (a day), "
                            f"not {stop_time!r}")
    from shovelsim.studies.report_run import check_record
    from shovelsim.sim.scenario import ScenarioError, load as load_scenario
    try:  # before any run: the scenario loads and records what the run report reads
        sc = load_scenario(scenario)
        check_record(sc)
    except ScenarioError as err:
        raise CampaignError(f"{path}: campaign.scenario: {err}") from err
    _check_vary(path, vary, sc)
    if "lead_in_swings" in vary and "lead_in_swings" in head:
        raise CampaignError(f"{path}: lead_in_swings is given in both [campaign] and [vary]: keep one")
    if isinstance(vary.get("lead_in_swings"), dict):
        raise CampaignError(f"{path}: vary.lead_in_swings: a count takes a list ([0, 1]), not a range")
    thresholds = doc.get("thresholds", {})
    if not isinstance(thresholds, dict):
        raise CampaignError(f"{path}: thresholds must be a table")
    methods = {"reported", *(i for i, f in sc.fmus.items() if f.path.stem == "PayloadEstimator")}
    plants = list(vary["plant"]) if isinstance(vary.get("plant"), list) else [sc.fmus[sc.role("plant")].path.stem] \
        if "plant" in sc.roles else []
    return Campaign(path, name, scenario, runs, seed, stop_time, passes_per_truck, vary,
                    _check_thresholds(path, thresholds, methods, plants), sampling, passes_per_run,
                    lead_in_swings)


def _draw(rng, choice):
    if isinstance(choice, list):
        return choice[int(rng.integers(len(choice)))]
    return float(rng.uniform(choice["min"], choice["max"]))


def _normalise(spec: dict, campaign: Campaign) -> dict:
    spec["noise_seed"] = int(spec["noise_seed"])
    lead_in = spec.pop("lead_in_swings")  # kept only when not 0: a run without one has no such key
    lead_in = campaign.lead_in_swings if lead_in is None else int(lead_in)
    if lead_in:
        spec["lead_in_swings"] = lead_in
    for p in spec["passes"]:
        p["brake_in_swing"] = bool(p["brake_in_swing"])
    return spec


def with_runs(campaign: Campaign, runs: int) -> Campaign:
    """The campaign with ``runs`` runs instead of its file's ``campaign.runs``. The seed draws the runs one after
    the other, so the first ones are the file's: more runs extend its sample (random sampling only)."""
    if campaign.sampling == "grid":
        raise CampaignError(f"{campaign.path}: --runs: a grid campaign runs every combination of [vary] "
                            f"({campaign.runs} runs)")
    if not 1 <= runs <= MAX_RUNS:
        raise CampaignError(f"{campaign.path}: --runs must be 1..{MAX_RUNS}, not {runs}")
    return replace(campaign, runs=runs)


def run_specs(campaign: Campaign, engine: str = "auto") -> list[dict]:
    """The runs' conditions, drawn from the campaign's seed (the same file gives the same runs).

    Each spec: the per-run variables, the varied FMU parameters under "parameters", and "passes", a
    list of the per-pass variables; "id" is the run's number and the hash of what it depends on."""
    rng = np.random.default_rng(campaign.seed)
    specs = []
    if campaign.sampling == "grid":
        import itertools
        keys = [k for k in VARIABLES if k in campaign.vary] + campaign.parameters
        for i, values in enumerate(itertools.product(*(campaign.vary[k] for k in keys))):
            chosen = dict(zip(keys, values))
            spec = {"number": i, **{k: chosen.get(k, DEFAULTS[k]) for k in RUN_VARIABLES},
                    "parameters": {k: chosen[k] for k in campaign.parameters},
                    "passes": [{k: chosen.get(k, DEFAULTS[k]) for k in PASS_VARIABLES}
                               for _ in range(campaign.passes_per_run)]}
            specs.append(_normalise(spec, campaign))
    else:
        for i in range(campaign.runs):
            spec = {"number": i, **{k: DEFAULTS[k] for k in RUN_VARIABLES}, "parameters": {}, "passes": []}
            for _ in range(campaign.passes_per_run):  # a fixed order, so adding a variable does not reshuffle
                spec["passes"].append({k: _draw(rng, campaign.vary[k]) if k in campaign.vary else DEFAULTS[k]
                                       for k in PASS_VARIABLES})
            for key in RUN_VARIABLES:
                if key in campaign.vary:
                    spec[key] = _draw(rng, campaign.vary[key])
            for key in campaign.parameters:
                spec["parameters"][key] = _draw(rng, campaign.vary[key])
            specs.append(_normalise(spec, campaign))
    fingerprint = {**_fingerprint(campaign), "engine": engine}
    for spec in specs:
        digest = hashlib.sha256(json.dumps([spec, fingerprint], sort_keys=True).encode()).hexdigest()[:10]
        spec["id"] = f"{spec['number']:04d}-{digest}"
    return specs


def _fingerprint(campaign: Campaign) -> dict:
    """What every run depends on besides its own conditions: the scenario documents, the FMU binaries."""
    return {**scenario_fingerprint(campaign.scenario), "stop_time": campaign.stop_time}


def scenario_fingerprint(scenario: Path) -> dict:
    """What a run of ``scenario`` depends on besides its conditions: the scenario documents (merged through
    ``extends``) and the digest (fmu_digest) of the FMUs it names and of the plants a study may swap in."""
    from shovelsim.sim.scenario import read_document
    from shovelsim.paths import fmu_path

    scenario = Path(scenario)
    doc = read_document(scenario)
    names = {spec.get("fmu") for spec in doc.get("fmus", {}).values()} | set(PLANTS)
    binaries = {}
    for name in sorted(n for n in names if isinstance(n, str)):
        path = fmu_path(name, 2) if not name.endswith(".fmu") else scenario.parent / name
        binaries[name] = fmu_digest(path) if path.exists() else None
    return {"scenario": doc, "binaries": binaries}


def fmu_digest(path: Path) -> str:
    """SHA-256 of an FMU's content: every member's name and bytes, not the archive's (whose timestamps change with
    each build of the same content); of the model description all but its guid and generation time (pythonfmu
    draws a new guid at each build of the same plant)."""
    import re
    import zipfile
    digest = hashlib.sha256()
    try:
        with zipfile.ZipFile(path) as z:
            for name in sorted(z.namelist()):
                data = z.read(name)
                if name == "modelDescription.xml":
                    data = re.sub(rb'\s(guid|instantiationToken|generationDateAndTime)="[^"]*"', b"", data)
                digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    except zipfile.BadZipFile:
        digest.update(Path(path).read_bytes())  # not an FMU: the run fails and says so; its identity is its bytes
    return digest.hexdigest()


def _cycle_text(spec: dict) -> str:
    """The operator's cycle table: the lead-in's empty swings, then the run's passes as one new truck."""
    lead_in = spec.get("lead_in_swings", 0)
    lines = [CYCLE_HEADER] + [f"{k + 1},{LEAD_IN_ROW},{1 if k == 0 else 0}" for k in range(lead_in)]
    for k, p in enumerate(spec["passes"]):
        lines.append(f"{lead_in + k + 1},{p['payload_kg']!r},6.0,{p['dig_resistance_N']!r},{p['swing_deg']!r},"
                     f"{int(p['brake_in_swing'])},2.5,{1 if k == 0 else 0}")
    return "\n".join(lines) + "\n"


def read_result(run_dir: Path) -> dict | None:
    """A run's result.json, or None when it is missing or unreadable (then the run is run again)."""
    try:
        result = json.loads((Path(run_dir) / "result.json").read_text())
    except (OSError, ValueError):
        return None
    ok = (isinstance(result, dict) and isinstance(result.get("spec"), dict) and isinstance(result.get("passes"), list)
          and all(isinstance(p, dict) for p in result["passes"]))
    return result if ok else None


_WORKER = {}  # in a worker process: the campaign's process id and the scratch folder it gave


def _worker_start(parent: int, scratch: str) -> None:
    """A local worker process: Ctrl-C is the campaign's to handle (the terminal sends it to every process of the
    group, and a worker that took it would start its next queued run); SIGTERM ends the run in hand with its
    cleanup; and the worker ends itself that way once the campaign's process is gone (even after kill -9). Its
    temporary files go into the campaign's scratch folder, which the campaign removes (or, when the campaign's
    process is gone, the worker)."""
    import atexit
    import signal
    import tempfile
    import threading
    import time
    from shovelsim.errors import Terminated

    _WORKER.update(parent=parent, scratch=scratch)
    os.environ["TMPDIR"] = scratch  # the container's child too
    tempfile.tempdir = scratch
    atexit.register(_orphan_cleanup)

    def terminated(number, frame):
        # the run's cleanup unwinds from here; a worker blocked beyond it (writing a result nobody reads any more:
        # it holds that pipe's other end itself) ends anyway
        timer = threading.Timer(WORKER_GRACE, os._exit, args=(128 + number,))
        timer.daemon = True
        timer.start()
        raise Terminated(number)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, terminated)

    def watch():
        while _process_alive(parent):
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


WORKER_GRACE = 5.0  # [s] a terminated worker's cleanup, before it exits regardless


def _orphan_cleanup() -> None:
    """In a worker whose campaign process is gone: remove the campaign's scratch folder (nobody else will)."""
    import shutil
    if _WORKER and not _process_alive(_WORKER["parent"]):
        shutil.rmtree(_WORKER["scratch"], ignore_errors=True)


def _process_alive(pid: int) -> bool:
    """Whether process pid runs (a zombie, dead but not yet reaped by its parent, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return True  # no /proc: kill's answer stands


def with_plant(base, scenario_path: str | Path, plant: str, folder: Path) -> Path:
    """A scenario file in ``folder`` that is ``scenario_path`` (loaded: ``base``) with ``plant`` (a built FMU's name)
    playing its plant role, through ``extends``."""
    derived = Path(folder) / "scenario.toml"
    derived.write_text(f"extends = {json.dumps(str(Path(scenario_path).resolve()))}\n"
                       f"[fmus.{base.role('plant')}]\nfmu = {json.dumps(plant)}\n")
    return derived


def in_run_folder(body):
    """A worker's run (execute's target) from ``body(scenario_path, stop_time, spec, run_dir, engine) -> result``:
    the run's folder marked RUNNING while it runs (after a worker's crash, the runs it held); the result written
    whole into result.json; a failure into error.txt, returned as {"spec", "error"} so the other runs go on; SIGTERM
    in a worker ends the worker once the run's cleanup has run."""
    import functools

    @functools.wraps(body)
    def run(scenario_path: str, stop_time: float, spec: dict, run_dir: str, engine: str = "auto") -> dict:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / RUNNING).write_text(f"{os.getpid()}\n")
        try:
            out = body(scenario_path, stop_time, spec, run_dir, engine)
            files.write_text(run_dir / "result.json", json.dumps(out) + "\n")
            (run_dir / "error.txt").unlink(missing_ok=True)
            return out
        except KeyboardInterrupt:  # SIGTERM in a worker (Terminated): this run's cleanup has run; the worker ends
            if multiprocessing.parent_process() is not None:
                (run_dir / RUNNING).unlink(missing_ok=True)
                _orphan_cleanup()
                os._exit(143)
            raise
        except Exception as err:  # one failing run is reported, the others go on
            (run_dir / "error.txt").write_text(f"{type(err).__name__}: {err}\n\n{traceback.format_exc()}")
            return {"spec": spec, "error": f"{type(err).__name__}: {err}"}
        finally:  # not after a crash: then the marker says which runs the dead worker held
            (run_dir / RUNNING).unlink(missing_ok=True)
    return run


@in_run_folder
def run_one(scenario_path: str, stop_time: float, spec: dict, run_dir: Path, engine: str = "auto") -> dict:
    """One run of a campaign with the engine asked (shovelsim.sim.engine): its result (in_run_folder writes it)."""
    from shovelsim.sim import engine as engines
    from shovelsim.studies import report_run
    from shovelsim.sim import scenario as scenario_mod
    from shovelsim.studies.loadpin_chain import PSI2

    cycle = run_dir / "cycle.csv"
    cycle.write_text(_cycle_text(spec))
    base = scenario_mod.load(scenario_path)  # who plays which role (scenario.ROLES)
    if spec.get("plant"):  # the same scenario with another plant
        scenario_path = str(with_plant(base, scenario_path, spec["plant"], run_dir))
    overrides = {base.column("operator", "cycle_file"): str(cycle), base.column("loadpin", "seed"): spec["noise_seed"],
                 base.column("drives", "seed"): spec["noise_seed"] % 2147483647,
                 base.column("loadpin", "mount_angle"): PSI2 + math.radians(spec["mount_error_deg"])}
    if spec.get("noise_rms") is not None:
        overrides[base.column("loadpin", "noise_rms")] = float(spec["noise_rms"])
    sc = scenario_mod.load(scenario_path, overrides)
    applied = {}  # a varied parameter applies where the run's FMU has it (the rigid plant has no rope EA)
    for key, value in spec.get("parameters", {}).items():
        instance, name = key.split(".", 1)
        if name in sc.fmus[instance].variables:
            sc.fmus[instance].parameters[name] = value
            applied[key] = value
    lead_in = spec.get("lead_in_swings", 0)
    sc.stop_time = stop_time + lead_in * STOP_TIME_PER_PASS
    result = engines.run(sc, engine, progress=False)
    rows = report_run.passes(result)
    if len(rows) != lead_in + len(spec["passes"]):
        raise RuntimeError(f"expected {lead_in} empty and {len(spec['passes'])} loaded swing(s), found {len(rows)}")
    for row, bound in zip(rows, report_run.pass_bounds(result) or []):  # the Cramér-Rao bound [kg]
        row["pass_crlb_sigma"] = bound
    rows = rows[lead_in:]  # the lead-in's swings are not passes of the run
    for row in rows:
        row["pass"] -= lead_in
    t = result.time
    for row in rows:
        sel = (t >= row["swing_start_s"]) & (t <= row["swing_end_s"])
        row["history"] = {name: {"time": (t[sel] - row["swing_start_s"]).round(3).tolist(),
                                 "payload": result[f"{name}.payload"][sel].round(1).tolist()}
                          for name in report_run.estimators(result)}
    extra = {}
    if "processor" in sc.roles and sc.column("processor", "mount_offset") in result.columns:
        extra = {"mount_offset_deg": math.degrees(float(result.by_role("processor", "mount_offset")[-1])),
                 "mount_offset_sigma_deg": math.degrees(float(result.by_role("processor", "mount_offset_sigma")[-1]))}
    out = {"spec": spec, "passes": rows, "wall_time_s": result.wall_time, "engine": engines.choose(sc, engine),
           "plant": sc.fmus[sc.role("plant")].path.stem,
           "reported": sc.raw["scenario"].get("reported"), "parameters_applied": applied, **extra}
    return out


def _check_reachable(address: str, timeout: float = 3.0) -> None:
    """A Dask scheduler address that accepts a TCP connection within ``timeout`` s, or one line saying why not."""
    from urllib.parse import urlsplit
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme not in ("tcp", "tls"):
        return  # inproc://, ucx://, ...: the Client's own timeout applies
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None:
        raise CampaignError(f"--dask {address}: expected a scheduler address like tcp://host:8786")
    try:
        socket.create_connection((parts.hostname, port), timeout=timeout).close()
    except OSError as err:
        raise CampaignError(f"--dask {address}: no Dask scheduler reachable there "
                            f"({err.strerror or type(err).__name__})") from err


def run(campaign: Campaign, out_dir: Path, workers: int | None = None, progress: bool = True,
        dask_address: str | None = None, engine: str = "auto") -> dict:
    """Run every unfinished run of the campaign, on local processes or on an existing Dask cluster
    (``dask_address``, e.g. "tcp://scheduler:8786"), each with the engine asked (shovelsim.sim.engine; a run's
    identity includes it); returns counts."""
    from shovelsim.sim.engine import ENGINES
    if engine not in ENGINES:
        raise CampaignError(f"engine {engine!r}: choose one of {', '.join(ENGINES)}")
    out_dir = Path(out_dir)
    specs = run_specs(campaign, engine)
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    files.write_text(out_dir / "campaign.json", json.dumps(
        {"name": campaign.name, "file": str(Path(campaign.path).resolve()), "runs": specs}, indent=1) + "\n")
    todo = [s for s in specs if read_result(out_dir / "runs" / s["id"]) is None]
    args = [(str(campaign.scenario), campaign.stop_time, s, str((out_dir / "runs" / s["id"]).resolve()), engine)
            for s in todo]
    try:
        failed = execute(run_one, args, campaign.name, workers, dask_address, progress)
    except KeyboardInterrupt as err:
        kept = sum(read_result(out_dir / "runs" / s["id"]) is not None for s in specs)
        raise CampaignInterrupted(f"interrupted: {kept} of {len(specs)} runs are finished and kept in {out_dir}; "
                                  "run the same command again to resume") from err
    return {"runs": len(specs), "ran": len(todo), "skipped": len(specs) - len(todo), "failed": failed}


def execute(target, args: list[tuple], desc: str, workers: int | None = None, dask_address: str | None = None,
            progress: bool = True) -> int:
    """``target(*a)`` for every ``a`` in ``args`` on local worker processes or an existing Dask cluster, with a
    progress bar (``desc``); returns how many failed. ``target`` has run_one's shape: ``a[2]`` is the run's spec
    (with its "id"), ``a[3]`` its folder, and it returns a dict with "error" when the run failed. Ctrl-C or SIGTERM
    raise KeyboardInterrupt once the workers are ended."""
    failed = 0
    bar = None  # made at the first result: a setup error must not follow a progress bar's line

    def collect(results):
        nonlocal failed, bar
        for result in results:
            check_interrupted()  # a Ctrl-C whose exception was lost (raised inside a __del__) ends the runs here
            if bar is None:
                bar = tqdm(total=len(args), desc=desc, unit="run", disable=not progress)
            bar.update(1)
            if "error" in result:
                failed += 1
                tqdm.write(f"run {result['spec']['id']} failed: {result['error']}")

    try:
        if dask_address is not None:
            try:
                from distributed import Client, as_completed
            except ImportError as err:
                raise CampaignError("--dask needs Dask's distributed scheduler: pip install 'shovelsim[cluster]'") from err
            _check_reachable(dask_address)
            with Client(dask_address, timeout="10s") as client:
                futures = [client.submit(target, *a, pure=False) for a in args]
                try:
                    collect(f.result() for f in as_completed(futures))
                except KeyboardInterrupt:
                    client.cancel(futures)
                    raise
        else:
            _run_local(target, args, workers or os.cpu_count() or 1, collect)
    finally:
        if bar is not None:
            bar.close()
    return failed


RUNNING = ".running"  # in a run's folder while a worker runs it: after a worker's crash, the runs it held


def _run_local(target, args: list[tuple], workers: int, collect) -> None:
    """The runs on local worker processes. A worker that dies (a crash in an FMU's native code) takes only its
    own run: the runs it held are run again one at a time, the one that dies again gets error.txt with the
    signal, and the others go on. Ctrl-C or SIGTERM ends the workers, their runs' cleanup done."""
    import shutil
    import tempfile

    # Workers from a fork server, never forked from this process: its threads (a progress bar's, a Dask
    # client's) and loaded FMU libraries must not be copied into a child mid-use.
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(sorted({"shovelsim.studies.campaign", target.__module__}))
    queue, suspects = list(args), []
    scratch = tempfile.mkdtemp(prefix="shovelsim-campaign-")  # the workers' temporary files, removed here
    try:
        _run_pools(target, context, queue, suspects, workers, collect, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run_pools(target, context, queue: list, suspects: list, workers: int, collect, scratch: str) -> None:
    """_run_local's pools: the queue on ``workers`` processes, a crashed worker's runs one at a time."""
    from concurrent.futures.process import BrokenProcessPool

    while queue or suspects:
        alone = bool(suspects)  # a run held by a crashed worker: alone in a pool, so that a crash is its own
        batch = [suspects.pop(0)] if alone else queue
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=1 if alone else workers, mp_context=context,
                                                      initializer=_worker_start, initargs=(os.getpid(), scratch))
        try:
            futures = {pool.submit(target, *a): a for a in batch}
            processes = dict(getattr(pool, "_processes", None) or {})
            broken = []

            def results():
                for future in concurrent.futures.as_completed(futures):
                    try:
                        yield future.result()
                    except BrokenProcessPool:
                        broken.append(futures[future])
            collect(results())
        except KeyboardInterrupt:
            _stop_workers(pool)
            raise
        pool.shutdown(wait=True)
        if not alone:
            queue = []
            for a in broken:  # a run a worker held when one died, or one still queued
                (suspects if (Path(a[3]) / RUNNING).exists() else queue).append(a)
        elif broken:
            codes = [p.exitcode for p in processes.values() if p.exitcode]
            how = f"ended ({exit_reason(codes[0])})" if codes else "died"
            spec, run_dir = broken[0][2], Path(broken[0][3])
            (run_dir / "error.txt").write_text(f"WorkerDied: the run's process {how}, a crash in an FMU's native "
                                               "code; the other runs went on\n")
            (run_dir / RUNNING).unlink(missing_ok=True)
            collect([{"spec": spec, "error": f"WorkerDied: the run's process {how}"}])


def _stop_workers(pool, grace: float = 10.0) -> None:
    """End the pool's workers now: SIGTERM (each ends its run with its cleanup), SIGKILL after ``grace`` s."""
    import time
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + grace
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
