"""Regression campaigns: many single-pass runs of a scenario over sampled conditions.

    [campaign]
    name = "default"
    scenario = "../truck-loading.toml"   # relative to the campaign file
    runs = 100                            # (sampling = "grid": every combination of the [vary] lists)
    seed = 2026
    stop_time = 24.0                      # [s] per run: one pass
    passes_per_truck = 4                  # consecutive runs make a truck for the per-truck figures

    [vary]                                # a list: uniform choice; a table {min, max}: uniform range
    payload_kg = { min = 20000, max = 115000 }
    swing_deg = { min = 60, max = 120 }
    brake_in_swing = [false, true]
    dig_resistance_N = [100000, 150000]
    mount_error_deg = [0.0, 0.5, -0.5]
    noise_seed = { min = 1, max = 1000000 }
    plant = ["ShovelPlantRigid", "ShovelPlantExudyn"]  # the scenario's plant line swapped
    noise_rms = [0.05, 0.09]              # load-pin bridge noise (default: the sensor's)

    [thresholds]                          # "<method>[@<plant>][.<condition>].<statistic>" = limit [%]
    "method_ii@ShovelPlantExudyn.pass_p95" = 1.0

``shovelsim campaign FILE [--out DIR] [--workers N] [--dask ADDRESS]`` runs it on all local cores
(or on an existing Dask cluster) with a progress bar; finished runs (``runs/<id>/result.json``) are not run again; a failing run writes
``runs/<id>/error.txt`` and the others go on. Then it writes the report and exits non-zero when
a threshold is breached, naming it.
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import os
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

VARIABLES = ("payload_kg", "swing_deg", "brake_in_swing", "dig_resistance_N", "mount_error_deg", "noise_seed", "plant",
             "noise_rms")
DEFAULTS = {"payload_kg": 100000.0, "swing_deg": 90.0, "brake_in_swing": False, "dig_resistance_N": 150000.0,
            "mount_error_deg": 0.0, "noise_seed": 1, "plant": None, "noise_rms": None}
PLANTS = ("ShovelPlantRigid", "ShovelPlantExudyn")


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
    thresholds: dict[str, float]
    sampling: str = "random"  # or "grid": every combination of the lists in [vary]


class CampaignError(ValueError):
    """A broken campaign file: one line naming the file and the key."""


def load(path: str | Path) -> Campaign:
    from .scenario import read_toml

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
    scenario = path.parent / need("scenario", str)
    if not scenario.exists():
        raise CampaignError(f"{path}: campaign.scenario: no such scenario {scenario}")
    sampling = head.get("sampling", "random")
    if sampling not in ("random", "grid"):
        raise CampaignError(f"{path}: campaign.sampling must be \"random\" or \"grid\", not {sampling!r}")
    vary = doc.get("vary", {})
    if sampling == "grid":
        ranges = [k for k, v in vary.items() if not isinstance(v, list)]
        if ranges:
            raise CampaignError(f"{path}: vary.{ranges[0]}: a grid needs lists of values, not a range")
        runs = int(np.prod([len(v) for v in vary.values()])) if vary else 1
    else:
        runs = need("runs", int)
    if runs < 1:
        raise CampaignError(f"{path}: campaign.runs must be at least 1")
    for key, spec in vary.items():
        if key not in VARIABLES:
            raise CampaignError(f"{path}: vary.{key}: unknown variable (known: {', '.join(VARIABLES)})")
        ok = (isinstance(spec, list) and spec) or (isinstance(spec, dict) and set(spec) == {"min", "max"}
                                                    and all(isinstance(spec[k], (int, float)) for k in spec)
                                                    and spec["min"] <= spec["max"])
        if not ok:
            raise CampaignError(f"{path}: vary.{key}: give a non-empty list or {{ min = ..., max = ... }}")
        if key == "plant" and (not isinstance(spec, list) or any(v not in PLANTS for v in spec)):
            raise CampaignError(f"{path}: vary.plant: a list of {', '.join(PLANTS)}")
    thresholds = doc.get("thresholds", {})
    for key, value in thresholds.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool) or len(key.split(".")) not in (2, 3):
            raise CampaignError(f"{path}: thresholds.{key}: expected \"method[.condition].statistic\" = number")
    return Campaign(path, name, scenario, runs, need("seed", int, 1), float(need("stop_time", (int, float), 24.0)),
                    need("passes_per_truck", int, 4), vary, {k: float(v) for k, v in thresholds.items()}, sampling)


def run_specs(campaign: Campaign) -> list[dict]:
    """The runs' conditions, drawn from the campaign's seed (the same file gives the same runs)."""
    rng = np.random.default_rng(campaign.seed)
    specs = []
    if campaign.sampling == "grid":
        import itertools
        keys = [k for k in VARIABLES if k in campaign.vary]
        for i, values in enumerate(itertools.product(*(campaign.vary[k] for k in keys))):
            spec = {"id": f"{i:04d}", **DEFAULTS, **dict(zip(keys, values))}
            spec["noise_seed"] = int(spec["noise_seed"])
            spec["brake_in_swing"] = bool(spec["brake_in_swing"])
            specs.append(spec)
        return specs
    for i in range(campaign.runs):
        spec = {"id": f"{i:04d}", **DEFAULTS}
        for key in VARIABLES:  # a fixed order, so adding a variable does not reshuffle the others
            choice = campaign.vary.get(key)
            if choice is None:
                continue
            if isinstance(choice, list):
                value = choice[int(rng.integers(len(choice)))]
            else:
                value = float(rng.uniform(choice["min"], choice["max"]))
            spec[key] = value
        spec["noise_seed"] = int(spec["noise_seed"])
        spec["brake_in_swing"] = bool(spec["brake_in_swing"])
        specs.append(spec)
    return specs


def run_one(scenario_path: str, stop_time: float, spec: dict, run_dir: str) -> dict:
    """One single-pass run; writes result.json (or error.txt) in run_dir."""
    from . import master, report_run, scenario as scenario_mod
    from .loadpin_chain import PSI2

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        cycle = run_dir / "cycle.csv"
        cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                         f"1,{spec['payload_kg']!r},6.0,{spec['dig_resistance_N']!r},{spec['swing_deg']!r},"
                         f"{int(spec['brake_in_swing'])},2.5,1\n")
        if spec.get("plant"):  # the same scenario with another plant: its one line changed
            text = Path(scenario_path).read_text()
            for plant in PLANTS:
                text = text.replace(f'fmu = "{plant}"', f'fmu = "{spec["plant"]}"')
            scenario_path = str(run_dir / "scenario.toml")
            Path(scenario_path).write_text(text)
        overrides = {"operator.cycle_file": str(cycle), "loadpin.seed": spec["noise_seed"],
                     "drives.seed": spec["noise_seed"] % 2147483647,
                     "loadpin.mount_angle": PSI2 + math.radians(spec["mount_error_deg"])}
        if spec.get("noise_rms") is not None:
            overrides["loadpin.noise_rms"] = float(spec["noise_rms"])
        sc = scenario_mod.load(scenario_path, overrides)
        sc.stop_time = stop_time
        result = master.run(sc, progress=False)
        rows = report_run.passes(result)
        if len(rows) != 1:
            raise RuntimeError(f"expected one loaded swing, found {len(rows)}")
        row = rows[0]
        history = {}
        t = result.time
        sel = (t >= row["swing_start_s"]) & (t <= row["swing_end_s"])
        for name in report_run.estimators(result):
            history[name] = {"time": (t[sel] - row["swing_start_s"]).round(3).tolist(),
                             "payload": result[f"{name}.payload"][sel].round(1).tolist()}
        out = {"spec": spec, "pass": row, "history": history, "wall_time_s": result.wall_time,
               "plant": sc.fmus["plant"].path.stem}
        (run_dir / "result.json").write_text(json.dumps(out) + "\n")
        (run_dir / "error.txt").unlink(missing_ok=True)
        return out
    except Exception as err:  # one failing run is reported, the others go on
        (run_dir / "error.txt").write_text(f"{type(err).__name__}: {err}\n\n{traceback.format_exc()}")
        return {"spec": spec, "error": f"{type(err).__name__}: {err}"}


def run(campaign: Campaign, out_dir: Path, workers: int | None = None, progress: bool = True,
        dask_address: str | None = None) -> dict:
    """Run every unfinished run of the campaign, on local processes or on an existing Dask cluster
    (``dask_address``, e.g. "tcp://scheduler:8786"); returns counts."""
    out_dir = Path(out_dir)
    specs = run_specs(campaign)
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    (out_dir / "campaign.json").write_text(json.dumps({"name": campaign.name, "file": str(campaign.path),
                                                       "runs": specs}, indent=1) + "\n")
    todo = [s for s in specs if not (out_dir / "runs" / s["id"] / "result.json").exists()]
    failed = 0
    args = [(str(campaign.scenario), campaign.stop_time, s, str((out_dir / "runs" / s["id"]).resolve())) for s in todo]

    def collect(results):
        nonlocal failed
        for result in tqdm(results, total=len(args), desc=campaign.name, unit="run", disable=not progress):
            if "error" in result:
                failed += 1
                tqdm.write(f"run {result['spec']['id']} failed: {result['error']}")

    if dask_address is not None:
        from distributed import Client, as_completed
        with Client(dask_address) as client:
            futures = [client.submit(run_one, *a, pure=False) for a in args]
            collect(f.result() for f in as_completed(futures))
    else:
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            futures = [pool.submit(run_one, *a) for a in args]
            collect(f.result() for f in concurrent.futures.as_completed(futures))
    return {"runs": len(specs), "ran": len(todo), "skipped": len(specs) - len(todo), "failed": failed}
