"""Campaigns: sampled runs, resume, a failing run reported while the others go on, the report and its
thresholds, broken campaign files."""

from __future__ import annotations

import json
import re

import pytest

from shovelsim import campaign, campaign_report, cli
from shovelsim.scenario import default_scenario

CAMPAIGN = """[campaign]
name = "t"
scenario = "{scenario}"
runs = 3
seed = {seed}
stop_time = 24.0
passes_per_truck = 2
[vary]
payload_kg = [-5.0, 80000.0]
brake_in_swing = [false, true]
[thresholds]
"method_ii.pass_p95" = {limit}
"""


def write(tmp_path, seed=3, limit=1.0):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.format(scenario=default_scenario(), seed=seed, limit=limit))
    return path


def test_campaign_runs_resumes_and_reports_a_failing_run(tmp_path):
    c = campaign.load(write(tmp_path))
    payloads = [s["payload_kg"] for s in campaign.run_specs(c)]
    assert -5.0 in payloads and 80000.0 in payloads  # the seed gives a failing run and good ones
    assert campaign.run_specs(c) == campaign.run_specs(campaign.load(write(tmp_path)))  # reproducible
    out = tmp_path / "out"
    first = campaign.run(c, out, workers=2, progress=False)
    n_bad = payloads.count(-5.0)
    assert first == {"runs": 3, "ran": 3, "skipped": 0, "failed": n_bad}
    bad = [s["id"] for s in campaign.run_specs(c) if s["payload_kg"] < 0]
    assert "payload_kg >= 0" in (out / "runs" / bad[0] / "error.txt").read_text()
    again = campaign.run(c, out, workers=2, progress=False)
    assert again["ran"] == n_bad and again["skipped"] == 3 - n_bad  # finished runs are not run again
    summary, breached = campaign_report.write(out, c.name, {"method_ii.pass_p95": 1e-6, "motor_current.pass_max": 1e9},
                                              c.passes_per_truck)
    assert summary["runs"] == 3 - n_bad and len(summary["failed_runs"]) == n_bad
    assert len(breached) == 1 and breached[0].startswith("method_ii.pass_p95 = ")
    stats = summary["statistics"]["method_ii.all"]
    assert stats["n"] == 3 - n_bad and stats["pass_p95"] < 2.0
    assert (out / "report.html").read_text().count("<table>") == 2
    assert "Failed runs" in (out / "report.md").read_text()


def test_campaign_command_exits_non_zero_naming_the_breached_threshold(tmp_path, capsys):
    path = write(tmp_path, limit=1e-6)
    path.write_text(path.read_text().replace("runs = 3", "runs = 1").replace("[-5.0, 80000.0]", "[80000.0]"))
    code = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert code == 1
    assert "threshold breached: method_ii.pass_p95" in capsys.readouterr().err
    assert json.loads((tmp_path / "o" / "report.json").read_text())["breached"]


@pytest.mark.parametrize("change, message", [
    (lambda s: s.replace('name = "t"\n', ""), r"campaign\.name is missing"),
    (lambda s: s.replace("runs = 3", 'runs = "many"'), r"campaign\.runs must be a int"),
    (lambda s: s.replace("runs = 3", "runs = 0"), r"campaign\.runs must be at least 1"),
    (lambda s: s.replace("brake_in_swing = [false, true]", "brake = [true]"), r"vary\.brake: unknown variable"),
    (lambda s: s.replace("payload_kg = [-5.0, 80000.0]", "payload_kg = { min = 5 }"), r"vary\.payload_kg: give a non-empty list"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"p95"'), r"thresholds\.p95: expected"),
    (lambda s: s + "\n[extra]\n", r"extra: unknown key"),
    (lambda s: s.replace("[campaign]", "[campaign"), r"not valid TOML"),
])
def test_broken_campaign_files_give_one_clear_line(tmp_path, change, message):
    path = write(tmp_path)
    path.write_text(change(path.read_text()))
    with pytest.raises(campaign.CampaignError) as err:
        campaign.load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    assert re.search(message, str(err.value)), str(err.value)


def test_campaign_varies_the_plant_and_reports_per_plant(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace("runs = 3", "runs = 2").replace("[-5.0, 80000.0]", "[80000.0]")
                    .replace("brake_in_swing = [false, true]", 'plant = ["ShovelPlantRigid", "ShovelPlantExudyn"]')
                    .replace("seed = 3", "seed = 1"))
    c = campaign.load(path)
    assert {s["plant"] for s in campaign.run_specs(c)} == {"ShovelPlantRigid", "ShovelPlantExudyn"}
    counts = campaign.run(c, tmp_path / "out", workers=2, progress=False)
    assert counts["failed"] == 0
    summary, _ = campaign_report.write(tmp_path / "out", c.name, {}, c.passes_per_truck)
    stats = summary["statistics"]
    assert stats["method_ii@ShovelPlantExudyn.all"]["n"] == 1 and stats["method_ii@ShovelPlantRigid.all"]["n"] == 1
    assert abs(stats["method_ii@ShovelPlantExudyn.all"]["pass_mean"]) < 2.0


def test_unknown_plant_is_refused(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace("brake_in_swing = [false, true]", 'plant = ["ShovelPlantFoo"]'))
    with pytest.raises(campaign.CampaignError, match=r"vary\.plant: a list of ShovelPlantRigid, ShovelPlantExudyn"):
        campaign.load(path)


def test_campaign_runs_on_a_dask_cluster(tmp_path):
    from distributed import LocalCluster
    path = write(tmp_path)
    path.write_text(path.read_text().replace("runs = 3", "runs = 2").replace("[-5.0, 80000.0]", "[80000.0]"))
    c = campaign.load(path)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        counts = campaign.run(c, tmp_path / "out", progress=False, dask_address=cluster.scheduler_address)
    assert counts == {"runs": 2, "ran": 2, "skipped": 0, "failed": 0}
    results = sorted((tmp_path / "out" / "runs").glob("*/result.json"))
    assert len(results) == 2
    assert json.loads(results[0].read_text())["pass"]["payload_true"] == 80000.0


def test_grid_sampling_runs_every_combination(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace('name = "t"', 'name = "t"\nsampling = "grid"')
                    .replace("[-5.0, 80000.0]", "[60000.0, 80000.0]") + "\n")
    path.write_text(path.read_text().replace("[thresholds]", "mount_error_deg = [0.0, 1.0]\n[thresholds]"))
    c = campaign.load(path)
    specs = campaign.run_specs(c)
    assert c.runs == 8 and len(specs) == 8
    combos = {(s["payload_kg"], s["brake_in_swing"], s["mount_error_deg"]) for s in specs}
    assert len(combos) == 8


def test_a_breach_is_explained_from_the_runs():
    rows = [{"run": f"{i}", "method": "method_ii", "plant": "P", "truth": 1.0, "estimate": 1.0, "error": e,
             "flagged": False, "brake": False, "mount_error_deg": m, "noise_rms": None, "settle_s": 1.0, "rope_error": 0.0}
            for i, (e, m) in enumerate([(0.1, 0.0), (-0.2, 0.0), (2.5, -1.0), (-2.4, 1.0)])]
    stats = campaign_report.statistics(rows, 2)
    assert campaign_report.check_thresholds(stats, {"method_ii.pass_p95": 1.0})
    why = campaign_report.explain(rows, "method_ii.pass_p95", 1.0, 2)
    assert why.startswith("without pin mounting error 0.") and "(holds)" in why
