"""``shovelsim regress SUITE``: run a suite's cases, compare each with its golden result, report.

Each case runs as a campaign's run does (shovelsim.studies.campaign.execute: local worker processes or a Dask
cluster, a crashed worker's run retried alone, Ctrl-C keeps what finished): its folder under ``cases/`` is named
by the hash of everything it depends on (the case, the scenario documents, the cycle, the FMU binaries, the
engine), so a finished case is not run again and a changed one never reuses a stale result. Its outcome (per pass
and estimator the payload, sigma, flags and trusted verdict; per truck the reported total; the compared signals
every ``signal_interval``) is compared with the golden (``<suite>.golden/<case>.json``) under the case's
tolerances (shovelsim.studies.suite), and ``--update`` writes the outcomes as the new goldens.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shovelsim import files, version
from shovelsim.errors import ShovelsimError
from shovelsim.sim import engine as engines
from shovelsim.sim import scenario as scenario_mod
from shovelsim.studies import report_run
from shovelsim.studies.campaign import execute, in_run_folder, scenario_fingerprint, with_plant
from shovelsim.studies.suite import Case, Suite

GOLDEN_FORMAT = 1
SIGNIFICANT = 6  # digits kept of a signal's values in a golden


class RegressError(ShovelsimError, ValueError):
    """A suite that cannot be run or compared as asked: one line saying why."""


def _round(value: float, digits: int = SIGNIFICANT) -> float:
    return float(f"{value:.{digits}g}")


def outcome(result, case_spec: dict, interval: float) -> dict:
    """What a case's run is compared by, from its record: per pass and estimator (and the reported payload) the
    estimate [kg], its sigma [kg], flags and verdict; per truck of the cycle the reported total; the signals."""
    rows = report_run.passes(result)
    passes = []
    for row in rows:
        entries = dict(row["estimates"])
        if "reported" in row:
            entries["reported"] = row["reported"]
        passes.append({"pass": row["pass"], "payload_true": row["payload_true"],
                       "swing_start_s": round(row["swing_start_s"], 3), "swing_end_s": round(row["swing_end_s"], 3),
                       "estimates": {name: _estimate(e) for name, e in entries.items()}})
    trucks = []
    for numbers in case_spec["trucks"]:
        mine = [p for p in passes if p["pass"] in numbers]
        trusted = [p["estimates"]["reported"] for p in mine if "reported" in p["estimates"]
                   and p["estimates"]["reported"]["trusted"]]
        trucks.append({"passes": numbers, "payload_true": sum(p["payload_true"] for p in mine),
                       "payload": round(sum(e["payload"] for e in trusted), 1),
                       "sigma": round(math.sqrt(sum(e["sigma"] ** 2 for e in trusted)), 1),
                       "untrusted_passes": len(mine) - len(trusted)})
    grid = np.arange(0.0, result.time[-1] + 1e-9, interval)
    index = np.clip(np.searchsorted(result.time, grid + 1e-9, side="right") - 1, 0, len(result.time) - 1)
    signals = {name: [_round(v) for v in np.asarray(result[name], dtype=float)[index]] for name in case_spec["signals"]}
    return {"passes": passes, "trucks": trucks, "signals": {"interval": interval, "values": signals}}


def _estimate(entry: dict) -> dict:
    """One estimator's pass, to its meaningful digits."""
    if entry.get("payload_estimate") is None:
        return {"payload": None, "sigma": None, "flags": None, "trusted": False, "detected": False}
    out = {"payload": round(entry["payload_estimate"], 1), "sigma": round(entry["payload_sigma"], 1),
           "flags": entry.get("flags", 0), "trusted": not entry["flagged"], "detected": True}
    if "from" in entry:
        out["from"] = entry["from"]
    return out


@in_run_folder
def run_case(scenario_path: str, stop_time: float, spec: dict, run_dir: Path, engine: str = "auto") -> dict:
    """One case's run (campaign.execute's target; in_run_folder writes its result.json, or error.txt)."""
    case = spec["case"]
    base = scenario_mod.load(scenario_path)
    path = with_plant(base, scenario_path, case["plant"], run_dir) if case["plant"] else Path(scenario_path)
    sc = scenario_mod.load(path, {**case["overrides"], base.column("operator", "cycle_file"): case["cycle"]})
    sc.stop_time = stop_time
    started = time.perf_counter()
    result = engines.run(sc, engine, progress=False)
    out = outcome(result, case, spec["interval"])
    expected = sum(len(t) for t in case["trucks"])
    if len(out["passes"]) != expected:
        raise RegressError(f"the run ends at {stop_time:g} s with {len(out['passes'])} of the cycle's {expected} "
                           "passes swung: give the case a longer stop_time")
    out.update(case=case["case"], engine=engines.choose(sc, engine), wall_time_s=time.perf_counter() - started,
               made_from=spec["made_from"])
    return {"spec": spec, **out}


def made_from(case: Case) -> dict:
    """The FMU binaries' and the documents' hashes a case's outcome comes from (stored in its golden)."""
    fingerprint = scenario_fingerprint(case.scenario)
    spec = {**case.spec(), "scenario": case.scenario.name, "cycle": case.cycle.name}  # no host path in it
    documents = json.dumps([fingerprint["scenario"], case.cycle.read_text(encoding="utf-8"), spec],
                           sort_keys=True, default=str)
    return {"binaries": fingerprint["binaries"], "documents": hashlib.sha256(documents.encode()).hexdigest()}


def case_specs(suite: Suite, cases: list[str], overrides: dict, engine: str) -> list[dict]:
    """Each case's run spec with its identity ("id": the case's name and the hash of what it depends on)."""
    specs = []
    for name in cases:
        case = suite.cases[name]
        run = case.spec()
        run["overrides"] = {**run["overrides"], **overrides}
        spec = {"case": run, "interval": suite.signal_interval, "engine": engine, "made_from": made_from(case)}
        digest = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:10]
        spec["id"] = f"{name}-{engine}-{digest}"
        specs.append(spec)
    return specs


def read_result(run_dir: Path) -> dict | None:
    try:
        result = json.loads((Path(run_dir) / "result.json").read_text())
    except (OSError, ValueError):
        return None
    return result if isinstance(result, dict) and isinstance(result.get("passes"), list) else None


# -- comparison ----------------------------------------------------------------------------------------------------

@dataclass
class Check:
    """One compared quantity of one case: a JUnit testcase."""
    case: str
    quantity: str
    ok: bool
    golden: object = None
    new: object = None
    tolerance: object = None
    message: str = ""
    tube: dict | None = field(default=None, repr=False)  # a signal's: time, golden, lower, upper, new, first_exit


def _allowed(tol: dict, golden: float, sigmas: tuple[float, float] | None = None) -> float:
    allowed = max(tol.get("abs", 0.0), tol.get("rel", 0.0) * abs(golden))
    if sigmas is not None and "sigmas" in tol:
        allowed = max(allowed, tol["sigmas"] * math.hypot(*sigmas))
    return allowed


def _value_check(case, quantity, golden, new, tol, sigmas=None, unit="kg") -> Check:
    if golden is None or new is None:
        ok = golden is None and new is None
        return Check(case, quantity, ok, golden, new, None, "" if ok else
                     f"{'no golden value' if golden is None else 'no estimate now'}: golden {golden}, now {new}")
    allowed = _allowed(tol, golden, sigmas)
    ok = abs(new - golden) <= allowed
    return Check(case, quantity, ok, golden, new, allowed, "" if ok else
                 f"{golden:.1f} -> {new:.1f} {unit} ({new - golden:+.1f}; allowed +-{allowed:.1f})")


def tube(time: np.ndarray, golden: np.ndarray, spec: dict) -> tuple[np.ndarray, np.ndarray]:
    """The tube around a golden curve on a uniform grid: at each instant the lowest and highest golden value within
    ``spec["time"]`` of it, widened by max(``value``, ``rel`` x the golden's range)."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    step = time[1] - time[0] if len(time) > 1 else 1.0
    half = int(math.floor(spec["time"] / step + 1e-9))
    width = max(spec.get("value", 0.0), spec.get("rel", 0.0) * float(np.ptp(golden)) if len(golden) else 0.0)
    size = 2 * half + 1
    return (minimum_filter1d(golden, size, mode="nearest") - width,
            maximum_filter1d(golden, size, mode="nearest") + width)


def _signal_check(case: str, name: str, golden: dict, new: dict, spec: dict) -> Check:
    interval = golden["signals"]["interval"]
    g = np.asarray(golden["signals"]["values"].get(name, []), dtype=float)
    n = np.asarray(new["signals"]["values"].get(name, []), dtype=float)
    if not len(g):
        return Check(case, f"signal {name}", False, message="not in the golden: update the goldens")
    length = min(len(g), len(n))
    t = np.arange(length) * interval
    lower, upper = tube(np.arange(len(g)) * interval, g, spec)
    lower, upper = lower[:length], upper[:length]
    outside = ~((n[:length] >= lower) & (n[:length] <= upper))  # NaN is outside
    short = abs(len(g) - len(n)) * interval > spec["time"]
    first = float(t[np.argmax(outside)]) if outside.any() else (float(length * interval) if short else None)
    ok = first is None
    worst = float(np.nanmax(np.maximum(lower - n[:length], n[:length] - upper))) if length else 0.0
    message = "" if ok else (f"leaves its tube at {first:.2f} s ({int(outside.sum())} of {length} samples outside, "
                             f"by up to {worst:.4g})" if outside.any() else
                             f"ends at {len(n) * interval:.2f} s, the golden at {len(g) * interval:.2f} s")
    return Check(case, f"signal {name}", ok, tolerance=spec, message=message,
                 tube={"time": t.tolist(), "golden": g[:length].tolist(), "lower": lower.tolist(),
                       "upper": upper.tolist(), "new": n[:length].tolist(), "first_exit": first} if not ok else None)


def compare(case: str, golden: dict, new: dict, tolerances: dict) -> list[Check]:
    """Every compared quantity of a case: the passes swung, each pass's estimates, each truck, each signal."""
    checks = []
    gp, np_ = golden["passes"], new["passes"]
    same = [(p["pass"], p["payload_true"]) for p in gp] == [(p["pass"], p["payload_true"]) for p in np_]
    checks.append(Check(case, "passes", same, len(gp), len(np_), message="" if same else
                        f"{len(gp)} passes in the golden, {len(np_)} now (or their true payloads differ)"))
    for old, now in zip(gp, np_) if same else ():
        for name in sorted(set(old["estimates"]) | set(now["estimates"])):
            o, n = old["estimates"].get(name), now["estimates"].get(name)
            prefix = f"pass {old['pass']} {name}"
            if o is None or n is None:
                checks.append(Check(case, prefix, False, message=f"{name} {'not in the golden' if o is None else 'gone'}"))
                continue
            own = {**tolerances, **tolerances.get("estimators", {}).get(name, {})}
            trusted = o["trusted"] or n["trusted"]
            if trusted:  # an untrusted estimate says "I don't know": its value and sigma are noise
                sig = (o["sigma"], n["sigma"]) if o["sigma"] is not None and n["sigma"] is not None else None
                checks.append(_value_check(case, f"{prefix} payload", o["payload"], n["payload"], own["payload"], sig))
                checks.append(_value_check(case, f"{prefix} sigma", o["sigma"], n["sigma"], own["payload_sigma"]))
            if own["flags"]:  # of an untrusted pass the verdict, not every reason the noise may add to it
                keys = ("flags", "trusted", "detected", "from") if trusted else ("trusted", "detected", "from")
                was, now_ = {k: o.get(k) for k in keys}, {k: n.get(k) for k in keys}
                checks.append(Check(case, f"{prefix} flags", was == now_, was, now_, message="" if was == now_ else
                                    ", ".join(f"{k} {was[k]} -> {now_[k]}" for k in keys if was[k] != now_[k])))
    if len(golden["trucks"]) == len(new["trucks"]):
        for k, (o, n) in enumerate(zip(golden["trucks"], new["trucks"]), start=1):
            checks.append(_value_check(case, f"truck {k} payload", o["payload"], n["payload"], tolerances["truck"],
                                       (o["sigma"], n["sigma"])))
            same = o["untrusted_passes"] == n["untrusted_passes"]
            checks.append(Check(case, f"truck {k} untrusted passes", same, o["untrusted_passes"], n["untrusted_passes"],
                                message="" if same else f"{o['untrusted_passes']} -> {n['untrusted_passes']}"))
    else:
        checks.append(Check(case, "trucks", False, len(golden["trucks"]), len(new["trucks"]),
                            message=f"{len(golden['trucks'])} trucks in the golden, {len(new['trucks'])} now"))
    for name, spec in sorted(tolerances["signals"].items()):
        checks.append(_signal_check(case, name, golden, new, spec))
    return checks


# -- goldens -------------------------------------------------------------------------------------------------------

def golden_document(result: dict) -> dict:
    """A case's outcome as its golden: compact, with what it was made from."""
    return {"format": GOLDEN_FORMAT, "case": result["case"], "engine": result["engine"],
            "made_from": {**result["made_from"], "shovelsim": version()}, "passes": result["passes"],
            "trucks": result["trucks"], "signals": result["signals"]}


def differences(golden: dict, now: dict) -> list[str]:
    """What a case's golden was made from that differs now: the FMU binaries by name, the documents."""
    names = sorted(n for n in set(golden.get("binaries", {})) | set(now["binaries"])
                   if golden.get("binaries", {}).get(n) != now["binaries"].get(n))
    return names + (["the scenario, cycle or case"] if golden.get("documents") != now["documents"] else [])


def read_golden(path: Path) -> dict:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise RegressError(f"{path}: no golden result: run shovelsim regress with --update to make it") from err
    except (OSError, ValueError) as err:
        raise RegressError(f"{path}: not a readable golden result ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != GOLDEN_FORMAT or not isinstance(doc.get("passes"), list):
        raise RegressError(f"{path}: not a golden result of format {GOLDEN_FORMAT}: run --update to remake it")
    return doc


def write_golden(path: Path, result: dict) -> None:
    """A golden, atomically; signals one per line, so that a diff of two goldens reads."""
    doc = golden_document(result)
    signals = doc.pop("signals")
    text = json.dumps(doc, indent=1)[:-2]
    lines = [f'  {json.dumps(name)}: {json.dumps(values)}' for name, values in signals["values"].items()]
    text += (',\n "signals": {"interval": ' + json.dumps(signals["interval"]) + ', "values": {\n' + ",\n".join(lines)
             + "\n }}\n}\n")
    json.loads(text)  # what is written reads back
    files.write_text(path, text)


# -- the command -----------------------------------------------------------------------------------------------------

@dataclass
class Outcome:
    """What ``regress`` found: every check, the failed cases' errors, each case's time, what --update changed."""
    checks: list[Check]
    errors: dict[str, str]
    times: dict[str, float]
    engines: list[str]
    updated: list[str] = field(default_factory=list)
    changes: list[Check] = field(default_factory=list)  # with --update: what differs from the old goldens
    provenance: dict[str, list[str]] = field(default_factory=dict)  # per case: what differs from its golden's making

    @property
    def regressed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]


def select(suite: Suite, quick: bool = False, names: list[str] | None = None) -> list[str]:
    """The cases to run: the named ones, else the quick subset, else all (unknown names refused)."""
    if names:
        unknown = [n for n in names if n not in suite.cases]
        if unknown:
            raise RegressError(f"{suite.path}: --case {unknown[0]}: no such case (known: {', '.join(suite.cases)})")
        return list(dict.fromkeys(names))
    chosen = [n for n, c in suite.cases.items() if c.quick] if quick else list(suite.cases)
    if not chosen:
        raise RegressError(f"{suite.path}: --quick: no case has quick = true")
    return chosen


def regress(suite: Suite, out_dir: Path, cases: list[str], overrides: dict | None = None,
            engines: tuple[str, ...] = ("auto",), update: bool = False, workers: int | None = None,
            dask_address: str | None = None, progress: bool = True) -> Outcome:
    """Run ``cases`` on each engine (resuming finished ones in ``out_dir/cases``), compare the first engine's with
    the goldens (and every other engine's with the first's), or with ``update`` write them as the goldens."""
    overrides = overrides or {}
    goldens = {} if update else {name: read_golden(suite.golden_file(name)) for name in cases}  # before any run
    specs = {engine: case_specs(suite, cases, overrides, engine) for engine in engines}
    folder = Path(out_dir) / "cases"
    args = [(s["case"]["scenario"], s["case"]["stop_time"], s, str((folder / s["id"]).resolve()), s["engine"])
            for engine in engines for s in specs[engine] if read_result(folder / s["id"]) is None]
    execute(run_case, args, suite.name, workers, dask_address, progress)
    checks, errors, times, results, provenance = [], {}, {}, {}, {}
    for engine in engines:
        for name, spec in zip(cases, specs[engine]):
            result = read_result(folder / spec["id"])
            label = name if engine == engines[0] else f"{name}@{engine}"
            if result is None:
                error = folder / spec["id"] / "error.txt"
                errors[label] = error.read_text().splitlines()[0] if error.is_file() else "did not run"
                continue
            results[label] = result
            times[label] = result["wall_time_s"]
            reference = goldens.get(name) if engine == engines[0] else results.get(name)
            if reference is not None:
                checks += compare(label, reference, result, suite.cases[name].compare)
            if engine == engines[0] and name in goldens:
                provenance[name] = differences(goldens[name]["made_from"], result["made_from"])
    outcome = Outcome(checks, errors, times, list(engines), provenance=provenance)
    if update and not errors:
        for name in cases:
            path = suite.golden_file(name)
            try:
                old = read_golden(path)
            except RegressError:
                old = None
            outcome.changes += [c for c in (compare(name, old, results[name], suite.cases[name].compare)
                                            if old else []) if not c.ok]
            write_golden(path, results[name])
            outcome.updated.append(name)
    return outcome
