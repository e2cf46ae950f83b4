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
``STOP_TIME_PER_PASS`` each on top of ``stop_time``. 0 is a shift's cold start.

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

from shovelsim.errors import ShovelsimError
from shovelsim.sim.scenario import SAFE_NAME

PASS_VARIABLES = ("payload_kg", "swing_deg", "brake_in_swing", "dig_resistance_N")
RUN_VARIABLES = ("mount_error_deg", "noise_seed", "plant", "noise_rms")
VARIABLES = PASS_VARIABLES + RUN_VARIABLES
DEFAULTS = {"payload_kg": 100000.0, "swing_deg": 90.0, "brake_in_swing": False, "dig_resistance_N": 150000.0,
            "mount_error_deg": 0.0, "noise_seed": 1, "plant": None, "noise_rms": None}
PLANTS = ("ShovelPlantRigid", "ShovelPlantExudyn")
STOP_TIME_PER_PASS = 24.0  # [s] dig, loaded swing, dump, return and a margin
LEAD_IN_ROW = "0.0,3.0,0.0,90.0,0,1.0"  # an empty swing: payload, dig_s, resistance, swing_deg, brake, dump_s
CYCLE_HEADER = "pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck"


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


class CampaignInterrupted(Exception):
    """Ctrl-C during a campaign: queued runs cancelled, finished ones kept; the message says how to resume."""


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
                                                    and all(isinstance(spec[k], (int, float)) for k in spec)
                                                    and spec["min"] <= spec["max"])
        if not ok:
            raise CampaignError(f"{path}: vary.{key}: give a non-empty list or {{ min = ..., max = ... }}")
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
        runs = int(np.prod([len(v) for v in vary.values()])) if vary else 1
    else:
        runs = need("runs", int)
    if runs < 1:
        raise CampaignError(f"{path}: campaign.runs must be at least 1")
    passes_per_run = need("passes_per_run", int, 1)
    if passes_per_run < 1:
        raise CampaignError(f"{path}: campaign.passes_per_run must be at least 1")
    lead_in_swings = need("lead_in_swings", int, 0)
    if lead_in_swings < 0:
        raise CampaignError(f"{path}: campaign.lead_in_swings must be 0 or more, not {lead_in_swings}")
    stop_time = float(need("stop_time", (int, float), STOP_TIME_PER_PASS * passes_per_run))
    if not (math.isfinite(stop_time) and stop_time > 0):
        raise CampaignError(f"{path}: campaign.stop_time must be a positive number of seconds, not {stop_time!r}")
    from shovelsim.studies.report_run import check_record
    from shovelsim.sim.scenario import ScenarioError, load as load_scenario
    try:  # before any run: the scenario loads and records what the run report reads
        sc = load_scenario(scenario)
        check_record(sc)
    except ScenarioError as err:
        raise CampaignError(f"{path}: campaign.scenario: {err}") from err
    _check_vary(path, vary, sc)
    thresholds = doc.get("thresholds", {})
    if not isinstance(thresholds, dict):
        raise CampaignError(f"{path}: thresholds must be a table")
    methods = {"reported", *(i for i, f in sc.fmus.items() if f.path.stem == "PayloadEstimator")}
    plants = list(vary["plant"]) if isinstance(vary.get("plant"), list) else [sc.fmus[sc.role("plant")].path.stem] \
        if "plant" in sc.roles else []
    return Campaign(path, name, scenario, runs, need("seed", int, 1), stop_time, need("passes_per_truck", int, 4), vary,
                    _check_thresholds(path, thresholds, methods, plants), sampling, passes_per_run,
                    lead_in_swings)


def _draw(rng, choice):
    if isinstance(choice, list):
        return choice[int(rng.integers(len(choice)))]
    return float(rng.uniform(choice["min"], choice["max"]))


def _normalise(spec: dict) -> dict:
    spec["noise_seed"] = int(spec["noise_seed"])
    for p in spec["passes"]:
        p["brake_in_swing"] = bool(p["brake_in_swing"])
    return spec


def with_runs(campaign: Campaign, runs: int) -> Campaign:
    """The campaign with ``runs`` runs instead of its file's ``campaign.runs``. The seed draws the runs one after
    the other, so the first ones are the file's: more runs extend its sample (random sampling only)."""
    if campaign.sampling == "grid":
        raise CampaignError(f"{campaign.path}: --runs: a grid campaign runs every combination of [vary] "
                            f"({campaign.runs} runs)")
    if runs < 1:
        raise CampaignError(f"{campaign.path}: --runs must be at least 1, not {runs}")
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
            specs.append(_normalise(spec))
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
            specs.append(_normalise(spec))
    fingerprint = {**_fingerprint(campaign), "engine": engine}
    for spec in specs:
        if campaign.lead_in_swings:
            spec["lead_in_swings"] = campaign.lead_in_swings
        digest = hashlib.sha256(json.dumps([spec, fingerprint], sort_keys=True).encode()).hexdigest()[:10]
        spec["id"] = f"{spec['number']:04d}-{digest}"
    return specs


def _fingerprint(campaign: Campaign) -> dict:
    """What every run depends on besides its own conditions: the scenario documents, the FMU binaries."""
    from shovelsim.sim.scenario import read_document
    from shovelsim.paths import fmu_path

    doc = read_document(campaign.scenario)
    names = {spec.get("fmu") for spec in doc.get("fmus", {}).values()} | set(PLANTS)
    binaries = {}
    for name in sorted(n for n in names if isinstance(n, str)):
        path = fmu_path(name, 2) if not name.endswith(".fmu") else campaign.scenario.parent / name
        binaries[name] = hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None
    return {"scenario": doc, "binaries": binaries, "stop_time": campaign.stop_time}


def _cycle_text(spec: dict) -> str:
    """The operator's cycle table: the lead-in's empty swings, then the run's passes as one new truck."""
    lead_in = spec.get("lead_in_swings", 0)
    lines = [CYCLE_HEADER] + [f"{k + 1},{LEAD_IN_ROW},{1 if k == 0 else 0}" for k in range(lead_in)]
    for k, p in enumerate(spec["passes"]):
        lines.append(f"{lead_in + k + 1},{p['payload_kg']!r},6.0,{p['dig_resistance_N']!r},{p['swing_deg']!r},"
                     f"{int(p['brake_in_swing'])},2.5,{1 if k == 0 else 0}")
    return "\n".join(lines) + "\n"


def _write_atomically(path: Path, text: str) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def read_result(run_dir: Path) -> dict | None:
    """A run's result.json, or None when it is missing or unreadable (then the run is run again)."""
    try:
        return json.loads((Path(run_dir) / "result.json").read_text())
    except (OSError, ValueError):
        return None


def run_one(scenario_path: str, stop_time: float, spec: dict, run_dir: str, engine: str = "auto") -> dict:
    """One run with the engine asked (shovelsim.sim.engine); writes result.json (or error.txt) in run_dir."""
    from shovelsim.sim import engine as engines
    from shovelsim.studies import report_run
    from shovelsim.sim import scenario as scenario_mod
    from shovelsim.studies.loadpin_chain import PSI2

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        cycle = run_dir / "cycle.csv"
        cycle.write_text(_cycle_text(spec))
        base = scenario_mod.load(scenario_path)  # who plays which role (scenario.ROLES)
        if spec.get("plant"):  # the same scenario with another plant
            derived = run_dir / "scenario.toml"
            derived.write_text(f"extends = {json.dumps(str(Path(scenario_path).resolve()))}\n"
                               f"[fmus.{base.role('plant')}]\nfmu = {json.dumps(spec['plant'])}\n")
            scenario_path = str(derived)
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
        _write_atomically(run_dir / "result.json", json.dumps(out) + "\n")
        (run_dir / "error.txt").unlink(missing_ok=True)
        return out
    except Exception as err:  # one failing run is reported, the others go on
        (run_dir / "error.txt").write_text(f"{type(err).__name__}: {err}\n\n{traceback.format_exc()}")
        return {"spec": spec, "error": f"{type(err).__name__}: {err}"}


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
    _write_atomically(out_dir / "campaign.json", json.dumps(
        {"name": campaign.name, "file": str(Path(campaign.path).resolve()), "runs": specs}, indent=1) + "\n")
    todo = [s for s in specs if read_result(out_dir / "runs" / s["id"]) is None]
    failed = 0
    args = [(str(campaign.scenario), campaign.stop_time, s, str((out_dir / "runs" / s["id"]).resolve()), engine)
            for s in todo]

    def collect(results):
        nonlocal failed
        for result in tqdm(results, total=len(args), desc=campaign.name, unit="run", disable=not progress):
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
                futures = [client.submit(run_one, *a, pure=False) for a in args]
                try:
                    collect(f.result() for f in as_completed(futures))
                except KeyboardInterrupt:
                    client.cancel(futures)
                    raise
        else:
            # Workers from a fork server, never forked from this process: its threads (a progress bar's,
            # a Dask client's) and loaded FMU libraries must not be copied into a child mid-use.
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(["shovelsim.studies.campaign"])
            with concurrent.futures.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                                        mp_context=context) as pool:
                futures = [pool.submit(run_one, *a) for a in args]
                try:
                    collect(f.result() for f in concurrent.futures.as_completed(futures))
                except KeyboardInterrupt:  # queued runs are cancelled at once; running ones stop with it
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    except KeyboardInterrupt as err:
        kept = sum(read_result(out_dir / "runs" / s["id"]) is not None for s in specs)
        raise CampaignInterrupted(f"interrupted: {kept} of {len(specs)} runs are finished and kept in {out_dir}; "
                                  "run the same command again to resume") from err
    return {"runs": len(specs), "ran": len(todo), "skipped": len(specs) - len(todo), "failed": failed}
