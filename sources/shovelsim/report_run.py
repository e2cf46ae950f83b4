"""``shovelsim run SCENARIO``: run a scenario and write results.csv, summary.json and plots.

Per pass (from the operator's truth outputs): the payload, the swing's stop error, and over the
loaded swing the load-pin rope tension (the processor's filtered output) against the plant's
true tension. ``summary.json`` carries these in kg/N; once an estimator is in the loop each
method's estimate goes under ``estimates``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from . import master, scenario as scenario_mod

PHASE_NAMES = {0: "start", 1: "dig", 2: "loaded swing", 3: "dump", 4: "return", 5: "done"}
LOADED_SWING = 2
EDGE = 0.5  # [s] left out at both ends of a swing when comparing tensions (FIR delay, transients)


def _windows(time: np.ndarray, mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, end) where mask is true."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def passes(result: master.Result) -> list[dict]:
    """Per-pass figures from the truth and the load-pin chain."""
    t = result.time
    phase = result["operator.phase"]
    number = result["operator.pass_number"]
    out = []
    for start, end in _windows(t, phase == LOADED_SWING):
        k = int(number[start])
        sel = slice(start, end)
        core = (t >= t[start] + EDGE) & (t <= t[end - 1] - EDGE)
        core[:start] = False
        core[end:] = False
        true_tension = result["plant.rope_tension"][core].mean()
        row = {"pass": k,
               "payload_true": float(result["operator.pass_payload"][start]),
               "swing_start_s": float(t[start]), "swing_end_s": float(t[end - 1]),
               "swing_target_deg": math.degrees(result["operator.swing_target"][start]),
               "swing_stop_error_deg": math.degrees(result["plant.theta1"][end - 1] - result["operator.swing_target"][start]),
               "hoist_brake_in_swing": bool(result["operator.hoist_brake"][sel].mean() > 0.5),
               "hoist_current_in_swing_A": float(np.abs(result["drives.hoist_current"][core]).mean()),
               "rope_tension_true_N": float(true_tension),
               "estimates": {}}
        if "processor.rope_tension_filtered" in result.columns:
            lp = result["processor.rope_tension_filtered"][core].mean()
            row["rope_tension_loadpin_N"] = float(lp)
            row["rope_tension_error_percent"] = float((lp / true_tension - 1) * 100)
        out.append(row)
    return out


def summary(result: master.Result) -> dict:
    rows = passes(result)
    target = float(result.scenario.raw["scenario"].get("truck_target", 363000.0))
    return {"scenario": result.scenario.name,
            "stop_time_s": result.scenario.stop_time,
            "real_time_factor": result.scenario.stop_time / result.wall_time,
            "passes": rows,
            "truck": {"target": target, "payload_true": float(sum(r["payload_true"] for r in rows)), "estimates": {}}}


def write_csv(result: master.Result, path: Path) -> Path:
    names = list(result.columns)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *names])
        for k, t in enumerate(result.time):
            w.writerow([f"{t:.4f}", *(repr(float(result.columns[n][k])) for n in names)])
    return path


def _shade_phases(ax, result):
    phase = result["operator.phase"]
    colors = {1: "#f4e3c1", 2: "#d6e9f8", 3: "#e3d6f8", 4: "#e8e8e8"}
    for value, color in colors.items():
        for start, end in _windows(result.time, phase == value):
            ax.axvspan(result.time[start], result.time[end - 1], color=color, lw=0)


def plot(result: master.Result, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    t = result.time
    paths = []
    legend = [Patch(color=c, label=l) for c, l in (("#f4e3c1", "dig"), ("#d6e9f8", "loaded swing"),
                                                    ("#e3d6f8", "dump"), ("#e8e8e8", "return"))]
    fig, axes = plt.subplots(4, 1, figsize=(12, 11), sharex=True)
    ax = axes[0]
    _shade_phases(ax, result)
    ax.plot(t, np.degrees(result["plant.theta1"]), label="swing theta1")
    ax.plot(t, np.degrees(result["operator.swing_target"]), "k:", lw=0.8, label="swing target")
    ax.set_ylabel("swing [deg]")
    ax.legend(handles=ax.get_lines() + legend, loc="upper right", fontsize=8, ncol=2)
    ax = axes[1]
    _shade_phases(ax, result)
    ax.plot(t, np.degrees(result["plant.theta2"]), label="handle angle theta2 [deg]")
    ax.plot(t, result["plant.d3"] * 10, label="crowd extension d3 [dm]")
    ax.set_ylabel("handle")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    _shade_phases(ax, result)
    for axis in ("hoist", "crowd", "swing"):
        ax.plot(t, result[f"drives.{axis}_current"], lw=0.9, label=f"{axis} armature current (per motor)")
    brake = result["operator.hoist_brake"] > 0.5
    for start, end in _windows(t, brake):
        ax.axvspan(t[start], t[end - 1], ymin=0.0, ymax=0.04, color="tab:red", lw=0)
    ax.set_ylabel("current [A]")
    ax.legend(loc="upper right", fontsize=8, title="red bar: hoist brake set", title_fontsize=8)
    ax = axes[3]
    _shade_phases(ax, result)
    ax.plot(t, result["plant.payload_true"] / 1e3, color="tab:brown", label="payload in the dipper (truth)")
    ax.set_ylabel("payload [t]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{result.scenario.name}: motions, drive currents and payload (cf. report Figure F.1)")
    fig.tight_layout()
    paths.append(out_dir / "motions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    if "processor.rope_tension" in result.columns:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
        _shade_phases(ax1, result)
        ax1.plot(t, result["processor.rope_tension"] / 1e6, color="tab:blue", alpha=0.3, lw=0.7, label="load pin, raw")
        ax1.plot(t, result["processor.rope_tension_filtered"] / 1e6, color="tab:blue", lw=1.2, label="load pin, FIR")
        ax1.plot(t, result["plant.rope_tension"] / 1e6, "k--", lw=1.0, label="plant (truth)")
        ax1.set_ylabel("rope tension [MN]")
        ax1.legend(loc="upper right", fontsize=8)
        _shade_phases(ax2, result)
        ax2.plot(t, np.degrees(result["processor.rope_angle_filtered"]), color="tab:green", lw=1.0, label="load pin, FIR")
        ax2.plot(t, np.degrees(result["plant.rope_angle"]), "k--", lw=1.0, label="plant (truth)")
        ax2.set_ylabel("included rope angle [deg]")
        ax2.set_xlabel("time [s]")
        ax2.legend(loc="upper right", fontsize=8)
        fig.suptitle(f"{result.scenario.name}: rope tension and angle from the load-pin chain (cf. report Figure 2.10)")
        fig.tight_layout()
        paths.append(out_dir / "rope_tension.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def print_table(s: dict) -> None:
    print(f"{s['scenario']}: {len(s['passes'])} passes, real-time factor {s['real_time_factor']:.1f}")
    print(f"{'pass':>4} {'payload':>9} {'swing stop':>10} {'brake':>5} {'hoist I':>8} | "
          f"{'Tp true':>8} {'Tp load pin':>11} {'error':>7}")
    for r in s["passes"]:
        lp = r.get("rope_tension_loadpin_N")
        print(f"{r['pass']:>4} {r['payload_true'] / 1e3:7.1f} t {r['swing_stop_error_deg']:+8.2f} d "
              f"{'set' if r['hoist_brake_in_swing'] else '-':>5} {r['hoist_current_in_swing_A']:6.0f} A | "
              f"{r['rope_tension_true_N'] / 1e6:6.3f}MN " + (f"{lp / 1e6:9.3f}MN {r['rope_tension_error_percent']:+6.2f}%"
                                                          if lp is not None else ""))
    truck = s["truck"]
    print(f"truck: {truck['payload_true'] / 1e3:.1f} t loaded (truth) against a target of {truck['target'] / 1e3:.0f} t")


def run(path: Path, out_dir: Path | None = None, overrides: dict | None = None, progress: bool | None = None) -> dict:
    sc = scenario_mod.load(path, overrides)
    out_dir = Path(out_dir) if out_dir else Path("out") / sc.name
    out_dir.mkdir(parents=True, exist_ok=True)
    result = master.run(sc, progress=progress)
    s = summary(result)
    write_csv(result, out_dir / "results.csv")
    (out_dir / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    plots = plot(result, out_dir)
    print_table(s)
    print(f"wrote {out_dir / 'results.csv'}, {out_dir / 'summary.json'}, " + ", ".join(str(p) for p in plots))
    return s
