"""``shovelsim report DIR [--baseline OLD_DIR]``: the accuracy report of a campaign's runs.

The report (``report.html``, ``report.md``, ``report.json``, ``accuracy.png``, ``coverage.png``) leads
with the verdict: each threshold with its figure, its limit, whether it holds and, when it does not,
the varied condition that breaks it. Then the reported payload per plant, the plots (per-pass error
against each varied condition; the 2-sigma coverage per condition), then the drill-down tables per
method.

Per method (each PayloadEstimator instance, and ``reported``, the scenario's reported payload), per
plant when the campaign varies it, and per condition (all passes, brake set in the swing or not):

- ``pass_mean``, ``pass_std``, ``pass_p95``, ``pass_max``: the per-pass error in % of truth (signed mean,
  std; p95 and max of its magnitude), over the **trusted** estimates only: a flagged estimate (the
  estimator said it could not trust its input) or a missed one (the estimator did not see the swing)
  is counted in ``flagged_share``, never averaged in;
- ``coverage``: the share of trusted estimates with |error| <= 2 sigma [%] (90-98 % for an honest sigma);
- ``efficiency``: the trusted estimates' RMS error over their passes' RMS Cramér-Rao bound (shovelsim.studies.crlb:
  the information limit of the estimator's own model with the sensors' stated noise); 1 is the limit, and the
  systematic errors the bound leaves out (tare, model error, frictions) keep it above;
- ``truck_p95``: p95 of |truck total / truth - 1| [%] over the trucks whose passes are all trusted (a
  run of several passes is a truck; single-pass runs make trucks of ``passes_per_truck`` consecutive
  runs); trucks with an untrusted pass are counted (``incomplete_trucks``), not summed. The 10/10/20
  policy shares assume the operator loads each truck to target as the estimator reports it.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

from shovelsim import files
from shovelsim.errors import ShovelsimError

STATISTICS = ("pass_mean", "pass_std", "pass_p95", "pass_max", "truck_p95", "coverage", "flagged_share",
              "misleading", "hazardous", "availability", "efficiency")
HAZARD = 5.0  # [%] an unflagged error beyond this share of the truth is hazardous (the 10/10/20 policy's scale)
MIN_BIN = 20  # passes a condition's bin needs before a verdict is drawn from it
CONDITIONS = {"all": lambda r: True, "brake": lambda r: r["brake"], "nobrake": lambda r: not r["brake"]}
REPORTED = "reported"
BASELINE_STATISTICS = ("pass_mean", "pass_p95", "coverage")
BASELINE_Z = 3.0         # a change beyond 3 combined standard errors is significant
BASELINE_RESAMPLES = 400


class ReportError(ShovelsimError, ValueError):
    """A campaign folder that cannot be reported: one line naming it."""


def load_runs(out_dir: Path) -> tuple[list[dict], list[str]]:
    """The results of the runs campaign.json lists (older runs in the folder are ignored) and the
    first line of each failed run's error."""
    from shovelsim.studies.campaign import read_result

    out_dir = Path(out_dir)
    info = campaign_info(out_dir)
    results, errors = [], []
    for spec in info["runs"]:
        run_dir = out_dir / "runs" / spec["id"]
        result = read_result(run_dir)
        if result is not None:
            results.append(result)
        elif (run_dir / "error.txt").exists():
            errors.append(f"{spec['id']}: {(run_dir / 'error.txt').read_text().splitlines()[0]}")
        else:
            errors.append(f"{spec['id']}: not run (interrupted: run the campaign again to finish it)")
    return results, errors


def campaign_info(folder: Path) -> dict:
    """A campaign folder's campaign.json, checked: its name, file and runs (each with an id)."""
    path = Path(folder) / "campaign.json"
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ReportError(f"{folder}: not a campaign folder (no readable campaign.json)") from err
    ok = (isinstance(info, dict) and isinstance(info.get("name"), str) and isinstance(info.get("file"), str)
          and isinstance(info.get("runs"), list)
          and all(isinstance(r, dict) and isinstance(r.get("id"), str) for r in info["runs"]))
    if not ok:
        raise ReportError(f"{path}: not a campaign's index (it needs a name, a file and runs, each with an id)")
    return info


def settle_time(history: dict, band: float = 0.01) -> float | None:
    """Time into the swing after which the estimate stays within band of its final value [s]."""
    t, p = np.array(history["time"]), np.array(history["payload"])
    if p.size == 0 or p[-1] <= 0:
        return None
    outside = np.flatnonzero(np.abs(p / p[-1] - 1) > band)
    if outside.size == 0:
        return float(t[0])
    return float(t[outside[-1] + 1]) if outside[-1] + 1 < t.size else None


def rows_of(results: list[dict]) -> list[dict]:
    """One row per run, pass and method (each estimator, and "reported"), with the run's conditions."""
    rows = []
    for res in results:
        spec = res["spec"]
        for k, (row, pass_spec) in enumerate(zip(res["passes"], spec["passes"])):
            conditions = {"payload_kg": pass_spec["payload_kg"], "swing_deg": pass_spec["swing_deg"],
                          "dig_resistance_N": pass_spec["dig_resistance_N"],
                          "mount_error_deg": spec["mount_error_deg"], "noise_rms": spec.get("noise_rms"),
                          "lead_in_swings": spec.get("lead_in_swings", 0),
                          "plant": res.get("plant", "?"),
                          **{k: res.get("parameters_applied", spec.get("parameters", {})).get(k)
                             for k in spec.get("parameters", {})}}
            estimates = dict(row["estimates"])
            if "reported" in row:
                estimates[REPORTED] = row["reported"]
            for method, est in estimates.items():
                missed = est.get("payload_estimate") is None  # the estimator did not see this swing
                history = row.get("history", {}).get(est.get("from", method))
                rows.append({"run": spec["id"], "pass": k, "method": method, "plant": res.get("plant", "?"),
                             "truth": row["payload_true"], "estimate": est.get("payload_estimate"),
                             "sigma": est.get("payload_sigma"), "error": est.get("error_percent"),
                             "pl": est.get("protection_level"), "from": est.get("from", method),
                             "flag_reasons": est.get("flag_reasons", []),
                             "flagged": missed or est["flagged"], "missed": missed, "brake": pass_spec["brake_in_swing"],
                             # weighed again at the first tare (a cold start): its verdict at the latch
                             "revised": "latched" in est,
                             "flagged_at_latch": missed or est.get("latched", est)["flagged"],
                             "conditions": conditions, "mount_error_deg": spec["mount_error_deg"],
                             "noise_rms": spec.get("noise_rms"),
                             "settle_s": settle_time(history) if history and not missed else None,
                             "rope_error": row.get("rope_tension_error_percent"),
                             "crlb": row.get("pass_crlb_sigma"),
                             "swing_s": row["swing_end_s"] - row["swing_start_s"],
                             "truck": spec["id"] if len(res["passes"]) > 1 else None})
    return rows


def _trucks(sel: list[dict], passes_per_truck: int) -> list[list[dict]]:
    if sel and sel[0]["truck"] is not None:  # whole-truck runs
        by_run = {}
        for r in sel:
            by_run.setdefault(r["truck"], []).append(r)
        return list(by_run.values())
    ordered = sorted(sel, key=lambda r: r["run"])
    return [ordered[i:i + passes_per_truck] for i in range(0, len(ordered) - passes_per_truck + 1, passes_per_truck)]


def _pass_statistics(sel: list[dict]) -> dict:
    trusted = [r for r in sel if not r["flagged"]]
    stats = {"n": len(sel), "flagged": len(sel) - len(trusted), "flagged_share": 100.0 * (len(sel) - len(trusted)) / len(sel),
             "missed": sum(1 for r in sel if r.get("missed")), "availability": 100.0 * len(trusted) / len(sel),
             "revised": sum(1 for r in sel if r.get("revised")),
             "availability_at_latch": 100.0 * sum(1 for r in sel if not r.get("flagged_at_latch", r["flagged"])) / len(sel),
             # integrity: trusted passes beyond their protection level (misleading) or beyond HAZARD % (hazardous)
             "hazardous": sum(1 for r in trusted if r["error"] is not None and abs(r["error"]) > HAZARD)}
    with_level = [r for r in trusted if r.get("pl") is not None]
    if with_level:
        stats["misleading"] = sum(1 for r in with_level if abs(r["estimate"] - r["truth"]) > r["pl"])
    if trusted:
        err = np.array([r["error"] for r in trusted])
        stats.update({"pass_mean": float(err.mean()), "pass_std": float(err.std()),
                      "pass_p95": float(np.percentile(np.abs(err), 95)), "pass_max": float(np.abs(err).max())})
        with_sigma = [r for r in trusted if r["sigma"]]
        if with_sigma:
            stats["coverage"] = 100.0 * float(np.mean([abs(r["estimate"] - r["truth"]) <= 2.0 * r["sigma"]
                                                       for r in with_sigma]))
        bounded = [r for r in trusted if r.get("crlb")]
        if bounded:  # how far the trusted errors are from the information limit: RMS error / RMS bound
            stats["efficiency"] = float(np.sqrt(np.mean([(r["estimate"] - r["truth"]) ** 2 for r in bounded])
                                                / np.mean([r["crlb"] ** 2 for r in bounded])))
            stats["crlb_rms_percent"] = float(np.sqrt(np.mean([(100 * r["crlb"] / r["truth"]) ** 2 for r in bounded])))
        settles = [r["settle_s"] for r in trusted if r["settle_s"] is not None]
        stats["settle_p95_s"] = float(np.percentile(settles, 95)) if settles else None
    return stats


def _truck_statistics(sel: list[dict], passes_per_truck: int) -> dict:
    trucks = _trucks(sel, passes_per_truck)
    complete = [t for t in trucks if not any(r["flagged"] for r in t)]
    out = {"trucks": len(trucks), "incomplete_trucks": len(trucks) - len(complete)}
    if complete:
        error = np.array([(sum(r["estimate"] for r in t) / sum(r["truth"] for r in t) - 1) * 100 for t in complete])
        ratio = np.array([sum(r["truth"] for r in t) / sum(r["estimate"] for r in t) for t in complete])
        out.update({"truck_p95": float(np.percentile(np.abs(error), 95)),
                    "trucks_above_110_percent": float(np.mean(ratio > 1.10)),
                    "trucks_above_120_percent": int(np.sum(ratio > 1.20)),
                    "truck_mean_against_target_percent": float((ratio.mean() - 1) * 100)})
    return out


def _groups(rows: list[dict]) -> list[tuple[str, str | None]]:
    methods = sorted({r["method"] for r in rows}, key=lambda m: (m != REPORTED, m))
    groups = [(m, None) for m in methods]
    plants = sorted({r["plant"] for r in rows})
    groups += [(m, plant) for m in methods for plant in plants]  # one plant too: its thresholds name it
    return groups


def statistics(rows: list[dict], passes_per_truck: int) -> dict:
    """Keyed "method.condition" over all plants and "method@plant.condition" per plant."""
    out = {}
    for method, plant in _groups(rows):
        label = method if plant is None else f"{method}@{plant}"
        for condition, keep in CONDITIONS.items():
            sel = [r for r in rows if r["method"] == method and keep(r) and (plant is None or r["plant"] == plant)]
            if not sel:
                continue
            stats = _pass_statistics(sel)
            if condition == "all":
                stats.update(_truck_statistics(sel, passes_per_truck))
            out[f"{label}.{condition}"] = stats
    return out


def _split_key(key: str) -> tuple[str, str, str]:
    parts = key.split(".")
    return (parts[0], "all", parts[1]) if len(parts) == 2 else (parts[0], parts[1], parts[2])


def _holds(value: float | None, limit) -> bool | None:
    if value is None:
        return None
    if isinstance(limit, tuple):
        return limit[0] <= value <= limit[1]
    return abs(value) <= limit


def _limit_text(limit) -> str:
    return f"{limit[0]:g}..{limit[1]:g}" if isinstance(limit, tuple) else f"<= {limit:g}"


def varied_keys(rows: list[dict]) -> list[str]:
    """The conditions that take more than one value in the rows (plant excluded: it has its own groups)."""
    keys = []
    for key in rows[0]["conditions"] if rows else []:
        values = {r["conditions"].get(key) for r in rows}
        if key != "plant" and len(values - {None}) > 1:
            keys.append(key)
    return keys


def bins(rows: list[dict], key: str) -> list[tuple[str, callable]]:
    """Up to 4 bins of a varied condition: each value of a short list, quartiles of a range."""
    values = sorted({r["conditions"][key] for r in rows if r["conditions"].get(key) is not None})
    if len(values) <= 6:
        return [(f"{key} = {v:g}" if isinstance(v, float) else f"{key} = {v}", lambda r, v=v: r["conditions"][key] == v)
                for v in values]
    edges = np.quantile(values, [0.0, 0.25, 0.5, 0.75, 1.0])
    number = lambda x: f"{x:.0f}" if abs(x) >= 1000 else f"{x:.3g}"
    out = []
    for i in range(4):
        lo, hi = edges[i], edges[i + 1]
        out.append((f"{key} in {number(lo)}..{number(hi)}",
                    lambda r, lo=lo, hi=hi, last=(i == 3): r["conditions"].get(key) is not None and
                    (lo <= r["conditions"][key] < hi or (last and r["conditions"][key] == hi))))
    return out


def explain(rows: list[dict], key: str, limit, passes_per_truck: int) -> str:
    """Which varied condition breaks a threshold: the bins of each condition where it misses, where it
    holds; the condition whose bins differ most comes first."""
    method, condition, statistic = _split_key(key)
    found = []
    for name in varied_keys(rows):
        figures = []
        for label, keep in bins(rows, name):
            subset = [r for r in rows if keep(r)]
            figure = statistics(subset, passes_per_truck).get(f"{method}.{condition}", {})
            value = figure.get(statistic)
            if value is not None and figure.get("n", 0) >= MIN_BIN:  # no verdict from a bin of a few passes
                figures.append((label, value, _holds(value, limit)))
        missing = [f for f in figures if f[2] is False]
        holding = [f for f in figures if f[2]]
        if missing and holding:
            spread = max(abs(f[1]) for f in missing) - min(abs(f[1]) for f in holding)
            found.append((spread, f"breaks at {', '.join(f'{l} ({v:.2f})' for l, v, _ in missing)}; holds at "
                                  f"{', '.join(f'{l} ({v:.2f})' for l, v, _ in holding)}"))
    if not found:
        return f"misses under every varied condition alone (bins of {MIN_BIN} passes or more)"
    found.sort(key=lambda f: -f[0])
    return " | ".join(text for _, text in found[:2])


def verdict(rows: list[dict], stats: dict, thresholds: dict, passes_per_truck: int) -> list[dict]:
    """Each threshold: its figure, limit, whether it holds and (given the rows) the condition that breaks it."""
    out = []
    for key, limit in thresholds.items():
        method, condition, statistic = _split_key(key)
        value = stats.get(f"{method}.{condition}", {}).get(statistic)
        holds = _holds(value, limit)
        entry = {"threshold": key, "value": value, "limit": list(limit) if isinstance(limit, tuple) else limit,
                 "holds": holds}
        if value is None:
            entry["why"] = f"no data: no {method} estimates under condition {condition}"
        elif not holds and rows:
            entry["why"] = explain(rows, key, limit, passes_per_truck)
        out.append(entry)
    return out


def breached_lines(verdicts: list[dict]) -> list[str]:
    """The breached thresholds, one line each, with the condition that breaks them when known."""
    lines = []
    for v in verdicts:
        if v["holds"]:
            continue
        if v["value"] is None:
            lines.append(f"{v['threshold']}: {v['why']}")
            continue
        limit = tuple(v["limit"]) if isinstance(v["limit"], list) else v["limit"]
        why = f" - {v['why']}" if v.get("why") else ""
        lines.append(f"{v['threshold']} = {v['value']:.3f} misses {_limit_text(limit)}{why}")
    return lines


def check_thresholds(stats: dict, thresholds: dict) -> list[str]:
    """The breached thresholds, one line each (without the explanation, which needs the rows)."""
    return breached_lines(verdict([], stats, thresholds, 0))


def wilson(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval [%] of a share of successes out of n (95 % for z = 1.96)."""
    if n == 0:
        return 0.0, 100.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half)


def worst_passes(rows: list[dict], method: str, count: int = 10) -> list[dict]:
    """The passes of ``method`` with the largest |error| over their protection level (flagged ones too)."""
    scored = [r for r in rows if r["method"] == method and r.get("pl") and r["estimate"] is not None]
    return sorted(scored, key=lambda r: -abs(r["estimate"] - r["truth"]) / r["pl"])[:count]


def coverage_by_condition(rows: list[dict], method: str) -> list[tuple[str, float, int]]:
    out = []
    for name in varied_keys(rows):
        for label, keep in bins(rows, name):
            sel = [r for r in rows if r["method"] == method and keep(r)]
            stats = _pass_statistics(sel) if sel else {}
            if "coverage" in stats:
                out.append((label, stats["coverage"], stats["n"]))
    return out


# ---- baseline ---------------------------------------------------------------------------------

def _bootstrap_se(values: np.ndarray, statistic, rng) -> float:
    if values.size < 2:
        return math.inf
    draws = [statistic(values[rng.integers(0, values.size, values.size)]) for _ in range(BASELINE_RESAMPLES)]
    return float(np.std(draws))


def compare(rows: list[dict], baseline_rows: list[dict]) -> list[dict]:
    """Each statistic's change against the baseline, significant when |change| exceeds BASELINE_Z
    combined bootstrap standard errors (the runs of each campaign resampled with replacement)."""
    rng = np.random.default_rng(0)
    functions = {"pass_mean": np.mean, "pass_p95": lambda e: np.percentile(np.abs(e), 95),
                 "coverage": lambda c: 100.0 * np.mean(c)}
    out = []
    for method, plant in _groups(rows):
        label = method if plant is None else f"{method}@{plant}"

        def values(src, statistic):
            sel = [r for r in src if r["method"] == method and not r["flagged"] and (plant is None or r["plant"] == plant)]
            if statistic == "coverage":
                return np.array([abs(r["estimate"] - r["truth"]) <= 2 * r["sigma"] for r in sel if r["sigma"]], float)
            return np.array([r["error"] for r in sel])
        for statistic in BASELINE_STATISTICS:
            new, old = values(rows, statistic), values(baseline_rows, statistic)
            if new.size < 2 or old.size < 2:
                continue
            f = functions[statistic]
            change = float(f(new) - f(old))
            se = math.hypot(_bootstrap_se(new, f, rng), _bootstrap_se(old, f, rng))
            out.append({"statistic": f"{label}.{statistic}", "baseline": float(f(old)), "now": float(f(new)),
                        "change": change, "z": change / se if se > 0 else (0.0 if change == 0 else math.inf),
                        "significant": bool(se == 0 and change != 0 or se > 0 and abs(change) > BASELINE_Z * se)})
    return out


# ---- output -----------------------------------------------------------------------------------

def _fmt(v, f="{:.2f}") -> str:
    return "" if v is None else f.format(v)


def _method_table(stats: dict, method: str) -> list[list[str]]:
    head = ["plant.condition", "passes", "flagged (missed)", "mean %", "std %", "p95 |err| %", "max |err| %", "2-sigma coverage %",
            "settle p95 s", "trucks", "incomplete", "truck p95 %", ">110 %", ">120 %"]
    body = []
    for key, s in stats.items():
        label, condition = key.rsplit(".", 1)
        if label.split("@")[0] != method:
            continue
        where = (label.split("@")[1] if "@" in label else "all plants") + "." + condition
        body.append([where, str(s["n"]), f"{s['flagged']} ({s['missed']})", _fmt(s.get("pass_mean")), _fmt(s.get("pass_std")),
                     _fmt(s.get("pass_p95")), _fmt(s.get("pass_max")), _fmt(s.get("coverage"), "{:.0f}"),
                     _fmt(s.get("settle_p95_s")), _fmt(s.get("trucks"), "{}"), _fmt(s.get("incomplete_trucks"), "{}"),
                     _fmt(s.get("truck_p95")), _fmt(s.get("trucks_above_110_percent"), "{:.0%}"),
                     _fmt(s.get("trucks_above_120_percent"), "{}")])
    return [head] + body


def _reported_table(stats: dict) -> list[list[str]]:
    head = ["plant", "passes", "flagged (missed)", "p95 |err| %", "max |err| %", "mean %", "2-sigma coverage %", "truck p95 %",
            "incomplete trucks", "misleading", "hazardous", "availability % (at the latch)", "weighed again",
            "CRLB rms %", "efficiency"]
    body = []
    for key, s in stats.items():
        label, condition = key.rsplit(".", 1)
        if label.split("@")[0] != REPORTED or condition != "all":
            continue
        body.append([label.split("@")[1] if "@" in label else "all plants", str(s["n"]), f"{s['flagged']} ({s['missed']})",
                     _fmt(s.get("pass_p95")), _fmt(s.get("pass_max")), _fmt(s.get("pass_mean")),
                     _fmt(s.get("coverage"), "{:.0f}"), _fmt(s.get("truck_p95")), _fmt(s.get("incomplete_trucks"), "{}"),
                     _fmt(s.get("misleading"), "{}"), _fmt(s.get("hazardous"), "{}"),
                     f"{_fmt(s.get('availability'), '{:.1f}')} ({_fmt(s.get('availability_at_latch'), '{:.1f}')})",
                     _fmt(s.get("revised"), "{}"), _fmt(s.get("crlb_rms_percent"), "{:.2f}"), _fmt(s.get("efficiency"), "{:.2f}")])
    return [head] + body


def _worst_table(rows: list[dict], method: str) -> list[list[str]]:
    """The ten passes with the largest |error| over their protection level, with their conditions."""
    table = [["run", "pass", "plant", "truth t", "error t", "PL t", "|error|/PL", "trusted", "from", "flags",
              "conditions"]]
    for r in worst_passes(rows, method):
        error = r["estimate"] - r["truth"]
        shown = {k: v for k, v in r["conditions"].items() if k not in ("plant",) and v is not None}
        text = ", ".join(f"{k} {v / 1e3:.1f} t" if k == "payload_kg" else f"{k} {v / 1e3:.0f} kN" if k.endswith("_N")
                         else f"{k} {v:.3g}" for k, v in shown.items())
        table.append([r["run"], str(r["pass"] + 1), r["plant"], f"{r['truth'] / 1e3:.1f}", f"{error / 1e3:+.2f}",
                      f"{r['pl'] / 1e3:.2f}", f"{abs(error) / r['pl']:.2f}", "no" if r["flagged"] else "yes",
                      r.get("from", method), "; ".join(r.get("flag_reasons", [])) or "-", text])
    return table


def _verdict_table(verdicts: list[dict]) -> list[list[str]]:
    body = [["threshold", "figure", "limit", "verdict", "what breaks it"]]
    for v in verdicts:
        limit = tuple(v["limit"]) if isinstance(v["limit"], list) else v["limit"]
        body.append([v["threshold"], _fmt(v["value"], "{:.3f}"), _limit_text(limit),
                     "holds" if v["holds"] else "BREACHED", v.get("why", "")])
    return body


def _plots(rows: list[dict], out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["payload_kg"] + [k for k in varied_keys(rows) if k != "payload_kg"]
    methods = [m for m in (REPORTED, "method_ii", "motor_current") if any(r["method"] == m for r in rows)]
    ncols = min(3, len(keys))
    nrows = math.ceil(len(keys) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5 * ncols, 3.6 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        for method in methods:
            sel = [r for r in rows if r["method"] == method and not r["flagged"] and r["conditions"].get(key) is not None]
            x = [r["conditions"][key] / (1e3 if key == "payload_kg" else 1) for r in sel]
            ax.scatter(x, [float(np.clip(r["error"], -5, 5)) for r in sel], s=10, label=method,
                       marker="x" if method == "motor_current" else "o", alpha=0.7)
        ax.axhline(0, color="k", lw=0.8)
        for y in (-1, 1):
            ax.axhline(y, color="r", lw=0.6, ls="--")
        ax.set_ylim(-5, 5)
        ax.set_xlabel("payload [t]" if key == "payload_kg" else key)
        ax.set_ylabel("per-pass error [%] (clipped at +-5)")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Per-pass error of the trusted estimates against each varied condition")
    fig.tight_layout()
    paths = [out_dir / "accuracy.png"]
    _savefig(fig, paths[0])
    plt.close(fig)
    bound = _bound_plot(plt, rows, out_dir / "crlb.png")
    if bound:
        paths.append(bound)
    stanford = _stanford(plt, rows, out_dir / "stanford.png")
    if stanford:
        paths.append(stanford)
    coverage = coverage_by_condition(rows, REPORTED if any(r["method"] == REPORTED for r in rows) else "method_ii")
    if coverage:
        fig, ax = plt.subplots(figsize=(10, 0.3 * len(coverage) + 1.5))
        ax.barh([c[0] for c in coverage], [c[1] for c in coverage], color="#4c72b0")
        ax.axvspan(90, 98, color="g", alpha=0.15, label="target 90-98 %")
        ax.set_xlim(0, 100)
        ax.set_xlabel("share of passes with |error| <= 2 sigma [%]")
        ax.invert_yaxis()
        ax.legend(fontsize=8, loc="lower left")
        ax.set_title("2-sigma coverage of the reported payload per condition")
        fig.tight_layout()
        paths.append(out_dir / "coverage.png")
        _savefig(fig, paths[-1])
        plt.close(fig)
    return paths


def _bound_plot(plt, rows: list[dict], path: Path) -> Path | None:
    """The reported payload's trusted |error| and each pass's Cramér-Rao bound [% of the truth] against the loaded
    swing's duration and the payload; None without bounds."""
    sel = [r for r in rows if r["method"] == REPORTED and not r["flagged"] and r.get("crlb") and r["truth"]]
    if not sel:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, (key, label) in zip(axes, ((lambda r: r["swing_s"], "loaded swing [s]"),
                                       (lambda r: r["truth"] / 1e3, "payload [t]"))):
        ax.scatter([key(r) for r in sel], [abs(r["error"]) for r in sel], s=10, label="|error|, trusted reported")
        ax.scatter([key(r) for r in sel], [100 * r["crlb"] / r["truth"] for r in sel], s=10, marker="_", color="k",
                   label="Cramer-Rao bound (1 sigma)")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("% of the truth")
    axes[0].legend(fontsize=8)
    efficiency = _pass_statistics(sel).get("efficiency")
    fig.suptitle(f"The reported payload against its information limit: RMS error / RMS bound {efficiency:.2f}")
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


def _stanford(plt, rows: list[dict], path: Path) -> Path | None:
    """A Stanford diagram of the reported payload: |error| against the protection level per pass, the region
    where the error exceeds it (misleading when the pass is trusted) shaded; flagged passes hollow."""
    method = REPORTED if any(r["method"] == REPORTED for r in rows) else "method_ii"
    sel = [r for r in rows if r["method"] == method and r.get("pl") and r["estimate"] is not None]
    if not sel:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    top = max(max(r["pl"] for r in sel), max(abs(r["estimate"] - r["truth"]) for r in sel)) / 1e3 * 1.1
    ax.fill_between([0, top], [0, top], [top, top], color="#d62728", alpha=0.12, label="|error| > PL: misleading if trusted")
    ax.plot([0, top], [0, top], color="k", lw=0.8)
    for flagged, style in ((False, dict(color="#1f77b4", s=14, label="trusted")),
                           (True, dict(facecolors="none", edgecolors="#7f7f7f", s=18, label="flagged"))):
        part = [r for r in sel if r["flagged"] == flagged]
        if part:
            ax.scatter([r["pl"] / 1e3 for r in part], [abs(r["estimate"] - r["truth"]) / 1e3 for r in part], **style)
    misleading = sum(1 for r in sel if not r["flagged"] and abs(r["estimate"] - r["truth"]) > r["pl"])
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_xlabel("protection level [t]")
    ax.set_ylabel("|error| [t]")
    ax.set_title(f"Stanford diagram, {method}: {len(sel)} passes, {misleading} misleading")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


def _savefig(fig, path: Path) -> None:
    with files.replacing(path) as temporary:
        fig.savefig(temporary, dpi=90, format="png")


def _md_table(table: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])] + \
           ["| " + " | ".join(row) + " |" for row in table[1:]] + [""]


def _html_table(table: list[list[str]], cls: str = "") -> str:
    rows = "".join("<tr>" + "".join(f"<td class={'bad' if c == 'BREACHED' else 'good' if c == 'holds' else ''}>"
                                    f"{html.escape(c)}</td>" for c in row) + "</tr>" for row in table[1:])
    return (f"<table class='{cls}'><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in table[0]) + "</tr>"
            + rows + "</table>")


def write(out_dir: Path, campaign_name: str, thresholds: dict, passes_per_truck: int,
          baseline: Path | None = None) -> tuple[dict, list[str]]:
    """Write the report; returns its summary and the breached thresholds, one line each (with why)."""
    out_dir = Path(out_dir)
    results, errors = load_runs(out_dir)
    rows = rows_of(results)
    stats = statistics(rows, passes_per_truck)
    verdicts = verdict(rows, stats, thresholds, passes_per_truck)
    breached = breached_lines(verdicts)
    changes = None
    if baseline is not None:
        baseline_results, _ = load_runs(baseline)
        if not baseline_results:
            raise ReportError(f"--baseline {baseline}: no finished run to compare against")
        changes = compare(rows, rows_of(baseline_results))
        if not changes:
            raise ReportError(f"--baseline {baseline}: no statistic both campaigns have (each needs 2 trusted passes "
                              "of a method and plant)")
    plots = _plots(rows, out_dir) if rows else []
    methods = sorted({r["method"] for r in rows}, key=lambda m: (m != REPORTED, m))
    offsets = [(r["spec"]["mount_error_deg"], r["mount_offset_deg"], r["mount_offset_sigma_deg"]) for r in results
               if "mount_offset_deg" in r]
    summary = {"campaign": campaign_name, "runs": len(results), "failed_runs": errors, "verdict": verdicts,
               "breached": breached, "statistics": stats,
               "thresholds": {k: list(v) if isinstance(v, tuple) else v for k, v in thresholds.items()},
               "self_calibration": {"runs": len(offsets),
                                    "error_p95_deg": float(np.percentile([abs(o - m) for m, o, _ in offsets], 95)) if offsets else None,
                                    "within_2_sigma_percent": 100.0 * float(np.mean([abs(o - m) <= 2 * s for m, o, s in offsets])) if offsets else None},
               "baseline": {"dir": str(baseline), "changes": changes} if changes is not None else None}
    files.write_text(out_dir / "report.json", json.dumps(summary, indent=2) + "\n")

    verdict_line = (f"{len(verdicts) - len(breached)} of {len(verdicts)} thresholds hold"
                    + (f"; breached: {', '.join(v['threshold'] for v in verdicts if not v['holds'])}" if breached else "."))
    sections = [("Verdict", _verdict_table(verdicts)), ("Reported payload per plant", _reported_table(stats))]
    if any(r.get("pl") for r in rows):
        worst = REPORTED if REPORTED in {r["method"] for r in rows} else "method_ii"
        sections.append((f"Worst passes of {worst}: the largest |error| over the protection level",
                         _worst_table(rows, worst)))
    if changes is not None:
        sections.append((f"Against the baseline {baseline}", [["statistic", "baseline", "now", "change", "z", "significant"]]
                         + [[c["statistic"], f"{c['baseline']:.3f}", f"{c['now']:.3f}", f"{c['change']:+.3f}",
                             f"{c['z']:+.1f}", "yes" if c["significant"] else ""] for c in changes]))
    covered = REPORTED if REPORTED in methods else "method_ii"
    coverage = [["condition", "passes", "2-sigma coverage %", "95 % interval (Wilson)"]] + [
        [label, str(n), f"{c:.0f}", "{:.0f}..{:.0f}".format(*wilson(c * n / 100.0, n))
         + ("" if n >= MIN_BIN else f" (under {MIN_BIN} passes: no verdict)")]
        for label, c, n in coverage_by_condition(rows, covered)]
    details = [(f"2-sigma coverage of {covered} per condition", coverage)]
    details += [(f"Method {m}", _method_table(stats, m)) for m in methods]
    cal = summary["self_calibration"]
    cal_text = (f"Pin-mounting self-calibration at the end of each run: |offset error| p95 {cal['error_p95_deg']:.3f} deg, "
                f"{cal['within_2_sigma_percent']:.0f} % within 2 sigma ({cal['runs']} runs)." if cal["runs"] else "")

    header = (campaign_name, verdict_line, breached, len(results), errors, cal_text)
    _write_markdown(out_dir / "report.md", header, sections, details, plots)
    _write_html(out_dir / "report.html", header, sections, details, plots)
    return summary, breached


def _write_markdown(path: Path, header, sections, details, plots) -> None:
    campaign_name, verdict_line, breached, n_runs, errors, cal_text = header
    md = [f"# Campaign {campaign_name}", "", f"**{verdict_line}**", "", f"{n_runs} runs, {len(errors)} failed. "
          "Error statistics are over trusted estimates only; flagged ones are counted.", ""]
    for title, table in sections:
        md += [f"## {title}", ""] + _md_table(table)
    md += [f"![{p.stem}]({p.name})" for p in plots] + ["", cal_text, ""]
    for title, table in details:
        md += [f"## {title}", ""] + _md_table(table)
    if errors:
        md += ["## Failed runs", ""] + [f"- {e}" for e in errors] + [""]
    files.write_text(path, "\n".join(md))



def _write_html(path: Path, header, sections, details, plots) -> None:
    campaign_name, verdict_line, breached, n_runs, errors, cal_text = header
    body = [f"<h1>Campaign {html.escape(campaign_name)}</h1>",
            f"<p id=verdict class={'bad' if breached else 'good'}><b>{html.escape(verdict_line)}</b></p>"]
    for title, table in sections:
        body.append(f"<h2>{html.escape(title)}</h2>" + _html_table(table, "verdict" if title == "Verdict" else ""))
    body += [f'<p><img src="{p.name}" alt="{p.stem}"></p>' for p in plots]
    body.append(f"<p>{html.escape(cal_text)}</p><p>{n_runs} runs, {len(errors)} failed. Error statistics are "
                "over trusted estimates only; flagged ones are counted, never averaged in.</p>")
    for title, table in details:
        body.append(f"<details><summary>{html.escape(title)}</summary>{_html_table(table)}</details>")
    if errors:
        body.append("<h2>Failed runs</h2><ul>" + "".join(f"<li>{html.escape(e)}</li>" for e in errors) + "</ul>")
    files.write_text(path,
        "<!doctype html><html><head><meta charset=utf-8><title>Campaign report</title><style>"
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:1em}td,th{border:1px solid #ccc;"
        "padding:3px 8px;text-align:right;white-space:nowrap}table.verdict td:last-child{text-align:left;white-space:normal}"
        "img{max-width:100%}.bad{color:#b00}.good{color:#070}"
        "summary{font-size:1.2em;margin:0.5em 0;cursor:pointer}</style></head><body>"
        + "".join(body) + "</body></html>\n")
