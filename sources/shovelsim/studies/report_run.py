"""``shovelsim run SCENARIO``: run a scenario and write results.csv, summary.json and plots.

Per pass (from the operator's truth outputs): the payload, the swing's stop error, and over the
loaded swing the load-pin rope tension (the processor's filtered output) against the plant's
true tension. ``summary.json`` carries these in kg/N; once an estimator is in the loop each
method's estimate goes under ``estimates``.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

from shovelsim import files
from shovelsim.errors import check_interrupted
from shovelsim.sim import master
from shovelsim.sim import scenario as scenario_mod

PHASE_NAMES = {0: "start", 1: "dig", 2: "loaded swing", 3: "dump", 4: "return", 5: "done"}
METHODS = {1: "motor current", 2: "Method II", 3: "Method III"}
# The PayloadEstimator's pass_flags bits (interface description).
PASS_FLAGS = {1: "held load-pin value used", 2: "hoist brake set with the drive torque as input",
              4: "invalid measurements skipped", 8: "a filter restarted", 16: "load pin failed: motor current",
              32: "at the edge of the hypothesis range", 64: "the input changed mid-swing: only the swing's rest seen",
              128: "protection level beyond the alert limit", 256: "a load-pin fault bridged: its samples skipped",
              512: "the load pin on one bridge", 1024: "on one bridge the pin disagreed with the hoist drive",
              2048: "on one bridge, not yet checked against the hoist drive"}
PARTIAL = 64
UNTRUSTED_REASONS = (PASS_FLAGS[2], PASS_FLAGS[32], PASS_FLAGS[64], PASS_FLAGS[128], "untrusted input")
LOADED_SWING = 2
EDGE = 0.5  # [s] left out at both ends of a swing when comparing tensions (FIR delay, transients)


# What the run report reads, by role (scenario.ROLES): the scenario must record these (checked before the run).
REPORT_RECORD = (("operator", "phase"), ("operator", "pass_number"), ("operator", "pass_payload"),
                 ("operator", "swing_target"), ("operator", "hoist_brake"), ("plant", "theta1"), ("plant", "theta2"),
                 ("plant", "d3"), ("plant", "rope_tension"), ("plant", "payload_true"), ("drives", "hoist_current"),
                 ("drives", "crowd_current"), ("drives", "swing_current"))
ESTIMATOR_RECORD = ("payload", "payload_sigma", "pass_count", "pass_payload", "pass_payload_sigma", "status",
                    "pass_flags", "pass_trusted", "pass_method")
SMALLEST_TRUCK = 1000.0  # [kg] a truck target or payload below this is tonnes given as kilograms


def check_record(sc: scenario_mod.Scenario) -> None:
    """Refuse, before any work, a scenario that does not record what the report reads."""
    recorded = {f"{i}.{v}" for i, v in sc.record}
    estimators = {i for i, spec in sc.fmus.items() if spec.path.stem == "PayloadEstimator"
                  and any(r.startswith(f"{i}.") for r in recorded)}
    needed = [*(sc.column(role, v) for role, v in REPORT_RECORD),
              *(f"{e}.{v}" for e in sorted(estimators) for v in ESTIMATOR_RECORD)]
    missing = [name for name in needed if name not in recorded]
    if missing:
        raise scenario_mod.ScenarioError(f"{sc.path}: record.variables: the run report reads {', '.join(missing)}; "
                                         "add them to [record]")
    reported = sc.raw["scenario"].get("reported")
    if reported is not None and reported not in estimators:
        raise scenario_mod.ScenarioError(f"{sc.path}: scenario.reported: {reported} is not recorded; "
                                         f"add {reported}.pass_payload and the rest to [record]")


def plausibility_warnings(sc: scenario_mod.Scenario) -> list[str]:
    """Values that look like the wrong unit (tonnes given where kilograms are meant), one line each."""
    out = []
    target = sc.raw["scenario"].get("truck_target")
    if target is not None and target < SMALLEST_TRUCK:
        out.append(f"{sc.path}: scenario.truck_target = {target!r} kg: a truck target is in kg (363000.0, not 363)")
    for name, spec in sc.fmus.items():
        for key in ("truck_target", "payload_mass"):
            value = spec.parameters.get(key)
            if isinstance(value, (int, float)) and 0 < value < SMALLEST_TRUCK:
                out.append(f"{sc.path}: fmus.{name}.parameters.{key} = {value!r} kg: looks like tonnes; values are in kg")
        cycle = spec.parameters.get("cycle_file")
        if isinstance(cycle, str) and cycle and Path(cycle).is_file():
            with open(cycle, newline="") as f:
                for row in csv.DictReader(line for line in f if not line.startswith("#")):
                    try:
                        payload = float(row.get("payload_kg") or "nan")
                    except ValueError:
                        continue  # the Operator refuses the table with its own message
                    if 0 < payload < SMALLEST_TRUCK:
                        out.append(f"{cycle}: pass {row.get('pass')}: payload_kg = {payload:g}: looks like tonnes; "
                                   "payloads are in kg")
    return out


def _windows(time: np.ndarray, mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, end) where mask is true."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def estimators(result: master.Result) -> list[str]:
    """Instance names of the PayloadEstimator FMUs in the scenario (the method keys of the summary)."""
    return [name for name, spec in result.scenario.fmus.items() if spec.path.stem == "PayloadEstimator"
            and f"{name}.pass_payload" in result.columns]


def _latches(result: master.Result, name: str) -> list[int]:
    """Record indices at which the estimator latched a pass (its pass count changed upwards or restarted)."""
    count = result[f"{name}.pass_count"]
    return [k for k in range(1, len(count)) if count[k] != count[k - 1] and count[k] > 0]


def passes(result: master.Result) -> list[dict]:
    """Per-pass figures from the truth, the load-pin chain and each estimator."""
    t = result.time
    sc = result.scenario
    col = result.by_role
    phase = col("operator", "phase")
    number = col("operator", "pass_number")
    out = []
    for start, end in _windows(t, phase == LOADED_SWING):
        k = int(number[start])
        sel = slice(start, end)
        core = (t >= t[start] + EDGE) & (t <= t[end - 1] - EDGE)
        core[:start] = False
        core[end:] = False
        true_tension = col("plant", "rope_tension")[core].mean()
        row = {"pass": k,
               "payload_true": float(col("operator", "pass_payload")[start]),
               "swing_start_s": float(t[start]), "swing_end_s": float(t[end - 1]),
               "swing_target_deg": math.degrees(col("operator", "swing_target")[start]),
               "swing_stop_error_deg": math.degrees(col("plant", "theta1")[end - 1] - col("operator", "swing_target")[start]),
               "hoist_brake_in_swing": bool(col("operator", "hoist_brake")[sel].mean() > 0.5),
               "hoist_current_in_swing_A": float(np.abs(col("drives", "hoist_current")[core]).mean()),
               "rope_tension_true_N": float(true_tension),
               "estimates": {}}
        if "processor" in sc.roles and sc.column("processor", "rope_tension_filtered") in result.columns:
            lp = col("processor", "rope_tension_filtered")[core].mean()
            row["rope_tension_loadpin_N"] = float(lp)
            row["rope_tension_error_percent"] = float((lp / true_tension - 1) * 100)
        out.append(row)
    # Each estimator's latch that follows a swing's start (and precedes the next swing's) is its pass.
    starts = [r["swing_start_s"] for r in out] + [math.inf]
    for name in estimators(result):
        latches = _latches(result, name)
        latch_rows = {}  # record index of a latch -> the row it is the estimate of
        for i, row in enumerate(out):
            found = [k for k in latches if starts[i] <= t[k] < starts[i + 1]]
            if not found:
                row["estimates"][name] = {"payload_estimate": None, "detected": False}
                continue
            k = found[0]
            latch_rows[k] = row
            estimate, sigma = float(result[f"{name}.pass_payload"][k]), float(result[f"{name}.pass_payload_sigma"][k])
            swing = (t >= row["swing_start_s"]) & (t <= t[k])
            status = result[f"{name}.status"][swing].astype(int)
            entry = {
                "payload_estimate": estimate, "payload_sigma": sigma,
                "error_percent": (estimate / row["payload_true"] - 1) * 100 if row["payload_true"] else None,
                "detected": True, "detected_swing_end_s": float(t[k]),
                "status_max": int(status.max(initial=0)),
                "loadpin_held_samples": int(np.count_nonzero(status == 1))}
            if f"{name}.pass_protection_level" in result.columns:
                entry["protection_level"] = float(result[f"{name}.pass_protection_level"][k])
            if f"{name}.tare_count" in result.columns:  # the tare the pass was taken with (no flag: a mark)
                entry["tare"] = {"count": int(result[f"{name}.tare_count"][k]),
                                 "status": int(result[f"{name}.tare_status"][k]),
                                 "untared": int(result[f"{name}.tare_count"][k]) == 0}
                if f"{name}.tare_rejected" in result.columns:
                    entry["tare"].update(rejected=int(result[f"{name}.tare_rejected"][k]),
                                         reject_reason=int(result[f"{name}.tare_reject_reason"][k]))
            if f"{name}.pass_flags" in result.columns:  # the estimator's own verdict on the pass
                flags = int(result[f"{name}.pass_flags"][k])
                entry.update({"flags": flags, "flag_reasons": [text for bit, text in PASS_FLAGS.items() if flags & bit],
                              "flagged": not bool(result[f"{name}.pass_trusted"][k]),
                              "method": METHODS.get(int(result[f"{name}.pass_method"][k]), "?")})
            else:  # an input the estimate cannot trust (brake, invalid, numerical, fallback); held is not flagged
                entry["flagged"] = bool(np.any(status >= 2))
            row["estimates"][name] = entry
        _apply_revisions(result, name, latch_rows)
    reported = result.scenario.raw["scenario"].get("reported")
    for row in out:
        if reported in row["estimates"]:
            row["reported"] = reported_entry(row["estimates"], reported)
    return out


def _apply_revisions(result: master.Result, name: str, latch_rows: dict[int, dict]) -> None:
    """A pass the estimator weighed again at the first tare (``revisions`` stepping; a shift's cold start): its
    entry becomes the revised one (what the truck total holds), the figures at its latch kept under ``latched``."""
    if f"{name}.revisions" not in result.columns:
        return
    t = result.time
    count = result[f"{name}.revisions"]
    number = result[f"{name}.pass_count"]
    for r in (k for k in range(1, len(count)) if count[k] > count[k - 1]):
        revised = int(result[f"{name}.revised_pass"][r])
        earlier = [k for k in latch_rows if k < r and int(number[k]) == revised]
        if not earlier:
            continue  # a pass the report did not see latch (its swing outside the record)
        row = latch_rows[max(earlier)]
        entry = row["estimates"][name]
        flags = int(result[f"{name}.revised_pass_flags"][r])
        estimate = float(result[f"{name}.revised_pass_payload"][r])
        entry["latched"] = {key: entry[key] for key in ("payload_estimate", "payload_sigma", "protection_level",
                                                       "flags", "flagged") if key in entry}
        entry.update({"payload_estimate": estimate, "payload_sigma": float(result[f"{name}.revised_pass_payload_sigma"][r]),
                      "protection_level": float(result[f"{name}.revised_pass_protection_level"][r]),
                      "error_percent": (estimate / row["payload_true"] - 1) * 100 if row["payload_true"] else None,
                      "flags": flags, "flag_reasons": [text for bit, text in PASS_FLAGS.items() if flags & bit],
                      "flagged": not bool(result[f"{name}.revised_pass_trusted"][r]), "revised_s": float(t[r])})


def reported_entry(estimates: dict, reported: str) -> dict:
    """The pass's reported payload: the ``reported`` estimator's; but where it is untrusted (its bank restarted
    mid-swing when the load pin failed for good, flag 64; on one bridge the pin unchecked or at odds with the hoist
    drive, 2048 and 1024; its protection level beyond the alert limit, 128), the first other estimator's that saw
    the whole swing and is trusted (the motor-current estimator beside it), with ``replaces`` saying whose it stands
    for. Else the flagged one."""
    own = estimates[reported]
    if own.get("flagged", False):
        for name, entry in estimates.items():
            if name != reported and entry.get("payload_estimate") is not None and not entry.get("flagged", True) \
                    and not entry.get("flags", 0) & PARTIAL:
                return {"from": name, "replaces": reported, **entry}
    return {"from": reported, **own}


def summary(result: master.Result, bounds: list[float | None] | None = None) -> dict:
    """The run's summary.json: per pass the truth, the chain, each estimate and (``bounds``, shovelsim.studies.crlb)
    the payload's Cramér-Rao bound ``pass_crlb_sigma`` [kg]; the truck's totals."""
    rows = passes(result)
    for row, bound in zip(rows, bounds or []):
        row["pass_crlb_sigma"] = bound
    target = float(result.scenario.raw["scenario"].get("truck_target", 363000.0))
    truth = float(sum(r["payload_true"] for r in rows))
    truck = {"target": target, "payload_true": truth, "estimates": {}}

    def total(entries):
        """The sum of the trusted estimates; the others are counted, never summed in."""
        trusted = [e for e in entries if e.get("payload_estimate") is not None and not e["flagged"]]
        value = float(sum(e["payload_estimate"] for e in trusted))
        truth_trusted = float(sum(r["payload_true"] for r, e in zip(rows, entries) if e in trusted))
        return {"payload_estimate": value, "untrusted_passes": len(entries) - len(trusted),
                "error_percent": (value / truth - 1) * 100 if truth else None,
                "error_of_trusted_percent": (value / truth_trusted - 1) * 100 if truth_trusted else None,
                "against_target_percent": (value / target - 1) * 100}

    if rows and all("reported" in r for r in rows):
        first = rows[0]["reported"]
        truck["reported"] = {"from": first.get("replaces", first["from"]), **total([r["reported"] for r in rows])}
    for name in estimators(result):
        if rows:
            truck["estimates"][name] = total([r["estimates"][name] for r in rows])
    return {"scenario": result.scenario.name,
            "stop_time_s": result.scenario.stop_time,
            "real_time_factor": result.scenario.stop_time / result.wall_time,
            "passes": rows,
            "truck": truck}


def write_csv(result, path: Path) -> Path:
    """A record with .time [s] and .columns (name -> values) as CSV, one row per record instant: the time to 0.1 ms,
    every value as the shortest text that reads back to the same double (written by Arrow's C++ CSV writer, column
    by column, not value by value in Python: 0.1 s for the truck loading's 1.2 M values, where Python took 2 s)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.columns)
    table = pa.table([pa.array(np.round(np.asarray(result.time, dtype=float), 4)),
                      *(pa.array(np.asarray(result.columns[n], dtype=float)) for n in names)],
                     names=[f"c{k}" for k in range(len(names) + 1)])  # the header is written below, unquoted
    with open(path, "wb") as f:
        f.write((",".join(["time", *names]) + "\n").encode())
        pa_csv.write_csv(table, f, pa_csv.WriteOptions(include_header=False))
    return path


def _shade_phases(ax, result):
    phase = result.by_role("operator", "phase")
    colors = {1: "#f4e3c1", 2: "#d6e9f8", 3: "#e3d6f8", 4: "#e8e8e8"}
    for value, color in colors.items():
        for start, end in _windows(result.time, phase == value):
            ax.axvspan(result.time[start], result.time[end - 1], color=color, lw=0)


PLOTS = {"motions.png": "_plot_motions", "rope_tension.png": "_plot_rope", "payload_estimates.png": "_plot_estimates"}


def plot(result: master.Result, out_dir: Path) -> list[Path]:
    """motions.png; rope_tension.png where the scenario records the load-pin chain; payload_estimates.png
    where it has estimators. Returns the files written."""
    return [p for p in (draw(name, result, out_dir) for name in PLOTS) if p is not None]


def draw(name: str, result: master.Result, out_dir: Path) -> Path | None:
    """One of the run's PLOTS into out_dir, or None where the scenario does not record what it shows."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return globals()[PLOTS[name]](plt, result, Path(out_dir) / name)


class RunWorkers:
    """The run's plots and its passes' bounds computed in processes of their own, beside the summary and the CSV
    (3 s of matplotlib here against the run's 2 s). Made before the run: their fork server imports matplotlib while the run goes on, and
    each plot then has a worker forked from it. ``with`` ends them, drawn or not (an error, Ctrl-C)."""

    def __init__(self):
        import concurrent.futures
        import multiprocessing
        import threading
        context = multiprocessing.get_context("forkserver")  # never forked from this process mid-use (threads)
        context.set_forkserver_preload(["shovelsim.studies.report_run", "shovelsim.studies.headless_pyplot",
                                        "shovelsim.studies.crlb", "shovelsim.machine.estimator_reference"])
        self.pool = concurrent.futures.ProcessPoolExecutor(max_workers=len(PLOTS), mp_context=context)
        # the first worker waits for the fork server's imports (1 s): in a thread, so that the run starts now
        self.warming = threading.Thread(target=lambda: [f.result() for f in [self.pool.submit(int)
                                                                             for _ in PLOTS]], daemon=True)
        self.warming.start()
        self.pending = []

    def start(self, result: master.Result, out_dir: Path) -> None:
        """The passes' bounds and every plot of the run into out_dir on the workers, while the caller goes on."""
        self.warming.join()
        self.bounds = self.pool.submit(pass_bounds, result)
        self.pending = [self.pool.submit(draw, name, result, out_dir) for name in PLOTS]

    def written(self) -> list[Path]:
        """The plots drawn (waiting for them); a worker's error is raised here."""
        return [p for p in (f.result() for f in self.pending) if p is not None]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.warming.join()
        self.pool.shutdown(wait=True, cancel_futures=True)
        return False


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _plot_motions(plt, result: master.Result, path: Path) -> Path:
    """Motions, drive currents and payload over the run, the phases shaded (cf. the report's Figure F.1)."""
    from matplotlib.patches import Patch

    col = result.by_role
    t = result.time
    legend = [Patch(color=c, label=l) for c, l in (("#f4e3c1", "dig"), ("#d6e9f8", "loaded swing"),
                                                    ("#e3d6f8", "dump"), ("#e8e8e8", "return"))]
    fig, axes = plt.subplots(4, 1, figsize=(12, 11), sharex=True)
    for ax in axes:
        _shade_phases(ax, result)
    ax = axes[0]
    ax.plot(t, np.degrees(col("plant", "theta1")), label="swing theta1")
    ax.plot(t, np.degrees(col("operator", "swing_target")), "k:", lw=0.8, label="swing target")
    ax.set_ylabel("swing [deg]")
    ax.legend(handles=ax.get_lines() + legend, loc="upper right", fontsize=8, ncol=2)
    ax = axes[1]
    angle, = ax.plot(t, np.degrees(col("plant", "theta2")), color="tab:blue", label="handle angle theta2")
    ax.set_ylabel("handle angle [deg]")
    crowd = ax.twinx()  # a length beside an angle: an axis of its own
    extension, = crowd.plot(t, col("plant", "d3"), color="tab:orange", label="crowd extension d3")
    crowd.set_ylabel("crowd extension [m]")
    ax.legend(handles=[angle, extension], loc="upper right", fontsize=8)
    ax = axes[2]
    for axis in ("hoist", "crowd", "swing"):
        ax.plot(t, col("drives", f"{axis}_current"), lw=0.9, label=f"{axis} armature current (per motor)")
    for start, end in _windows(t, col("operator", "hoist_brake") > 0.5):
        ax.axvspan(t[start], t[end - 1], ymin=0.0, ymax=0.04, color="tab:red", lw=0)
    ax.set_ylabel("current [A]")
    ax.legend(loc="upper right", fontsize=8, title="red bar: hoist brake set", title_fontsize=8)
    ax = axes[3]
    ax.plot(t, col("plant", "payload_true") / 1e3, color="tab:brown", label="payload in the dipper (truth)")
    ax.set_ylabel("payload [t]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{result.scenario.name}: motions, drive currents and payload (cf. report Figure F.1)")
    return _save(plt, fig, path)


def _plot_rope(plt, result: master.Result, path: Path) -> Path | None:
    """The load-pin chain's rope tension and angle against the plant's (cf. the report's Figure 2.10); None
    where the scenario does not record them (an optional plot)."""
    sc = result.scenario
    needed = (("processor", "rope_tension"), ("processor", "rope_tension_filtered"), ("plant", "rope_tension"),
              ("processor", "rope_angle_filtered"), ("plant", "rope_angle"))
    if not all(role in sc.roles and sc.column(role, v) in result.columns for role, v in needed):
        return None
    col = result.by_role
    t = result.time
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    _shade_phases(ax1, result)
    ax1.plot(t, col("processor", "rope_tension") / 1e6, color="tab:blue", alpha=0.3, lw=0.7, label="load pin, raw")
    ax1.plot(t, col("processor", "rope_tension_filtered") / 1e6, color="tab:blue", lw=1.2, label="load pin, FIR")
    ax1.plot(t, col("plant", "rope_tension") / 1e6, "k--", lw=1.0, label="plant (truth)")
    ax1.set_ylabel("rope tension [MN]")
    ax1.legend(loc="upper right", fontsize=8)
    _shade_phases(ax2, result)
    ax2.plot(t, np.degrees(col("processor", "rope_angle_filtered")), color="tab:green", lw=1.0, label="load pin, FIR")
    ax2.plot(t, np.degrees(col("plant", "rope_angle")), "k--", lw=1.0, label="plant (truth)")
    ax2.set_ylabel("included rope angle [deg]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{sc.name}: rope tension and angle from the load-pin chain (cf. report Figure 2.10)")
    return _save(plt, fig, path)


def _plot_estimates(plt, result: master.Result, path: Path) -> Path | None:
    """Each pass's estimates during its loaded swing with a +-1 sigma band against the truth (cf. the
    report's Figure 3.2); None without estimators or passes."""
    methods, rows = estimators(result), passes(result)
    if not (methods and rows):
        return None
    t = result.time
    fig, axes = plt.subplots(1, len(rows), figsize=(3.2 * len(rows) + 1, 4), sharey=True, squeeze=False)
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]
    for ax, row in zip(axes[0], rows):
        sel = (t >= row["swing_start_s"]) & (t <= row["swing_end_s"] + 0.3)
        tt = t[sel] - row["swing_start_s"]
        for m, color in zip(methods, colors):
            est, sig = result[f"{m}.payload"][sel] / 1e3, result[f"{m}.payload_sigma"][sel] / 1e3
            latched = row["estimates"].get(m, {})
            untrusted = latched.get("flagged", False)  # drawn dashed and faint, its latched value hollow
            ax.plot(tt, est, color=color, lw=1.0 if untrusted else 1.2, ls="--" if untrusted else "-",
                    alpha=0.45 if untrusted else 1.0, label=m)
            ax.fill_between(tt, est - sig, est + sig, color=color, alpha=0.07 if untrusted else 0.2, lw=0)
            if latched.get("payload_estimate") is not None:
                ax.plot(row["swing_end_s"] - row["swing_start_s"], latched["payload_estimate"] / 1e3, "o", ms=6,
                        color=color, markerfacecolor="none" if untrusted else color)
        ax.axhline(row["payload_true"] / 1e3, color="k", ls="--", lw=1, label="truth")
        ax.set_title(f"pass {row['pass']}" + (" (hoist brake set)" if row["hoist_brake_in_swing"] else ""), fontsize=9)
        ax.set_xlabel("time into the loaded swing [s]")
        ax.set_ylim(0, 130)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("payload [t]")
    from matplotlib.lines import Line2D
    key = [Line2D([], [], color="grey", marker="o", label="latched pass: trusted"),
           Line2D([], [], color="grey", ls="--", alpha=0.45, marker="o", markerfacecolor="none",
                  label="untrusted (flagged): dashed, hollow")]
    handles = [h for h in axes[0][0].get_lines() if not h.get_label().startswith("_")][:len(methods) + 1]
    axes[0][0].legend(handles=handles + key, fontsize=7, loc="lower right")
    fig.suptitle(f"{result.scenario.name}: payload estimate during each loaded swing, +-1 sigma (cf. report Figure 3.2)")
    return _save(plt, fig, path)


def _cell(e: dict) -> str:
    if e.get("payload_estimate") is None:
        return f" {'not detected':>34} |"
    flag = ("*" if "latched" in e else " ") + ("!" if e["flagged"] else " ")
    error = "    n/a" if e["error_percent"] is None else f"{e['error_percent']:+6.2f}%"  # an empty pass
    return f" {e['payload_estimate'] / 1e3:17.2f} t {error} {e['payload_sigma'] / 1e3:5.2f} t{flag}|"


def print_table(s: dict) -> None:
    print(f"{s['scenario']}: {len(s['passes'])} passes, real-time factor {s['real_time_factor']:.1f}")
    methods = list(s["passes"][0]["estimates"]) if s["passes"] else []
    reported = s["truck"].get("reported")
    head = f"{'pass':>4} {'payload':>8} {'brake':>5} {'Tp load pin':>11} |"
    bounded = any(r.get("pass_crlb_sigma") is not None for r in s["passes"])
    if reported:
        head += f" {'REPORTED: estimate  error  sigma':>34} | {'PL':>7} | {'from':<14}|"
    if bounded:
        head += f" {'CRLB':>7} |"
    for m in methods:
        head += f" {m + ': estimate  error  sigma':>34} |"
    print(head)
    for r in s["passes"]:
        line = (f"{r['pass']:>4} {r['payload_true'] / 1e3:6.1f} t {'set' if r['hoist_brake_in_swing'] else '-':>5} "
                + (f"{r['rope_tension_error_percent']:+10.2f}%" if "rope_tension_error_percent" in r else " " * 11) + " |")
        if reported:
            level = r["reported"].get("protection_level")
            line += _cell(r["reported"]) + (f" {level / 1e3:5.2f} t |" if level is not None else f" {'':>7} |")
            line += f" {r['reported'].get('method', ''):<14}|"
        if bounded:
            bound = r.get("pass_crlb_sigma")
            line += f" {bound / 1e3:5.2f} t |" if bound is not None else f" {'':>7} |"
        for m in methods:
            line += _cell(r["estimates"][m])
        print(line)
    truck = s["truck"]
    print(f"truck: {truck['payload_true'] / 1e3:.1f} t loaded (truth) against a target of {truck['target'] / 1e3:.0f} t")
    for m, e in ([("REPORTED", reported)] if reported else []) + list(truck["estimates"].items()):
        missing = f"; {e['untrusted_passes']} untrusted pass(es) not summed" if e["untrusted_passes"] else ""
        if e["untrusted_passes"] and e["error_of_trusted_percent"] is not None:
            missing += f", the trusted ones {e['error_of_trusted_percent']:+.2f} % of their truth"
        of_truth = f"{e['error_percent']:+.2f} % of truth, " if e["error_percent"] is not None else ""
        print(f"  {m}: {e['payload_estimate'] / 1e3:.1f} t ({of_truth}{e['against_target_percent']:+.2f} % against "
              f"target{missing})")
    reasons = sorted({why for r in s["passes"] for e in r["estimates"].values() if e.get("flagged")
                      for why in e.get("flag_reasons", ["untrusted input"]) if why in UNTRUSTED_REASONS})
    if reasons:
        print("! flagged, untrusted: " + "; ".join(reasons))
    revised = [(r["pass"], e) for r in s["passes"] for e in r["estimates"].values() if "latched" in e]
    if revised:
        pass_number, e = revised[0]
        print(f"* weighed again at the first tare (latched before it, with the dipper's prior: pass {pass_number} read "
              f"{e['latched']['payload_estimate'] / 1e3:.2f} t, sigma {e['latched']['payload_sigma'] / 1e3:.2f} t)")


RUN_FILES = {"results.csv", "summary.json", "motions.png", "rope_tension.png", "payload_estimates.png"}


def pass_bounds(result: master.Result) -> list[float | None] | None:
    """Each pass's Cramér-Rao bound [kg] (shovelsim.studies.crlb: 0.1 s a pass here; None for an empty pass); None
    where the record lacks what the bound reads."""
    from shovelsim.studies import crlb
    if not crlb.recorded(result):
        return None
    return [None if w is None else crlb.window_bound(result, *w) for w in crlb.windows(result, passes(result))]


def prepare_out_dir(out_dir: Path) -> tuple[Path, Path]:
    """Check, before any work, that ``out_dir`` may be written: absent, empty or an earlier run's folder (a
    symbolic link followed), its parent creatable. Returns the real folder and a fresh staging folder beside it
    (see files.swap_in)."""
    real = files.claim_folder(out_dir, "run", legacy=RUN_FILES)
    return real, files.staging_beside(real, Path(out_dir))


def run(path: Path, out_dir: Path | None = None, overrides: dict | None = None, progress: bool | None = None,
        engine: str = "auto", plots: bool = True) -> dict:
    """Run a scenario with the engine chosen (shovelsim.sim.engine: the FMU container where the scenario can be
    contained, else the Python master) and write results.csv, summary.json and (``plots``) the plots into
    ``out_dir`` (default out/<scenario name>/), replacing an older run's folder whole only once everything is
    written."""
    from shovelsim.sim import engine as engines
    sc = scenario_mod.load(path, overrides)
    check_record(sc)
    used = engines.choose(sc, engine)
    for line in plausibility_warnings(sc):
        print(f"warning: {line}", file=sys.stderr)
    out_dir = Path(out_dir) if out_dir else Path("out") / sc.name
    real, staging = prepare_out_dir(out_dir)
    try:
        with RunWorkers() if plots else contextlib.nullcontext() as workers:
            result = engines.run(sc, used, progress=progress)
            if workers:
                workers.start(result, staging)
            write_csv(result, staging / "results.csv")
            s = summary(result, workers.bounds.result() if workers else pass_bounds(result))
            (staging / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
            written = workers.written() if workers else []
        check_interrupted()  # a signal whose exception was lost on the way (in a __del__): nothing is put in place
        files.mark(staging, "run", scenario=sc.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # the older run's folder stays as it was
        raise
    files.swap_in(staging, real, out_dir)
    print_table(s)
    print(f"engine: {used}" + ("" if used == "container" else f" ({engines.why_not_container(sc) or 'as asked'})"))
    print(f"wrote {out_dir / 'results.csv'}, {out_dir / 'summary.json'}"
          + "".join(f", {out_dir / p.name}" for p in written))
    return s
