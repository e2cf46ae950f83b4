"""``shovelsim report DIR``: the accuracy report of a campaign's runs (Markdown, HTML, JSON, plots).

Per method (and per method and plant, when the campaign varies the plant) and condition (all, brake
set in the swing or not, each pin mounting error and each noise level the campaign samples): the per-pass error in % of truth
(mean, std, p95 and max of its magnitude); per-truck figures over consecutive runs; the time into the
swing at which each estimate settles within 1 % of its final value; the load-pin rope-force error
against the pin mounting error. The 10/10/20 policy figures assume the operator loads each truck to
the target as the estimator reports it, so a truck's true load against target is sum(truth)/sum(estimate).

Thresholds (from the campaign file) are checked here; the breached ones are returned, named.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

STATISTICS = ("pass_mean", "pass_std", "pass_p95", "pass_max", "truck_p95")
CONDITIONS = {"all": lambda r: True, "brake": lambda r: r["brake"], "nobrake": lambda r: not r["brake"]}


def load_runs(out_dir: Path) -> tuple[list[dict], list[str]]:
    results, errors = [], []
    for run_dir in sorted((Path(out_dir) / "runs").iterdir()):
        if (run_dir / "result.json").exists():
            results.append(json.loads((run_dir / "result.json").read_text()))
        elif (run_dir / "error.txt").exists():
            errors.append(f"{run_dir.name}: {(run_dir / 'error.txt').read_text().splitlines()[0]}")
    return results, errors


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
    rows = []
    for res in results:
        for method, est in res["pass"]["estimates"].items():
            if est.get("payload_estimate") is None:
                continue
            rows.append({"run": res["spec"]["id"], "method": method, "plant": res.get("plant", "?"),
                         "truth": res["pass"]["payload_true"], "estimate": est["payload_estimate"],
                         "error": est["error_percent"], "flagged": est["flagged"],
                         "brake": res["spec"]["brake_in_swing"], "mount_error_deg": res["spec"]["mount_error_deg"],
                         "noise_rms": res["spec"].get("noise_rms"),
                         "settle_s": settle_time(res["history"][method]) if method in res["history"] else None,
                         "rope_error": res["pass"].get("rope_tension_error_percent")})
    return rows


def statistics(rows: list[dict], passes_per_truck: int) -> dict:
    """Keyed "method.condition" over all plants and "method@plant.condition" per plant."""
    out = {}
    groups = [(m, None) for m in sorted({r["method"] for r in rows})]
    plants = sorted({r["plant"] for r in rows})
    if len(plants) > 1:
        groups += [(m, plant) for m, _ in groups for plant in plants]
    conditions = dict(CONDITIONS)
    for m in sorted({r["mount_error_deg"] for r in rows}):  # mounting error and noise level, when varied
        if len({r["mount_error_deg"] for r in rows}) > 1:
            conditions[f"mount{m:+g}deg"] = lambda r, m=m: r["mount_error_deg"] == m
    for n in sorted({r["noise_rms"] for r in rows if r["noise_rms"] is not None}):
        if len({r["noise_rms"] for r in rows}) > 1:
            conditions[f"noise{n:g}"] = lambda r, n=n: r["noise_rms"] == n
    for method, plant in groups:
        label = method if plant is None else f"{method}@{plant}"
        for condition, keep in conditions.items():
            sel = [r for r in rows if r["method"] == method and keep(r) and (plant is None or r["plant"] == plant)]
            if not sel:
                continue
            err = np.array([r["error"] for r in sel])
            stats = {"n": len(sel), "pass_mean": float(err.mean()), "pass_std": float(err.std()),
                     "pass_p95": float(np.percentile(np.abs(err), 95)), "pass_max": float(np.abs(err).max()),
                     "flagged_share": float(np.mean([r["flagged"] for r in sel]))}
            settles = [r["settle_s"] for r in sel if r["settle_s"] is not None]
            stats["settle_p95_s"] = float(np.percentile(settles, 95)) if settles else None
            if condition == "all":
                ordered = sorted(sel, key=lambda r: r["run"])
                trucks = [ordered[i:i + passes_per_truck] for i in range(0, len(ordered) - passes_per_truck + 1,
                                                                          passes_per_truck)]
                if trucks:
                    # a truck the estimator saw as empty would be loaded without bound: an infinite ratio
                    ratio = np.array([sum(r["truth"] for r in t) / sum(r["estimate"] for r in t)
                                      if sum(r["estimate"] for r in t) > 0 else np.inf for t in trucks])
                    # no interpolation between order statistics, so an infinite ratio stays infinite
                    stats.update({"trucks": len(trucks),
                                  "truck_p95": float(np.percentile(np.abs(ratio - 1) * 100, 95, method="higher")),
                                  "trucks_above_110_percent": float(np.mean(ratio > 1.10)),
                                  "trucks_above_120_percent": int(np.sum(ratio > 1.20)),
                                  "truck_mean_against_target_percent": float((ratio.mean() - 1) * 100)})
            out[f"{label}.{condition}"] = stats
    return out


def explain(rows: list[dict], key: str, limit: float, passes_per_truck: int) -> str:
    """Why a threshold misses: does it hold without the pin mounting error, or at the lower noise level?"""
    parts = key.split(".")
    method, condition, statistic = (parts[0], "all", parts[1]) if len(parts) == 2 else parts
    reasons = []
    noise_levels = sorted({r["noise_rms"] for r in rows if r["noise_rms"] is not None})
    candidates = []
    if len({r["mount_error_deg"] for r in rows}) > 1:
        candidates.append(("without pin mounting error", lambda r: r["mount_error_deg"] == 0.0))
    if len(noise_levels) > 1:
        candidates.append((f"at the lowest noise level ({noise_levels[0]:g})", lambda r: r["noise_rms"] == noise_levels[0]))
    for label, keep in candidates:
        subset = [r for r in rows if keep(r)]
        value = statistics(subset, passes_per_truck).get(f"{method}.{condition}", {}).get(statistic) if subset else None
        if value is not None:
            reasons.append(f"{label} {value:.2f} ({'holds' if abs(value) <= limit else 'misses too'})")
    return "; ".join(reasons)


def check_thresholds(stats: dict, thresholds: dict[str, float]) -> list[str]:
    breached = []
    for key, limit in thresholds.items():
        parts = key.split(".")
        method, condition, statistic = (parts[0], "all", parts[1]) if len(parts) == 2 else parts  # method may be m@plant
        value = stats.get(f"{method}.{condition}", {}).get(statistic)
        if value is None:
            breached.append(f"{key}: no data (no {method} runs under condition {condition})")
        elif abs(value) > limit:
            breached.append(f"{key} = {value:.3f} exceeds {limit:g}")
    return breached


def _table(stats: dict) -> list[list[str]]:
    head = ["method.condition", "n", "mean %", "std %", "p95 |err| %", "max |err| %", "flagged", "settle p95 s",
            "truck p95 %", ">110 %", ">120 %"]
    body = []
    for key, s in stats.items():
        fmt = lambda v, f="{:.2f}": "" if v is None else f.format(v)
        body.append([key, str(s["n"]), fmt(s["pass_mean"]), fmt(s["pass_std"]), fmt(s["pass_p95"]), fmt(s["pass_max"]),
                     fmt(s["flagged_share"], "{:.0%}"), fmt(s.get("settle_p95_s")), fmt(s.get("truck_p95")),
                     fmt(s.get("trucks_above_110_percent"), "{:.0%}"), fmt(s.get("trucks_above_120_percent"), "{}")])
    return [head] + body


def _mount_table(rows: list[dict]) -> list[list[str]]:
    out = [["mount error deg", "runs", "rope-force error mean %", "Method II payload error mean %"]]
    for m in sorted({r["mount_error_deg"] for r in rows}):
        sel = [r for r in rows if r["mount_error_deg"] == m]
        rope = [r["rope_error"] for r in sel if r["rope_error"] is not None]
        m2 = [r["error"] for r in sel if r["method"] == "method_ii"]
        out.append([f"{m:+.2f}", str(len({r['run'] for r in sel})), f"{np.mean(rope):+.2f}" if rope else "",
                    f"{np.mean(m2):+.2f}" if m2 else ""])
    return out


def _plot(rows: list[dict], path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for method in sorted({r["method"] for r in rows}):
        sel = [r for r in rows if r["method"] == method]
        ax1.scatter([r["truth"] / 1e3 for r in sel], [r["error"] for r in sel], s=12, label=method,
                    marker="x" if method == "motor_current" else "o")
    ax1.axhline(0, color="k", lw=0.8)
    ax1.set_ylim(-5, 5)
    ax1.set_xlabel("true payload [t]")
    ax1.set_ylabel("per-pass error [% of truth] (clipped at +-5)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    mounts = sorted({r["mount_error_deg"] for r in rows})
    ax2.plot(mounts, [np.mean([r["rope_error"] for r in rows if r["mount_error_deg"] == m and r["rope_error"] is not None])
                      for m in mounts], "o-")
    ax2.set_xlabel("pin mounting error [deg]")
    ax2.set_ylabel("load-pin rope-force error [%]")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write(out_dir: Path, campaign_name: str, thresholds: dict[str, float], passes_per_truck: int) -> tuple[dict, list[str]]:
    out_dir = Path(out_dir)
    results, errors = load_runs(out_dir)
    rows = rows_of(results)
    stats = statistics(rows, passes_per_truck)
    breached = check_thresholds(stats, thresholds)
    explained = []
    for line in breached:
        key = line.split(" ")[0].rstrip(":")
        why = explain(rows, key, thresholds[key], passes_per_truck) if key in thresholds else ""
        explained.append(f"{line}{' - ' + why if why else ''}")
    breached = explained
    plot = _plot(rows, out_dir / "accuracy.png") if rows else None
    summary = {"campaign": campaign_name, "runs": len(results), "failed_runs": errors, "statistics": stats,
               "thresholds": thresholds, "breached": breached}
    (out_dir / "report.json").write_text(json.dumps(summary, indent=2) + "\n")
    tables = [("Per-pass error by method and condition", _table(stats)),
              ("Rope-force error against pin mounting error", _mount_table(rows))]
    md = [f"# Campaign {campaign_name}", "", f"{len(results)} runs, {len(errors)} failed.", ""]
    for title, table in tables:
        md += [f"## {title}", "", "| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])]
        md += ["| " + " | ".join(row) + " |" for row in table[1:]] + [""]
    md += ["## Thresholds", ""] + [f"- {k} <= {v:g}" for k, v in thresholds.items()] + [""]
    md += ["**Breached:** " + "; ".join(breached) if breached else "All thresholds hold.", ""]
    if errors:
        md += ["## Failed runs", ""] + [f"- {e}" for e in errors] + [""]
    if plot:
        md += [f"![accuracy]({plot.name})", ""]
    (out_dir / "report.md").write_text("\n".join(md))
    body = [f"<h1>Campaign {html.escape(campaign_name)}</h1><p>{len(results)} runs, {len(errors)} failed.</p>"]
    for title, table in tables:
        body.append(f"<h2>{html.escape(title)}</h2><table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in table[0])
                    + "</tr>" + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                                        for row in table[1:]) + "</table>")
    body.append("<h2>Thresholds</h2><ul>" + "".join(f"<li>{html.escape(k)} &le; {v:g}</li>" for k, v in thresholds.items())
                + "</ul>" + (f"<p class=bad>Breached: {html.escape('; '.join(breached))}</p>" if breached
                             else "<p class=good>All thresholds hold.</p>"))
    if plot:
        body.append(f'<img src="{plot.name}" alt="accuracy">')
    (out_dir / "report.html").write_text(
        "<!doctype html><html><head><meta charset=utf-8><title>Campaign report</title><style>"
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
        "padding:3px 8px;text-align:right}.bad{color:#b00}.good{color:#070}</style></head><body>"
        + "".join(body) + "</body></html>\n")
    return summary, breached
