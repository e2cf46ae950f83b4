"""What ``shovelsim regress`` writes: ``junit.xml`` (one testcase per case and compared quantity, for a CI system),
``report.html`` (the verdict first, then every case with its time, every failing quantity, and for every failing
signal the golden and the new curve with the tube and the first instant it left it) and ``regress.json``."""

from __future__ import annotations

import base64
import html
import io
import json
import xml.etree.ElementTree as ET
from pathlib import Path

from shovelsim import files
from shovelsim.studies.regress import Outcome

MAX_PLOTS = 24  # failing signals drawn in the HTML report (the rest are listed)


def verdict(outcome: Outcome) -> str:
    failed = outcome.regressed
    cases = sorted({c.case for c in failed})
    if outcome.updated:
        return (f"UPDATED: {len(outcome.updated)} golden(s), {len(outcome.changes)} quantities changed beyond their "
                "tolerances" + (f"; {len(failed)} cross-engine differences" if failed else ""))
    if outcome.errors:
        return f"ERROR: {len(outcome.errors)} case(s) did not run ({', '.join(sorted(outcome.errors))})"
    if failed:
        return f"REGRESSED: {len(failed)} of {len(outcome.checks)} quantities in {len(cases)} case(s) ({', '.join(cases)})"
    return f"PASSED: {len(outcome.checks)} quantities in {len(outcome.times)} case(s) within their tolerances"


def junit(outcome: Outcome, suite_name: str) -> str:
    """JUnit XML: a testsuite per suite, a testcase per (case, quantity); a case that did not run is an error."""
    root = ET.Element("testsuites", name=suite_name)
    failures = len(outcome.regressed)
    tests = len(outcome.checks) + len(outcome.errors)
    ts = ET.SubElement(root, "testsuite", name=suite_name, tests=str(tests), failures=str(failures),
                       errors=str(len(outcome.errors)), time=f"{sum(outcome.times.values()):.3f}")
    counts = {}
    for check in outcome.checks:
        counts[check.case] = counts.get(check.case, 0) + 1
    for check in outcome.checks:
        share = outcome.times.get(check.case, 0.0) / counts[check.case]  # the case's time shared by its quantities
        tc = ET.SubElement(ts, "testcase", classname=f"{suite_name}.{check.case}", name=check.quantity,
                           time=f"{share:.3f}")
        if not check.ok:
            failure = ET.SubElement(tc, "failure", message=check.message, type="regression")
            failure.text = json.dumps({"golden": check.golden, "new": check.new, "tolerance": check.tolerance},
                                      default=str)
    for case, error in sorted(outcome.errors.items()):
        tc = ET.SubElement(ts, "testcase", classname=f"{suite_name}.{case}", name="run", time="0")
        ET.SubElement(tc, "error", message=error, type="run")
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _plot(check) -> str:
    """A failing signal as an inline PNG: above, the golden and the new curve; below, their difference inside the
    tube (drawn about the golden, where a thin tube is visible), and the first instant it left."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    t = check.tube
    time, golden, new = (np.asarray(t[k]) for k in ("time", "golden", "new"))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True, height_ratios=(1.2, 1))
    top.plot(time, golden, color="0.3", lw=1.0, label="golden")
    top.plot(time, new, color="C3", lw=0.8, label="now")
    top.legend(fontsize=7, loc="best")
    top.set_title(f"{check.case}: {check.quantity}", fontsize=9)
    bottom.fill_between(time, np.asarray(t["lower"]) - golden, np.asarray(t["upper"]) - golden, color="0.85",
                        label="tolerance tube")
    bottom.plot(time, new - golden, color="C3", lw=0.8, label="now - golden")
    bottom.set_ylabel("difference")
    bottom.set_xlabel("time [s]")
    bottom.legend(fontsize=7, loc="best")
    if t["first_exit"] is not None:
        for ax in (top, bottom):
            ax.axvline(t["first_exit"], color="C3", ls="--", lw=0.8)
        top.annotate(f"leaves its tube at {t['first_exit']:.2f} s", (t["first_exit"], 1.0), xycoords=("data", "axes fraction"),
                     color="C3", fontsize=8, va="top", ha="left", xytext=(3, -3), textcoords="offset points")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode()


def _value(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return html.escape(json.dumps(v, default=str)) if isinstance(v, (dict, list)) else html.escape(str(v))


def report_html(outcome: Outcome, suite_name: str, golden: Path) -> str:
    e = html.escape
    failed = outcome.regressed
    ok = not failed and not outcome.errors
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{e(suite_name)}: regression</title>"
             "<style>body{font-family:sans-serif;max-width:70em;margin:1em auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:left;font-size:90%}.bad{color:#b00}"
             ".good{color:#070}</style></head><body>",
             f"<h1>Regression suite {e(suite_name)}</h1>",
             f"<p class='{'good' if ok else 'bad'}' style='font-size:130%'><b>{e(verdict(outcome))}</b></p>",
             f"<p>Goldens: {e(str(golden))}; engines: {e(', '.join(outcome.engines))} (a case@engine is compared with "
             "the first engine's run of the case).</p>",
             "<h2>Cases</h2><table><tr><th>case</th><th>verdict</th><th>quantities</th><th>failing</th>"
             "<th>wall time [s]</th><th>changed since its golden was made</th></tr>"]
    for case in sorted(set(outcome.times) | set(outcome.errors)):
        mine = [c for c in outcome.checks if c.case == case]
        bad = [c for c in mine if not c.ok]
        state = "did not run" if case in outcome.errors else "regressed" if bad else "passed"
        parts.append(f"<tr><td>{e(case)}</td><td class='{'good' if state == 'passed' else 'bad'}'>{state}</td>"
                     f"<td>{len(mine)}</td><td>{len(bad)}</td><td>{outcome.times.get(case, 0.0):.1f}</td>"
                     f"<td>{e(', '.join(outcome.provenance.get(case, [])) or '-')}</td></tr>")
    parts.append("</table>")
    if outcome.errors:
        parts.append("<h2>Cases that did not run</h2><ul>")
        parts += [f"<li>{e(case)}: {e(error)}</li>" for case, error in sorted(outcome.errors.items())]
        parts.append("</ul>")
    if failed:
        parts.append("<h2>Failing quantities</h2><table><tr><th>case</th><th>quantity</th><th>golden</th>"
                     "<th>now</th><th>why</th></tr>")
        for c in failed:
            parts.append(f"<tr><td>{e(c.case)}</td><td>{e(c.quantity)}</td><td>{_value(c.golden)}</td>"
                         f"<td>{_value(c.new)}</td><td>{e(c.message)}</td></tr>")
        parts.append("</table>")
        signals = [c for c in failed if c.tube is not None]
        if signals:
            parts.append("<h2>Failing signals</h2>")
            for c in signals[:MAX_PLOTS]:
                parts.append(f"<p>{e(c.case)}: {e(c.quantity)}: {e(c.message)}<br>"
                             f"<img alt='{e(c.quantity)}' src='data:image/png;base64,{_plot(c)}'></p>")
            if len(signals) > MAX_PLOTS:
                parts.append(f"<p>{len(signals) - MAX_PLOTS} more failing signals are listed above, not drawn.</p>")
    parts.append("</body></html>\n")
    return "".join(parts)


def write(out_dir: Path, outcome: Outcome, suite_name: str, golden: Path) -> list[Path]:
    """junit.xml, report.html and regress.json into ``out_dir`` (each written atomically)."""
    out_dir = Path(out_dir)
    summary = {"suite": suite_name, "verdict": verdict(outcome), "engines": outcome.engines,
               "times_s": outcome.times, "errors": outcome.errors, "updated": outcome.updated,
               "changed_since_golden": outcome.provenance,
               "checks": [{"case": c.case, "quantity": c.quantity, "ok": c.ok, "golden": c.golden, "new": c.new,
                           "tolerance": c.tolerance, "message": c.message,
                           **({"first_exit_s": c.tube["first_exit"]} if c.tube else {})} for c in outcome.checks]}
    return [files.write_text(out_dir / "junit.xml", junit(outcome, suite_name)),
            files.write_text(out_dir / "report.html", report_html(outcome, suite_name, golden)),
            files.write_text(out_dir / "regress.json", json.dumps(summary, indent=1, default=str) + "\n")]
