"""Campaigns: sampled runs, resume, a failing run reported while the others go on, the report and its
thresholds, broken campaign files."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from shovelsim.studies import campaign
from shovelsim.studies import campaign_report
from shovelsim import cli
from shovelsim.sim.scenario import default_scenario

CAMPAIGN = """[campaign]
name = "t"
scenario = "{scenario}"
runs = 3
seed = {seed}
stop_time = 24.0
passes_per_truck = 2
[vary]
payload_kg = [80000.0]
brake_in_swing = [false, true]
[thresholds]
"method_ii.pass_p95" = {limit}
"""


def write(tmp_path, seed=3, limit=1.0):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.format(scenario=default_scenario(), seed=seed, limit=limit))
    return path


def failing(path):
    """The campaign with a failing run among good ones: 1 mA is below current_min, refused at initialisation."""
    path.write_text(path.read_text().replace("[thresholds]", '"loadpin.current_max" = [0.001, 0.020]\n[thresholds]'))
    return path


def test_campaign_runs_resumes_and_reports_a_failing_run(tmp_path):
    c = campaign.load(failing(write(tmp_path)))
    payloads = [-5.0 if s["parameters"]["loadpin.current_max"] < 0.004 else 80000.0 for s in campaign.run_specs(c)]
    assert -5.0 in payloads and 80000.0 in payloads  # the seed gives a failing run (-5.0 here) and good ones
    assert campaign.run_specs(c) == campaign.run_specs(campaign.load(failing(write(tmp_path))))  # reproducible
    out = tmp_path / "out"
    first = campaign.run(c, out, workers=2, progress=False)
    n_bad = payloads.count(-5.0)
    assert first == {"runs": 3, "ran": 3, "skipped": 0, "failed": n_bad}
    bad = [s["id"] for s in campaign.run_specs(c) if s["parameters"]["loadpin.current_max"] < 0.004]
    assert "current_max > current_min" in (out / "runs" / bad[0] / "error.txt").read_text()
    again = campaign.run(c, out, workers=2, progress=False)
    assert again["ran"] == n_bad and again["skipped"] == 3 - n_bad  # finished runs are not run again
    summary, breached = campaign_report.write(out, c.name, {"method_ii.pass_p95": 1e-6, "motor_current.pass_max": 1e9},
                                              c.passes_per_truck)
    assert summary["runs"] == 3 - n_bad and len(summary["failed_runs"]) == n_bad
    assert len(breached) == 1 and breached[0].startswith("method_ii.pass_p95 = ")
    stats = summary["statistics"]["method_ii.all"]
    assert stats["n"] == 3 - n_bad and stats["pass_p95"] < 2.0
    assert summary["statistics"]["reported.all"]["n"] == 3 - n_bad  # the scenario's reported payload, first
    page = (out / "report.html").read_text()
    assert page.index("id=verdict") < page.index("Reported payload per plant") < page.index("Method method_ii")
    assert "Failed runs" in (out / "report.md").read_text()


def test_campaign_command_exits_3_naming_the_breached_threshold(tmp_path, capsys):
    """A breached threshold is a verdict (exit 3), which CI tells from an error (exit 1: the same file broken)."""
    path = write(tmp_path, limit=1e-6)
    path.write_text(path.read_text().replace("runs = 3", "runs = 1"))
    broken = tmp_path / "broken.toml"
    broken.write_text(path.read_text().replace("runs = 1", "runs = -1"))
    assert cli.main(["campaign", str(broken), "--out", str(tmp_path / "b")]) == cli.EXIT_ERROR == 1
    code = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert code == cli.EXIT_BREACHED == 3
    assert "threshold breached: method_ii.pass_p95" in capsys.readouterr().err
    assert json.loads((tmp_path / "o" / "report.json").read_text())["breached"]


@pytest.mark.parametrize("change, message", [
    (lambda s: s.replace('name = "t"\n', ""), r"campaign\.name is missing"),
    (lambda s: s.replace("runs = 3", 'runs = "many"'), r"campaign\.runs must be a int"),
    (lambda s: s.replace("runs = 3", "runs = 0"), r"campaign\.runs must be 1\.\.1000000"),
    (lambda s: s.replace("brake_in_swing = [false, true]", "brake = [true]"), r"vary\.brake: unknown variable"),
    (lambda s: s.replace("payload_kg = [80000.0]", "payload_kg = { min = 5 }"), r"vary\.payload_kg: give a non-empty list"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"p95"'), r"thresholds\.p95: expected"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"method_ii.pass_p59"'), r"thresholds\.method_ii\.pass_p59: unknown statistic"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"method_ii.nobrak.pass_p95"'), r"unknown condition 'nobrak'"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"method_ii@ShovelPlantExudyn.pass_p95"'),
     r"the campaign runs no ShovelPlantExudyn \(it runs ShovelPlantRigid; vary\.plant chooses\)"),
    (lambda s: s.replace('"method_ii.pass_p95"', '"methd_ii.pass_p95"'), r"'methd_ii' is not an estimator of the scenario"),
    (lambda s: s.replace('"method_ii.pass_p95" = 1.0', '"method_ii.coverage" = [98.0, 90.0]'), r"number or \[low, high\]"),
    (lambda s: s.replace("[thresholds]", '"plant.no_such" = [1.0]\n[thresholds]'), r"vary\.plant\.no_such: plant has no parameter"),
    (lambda s: s.replace("[thresholds]", '"nobody.mass" = [1.0]\n[thresholds]'), r"vary\.nobody\.mass: the scenario has no FMU"),
    (lambda s: s.replace("[thresholds]", '"plant.dipper_mass" = ["heavy"]\n[thresholds]'), r"'heavy' is not a Real"),
    (lambda s: s.replace("stop_time = 24.0", "stop_time = inf"), r"stop_time must be a positive number"),
    (lambda s: s + "\n[extra]\n", r"extra: unknown key"),
    (lambda s: s.replace("[campaign]", "[campaign"), r"not valid TOML"),
    (lambda s: s.replace("[thresholds]", '"plant.dipper_mass" = [-5.0]\n[thresholds]'), r"vary\.plant\.dipper_mass: -5\.0 kg is below its minimum"),
    (lambda s: s.replace('name = "t"', 'name = "../../escape"'), r"campaign\.name: '\.\./\.\./escape' is not a folder name"),
    (lambda s: s.replace("runs = 3", "runs = 3\nlead_in_swings = -1"), r"campaign\.lead_in_swings must be 0 or more"),
    (lambda s: s.replace("runs = 3", "runs = 3\nlead_in_swings = 1").replace("[thresholds]", "lead_in_swings = [0, 1]\n[thresholds]"),
     r"lead_in_swings is given in both \[campaign\] and \[vary\]"),
    (lambda s: s.replace("[thresholds]", "lead_in_swings = { min = 0, max = 1 }\n[thresholds]"), r"a count takes a list"),
    (lambda s: s.replace("[thresholds]", "lead_in_swings = [0, 5]\n[thresholds]"), r"vary\.lead_in_swings: 5 is outside 0\.\.4"),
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
    path.write_text(path.read_text().replace("runs = 3", "runs = 2").replace("payload_kg = [80000.0]", "payload_kg = [80000.0]")
                    .replace("brake_in_swing = [false, true]", 'plant = ["ShovelPlantRigid", "ShovelPlantExudyn"]\n'
                             '"plant.rope_damping_ratio" = [0.1]')  # the Exudyn plant's only: the rigid rope has none
                    .replace("seed = 3", "seed = 1"))
    c = campaign.load(path)
    assert {s["plant"] for s in campaign.run_specs(c)} == {"ShovelPlantRigid", "ShovelPlantExudyn"}
    counts = campaign.run(c, tmp_path / "out", workers=2, progress=False)
    assert counts["failed"] == 0
    summary, _ = campaign_report.write(tmp_path / "out", c.name, {}, c.passes_per_truck)
    stats = summary["statistics"]
    assert stats["method_ii@ShovelPlantExudyn.all"]["n"] == 1 and stats["method_ii@ShovelPlantRigid.all"]["n"] == 1
    assert abs(stats["method_ii@ShovelPlantExudyn.all"]["pass_mean"]) < 2.0
    applied = {r["plant"]: r["parameters_applied"] for r in campaign_report.load_runs(tmp_path / "out")[0]}
    assert applied == {"ShovelPlantRigid": {}, "ShovelPlantExudyn": {"plant.rope_damping_ratio": 0.1}}


def test_unknown_plant_is_refused(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace("brake_in_swing = [false, true]", 'plant = ["ShovelPlantFoo"]'))
    with pytest.raises(campaign.CampaignError, match=r"vary\.plant: a list of ShovelPlantRigid, ShovelPlantExudyn"):
        campaign.load(path)


def test_campaign_runs_on_a_dask_cluster(tmp_path):
    # A cluster of its own in a child process: an in-process cluster leaves threads, sys.path entries
    # and an event loop behind that later tests of this process would inherit.
    path = write(tmp_path)
    path.write_text(path.read_text().replace("runs = 3", "runs = 2").replace("payload_kg = [80000.0]", "payload_kg = [80000.0]"))
    script = (
        "import json, sys\n"
        "from distributed import LocalCluster\n"
        "from shovelsim.studies import campaign\n"
        "c = campaign.load(sys.argv[1])\n"
        "with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:\n"
        "    print(json.dumps(campaign.run(c, sys.argv[2], progress=False, dask_address=cluster.scheduler_address)))\n")
    done = subprocess.run([sys.executable, "-c", script, str(path), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"runs": 2, "ran": 2, "skipped": 0, "failed": 0}
    results = sorted((tmp_path / "out" / "runs").glob("*/result.json"))
    assert len(results) == 2
    assert json.loads(results[0].read_text())["passes"][0]["payload_true"] == 80000.0


def test_an_unreachable_dask_address_fails_in_seconds_with_one_line(tmp_path, capsys):
    path = write(tmp_path)
    code = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--dask", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err == ("shovelsim campaign: error: --dask tcp://127.0.0.1:1: no Dask scheduler reachable "
                                 "there (Connection refused)"), err
    assert not list((tmp_path / "o" / "runs").glob("*/result.json"))


def test_dask_without_the_cluster_extra_says_which_extra_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    path = write(tmp_path)
    code = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--dask", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err == ("shovelsim campaign: error: --dask needs Dask's distributed scheduler: "
                                 "pip install 'shovelsim[cluster]'"), err
    assert not list((tmp_path / "o" / "runs").glob("*/result.json"))


def test_more_runs_extend_the_files_sample_and_bad_counts_are_one_line(tmp_path, capsys):
    """--runs N: the file's runs first (the same conditions), then more of the same sample, as if the file asked
    for N; a grid or N < 1 is a one-line error before any run."""
    c = campaign.load(write(tmp_path))
    more = campaign.with_runs(c, c.runs + 4)
    drawn, longer = campaign.run_specs(c), campaign.run_specs(more)
    assert len(longer) == c.runs + 4
    strip = [{k: v for k, v in s.items() if k != "id"} for s in longer[:c.runs]]
    assert strip == [{k: v for k, v in s.items() if k != "id"} for s in drawn]
    seven = write(tmp_path)
    seven.write_text(seven.read_text().replace("runs = 3", "runs = 7"))
    assert longer == campaign.run_specs(campaign.load(seven))  # the same runs as the file asking for 7, ids too
    assert cli.main(["campaign", str(write(tmp_path)), "--runs", "0", "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err.strip()
    assert "--runs must be 1..1000000" in err and "\n" not in err and not (tmp_path / "o" / "runs").exists()
    grid = write(tmp_path)
    grid.write_text(grid.read_text().replace('name = "t"', 'name = "t"\nsampling = "grid"')
                    .replace("payload_kg = [80000.0]", "payload_kg = [60000.0, 80000.0]"))
    with pytest.raises(campaign.CampaignError, match="a grid campaign runs every combination"):
        campaign.with_runs(campaign.load(grid), 10)


def test_grid_sampling_runs_every_combination(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace('name = "t"', 'name = "t"\nsampling = "grid"')
                    .replace("payload_kg = [80000.0]", "payload_kg = [60000.0, 80000.0]") + "\n")
    path.write_text(path.read_text().replace("[thresholds]", "mount_error_deg = [0.0, 1.0]\n[thresholds]"))
    c = campaign.load(path)
    specs = campaign.run_specs(c)
    assert c.runs == 8 and len(specs) == 8
    combos = {(s["passes"][0]["payload_kg"], s["passes"][0]["brake_in_swing"], s["mount_error_deg"]) for s in specs}
    assert len(combos) == 8


def _rows(errors_and_mounts, method="method_ii"):
    return [{"run": f"{i:04d}", "pass": 0, "method": method, "plant": "P", "truth": 1.0, "estimate": 1.0 + e / 100,
             "sigma": 0.01, "error": e, "flagged": False, "brake": False,
             "conditions": {"mount_error_deg": m, "payload_kg": 1.0, "plant": "P"}, "mount_error_deg": m,
             "noise_rms": None, "settle_s": 1.0, "rope_error": 0.0, "truck": None}
            for i, (e, m) in enumerate(errors_and_mounts)]


def test_a_breach_is_explained_from_the_runs():
    rows = _rows([(0.1, 0.0), (-0.2, 0.0), (2.5, -1.0), (-2.4, 1.0)] * campaign_report.MIN_BIN)
    stats = campaign_report.statistics(rows, 2)
    assert campaign_report.check_thresholds(stats, {"method_ii.pass_p95": 1.0})
    why = campaign_report.explain(rows, "method_ii.pass_p95", 1.0, 2)
    assert why.startswith("breaks at mount_error_deg = -1 (2.50), mount_error_deg = 1 (2.40); holds at "
                          "mount_error_deg = 0 (0.20)"), why
    few = _rows([(0.1, 0.0), (-0.2, 0.0), (2.5, -1.0), (-2.4, 1.0)])  # a bin of 1 or 2 passes: no verdict from it
    assert campaign_report.explain(few, "method_ii.pass_p95", 1.0, 2).startswith("misses under every")


def test_integrity_counts_misleading_hazardous_and_availability():
    rows = _rows([(0.5, 0.0), (2.5, 0.0), (6.0, 0.0), (30.0, 0.0), (-0.5, 0.0)])  # sigma 1 % of truth each
    for r in rows:
        r["pl"] = 3.29 * r["sigma"]
    rows[3]["flagged"] = True  # 30 % off but flagged: neither misleading nor hazardous, not available
    stats = campaign_report.statistics(rows, 5)["method_ii.all"]
    assert stats["misleading"] == 1  # 6 % beyond its 3.29 % protection level; 2.5 % is within it
    assert stats["hazardous"] == 1  # 6 % of truth, unflagged
    assert stats["availability"] == pytest.approx(80.0)
    low, high = campaign_report.wilson(19, 20)
    assert low == pytest.approx(76.4, abs=0.1) and high == pytest.approx(99.1, abs=0.1)  # the textbook interval
    worst = campaign_report.worst_passes(rows, "method_ii", 2)
    assert [round(abs(r["estimate"] - r["truth"]) / r["pl"], 2) for r in worst] == [9.12, 1.82]


def test_flagged_estimates_are_counted_not_averaged_and_coverage_counts_two_sigma():
    rows = _rows([(0.5, 0.0), (2.5, 0.0), (30.0, 0.0), (-0.5, 0.0)])  # sigma 1 % of truth each
    rows[2]["flagged"] = True  # 30 % off but flagged: never in the error statistics
    stats = campaign_report.statistics(rows, 2)["method_ii.all"]
    assert stats["flagged"] == 1 and stats["pass_max"] == pytest.approx(2.5)
    assert stats["coverage"] == pytest.approx(100 * 2 / 3)  # 0.5 and -0.5 within 2 sigma, 2.5 outside
    # the second truck holds the flagged pass: counted as incomplete, not summed
    assert stats["trucks"] == 2 and stats["incomplete_trucks"] == 1
    assert stats["truck_p95"] == pytest.approx(abs((1.005 + 1.025) / 2 - 1) * 100)


def test_baseline_comparison_finds_an_injected_shift_and_not_noise():
    rng = np.random.default_rng(1)
    old = _rows([(e, 0.0) for e in rng.normal(0.0, 0.5, 60)])
    same = _rows([(e, 0.0) for e in rng.normal(0.0, 0.5, 60)])  # another draw of the same behaviour
    shifted = _rows([(e + 0.6, 0.0) for e in rng.normal(0.0, 0.5, 60)])  # a 0.6 % regression injected
    assert not any(c["significant"] for c in campaign_report.compare(same, old))
    flagged = {c["statistic"] for c in campaign_report.compare(shifted, old) if c["significant"]}
    assert "method_ii.pass_mean" in flagged


def test_report_baseline_command_exits_non_zero_on_a_change(tmp_path, capsys):
    path = write(tmp_path)
    path.write_text(path.read_text().replace("runs = 3", "runs = 2").replace("payload_kg = [80000.0]", "payload_kg = [80000.0]"))
    c = campaign.load(path)
    campaign.run(c, tmp_path / "a", workers=2, progress=False)
    import shutil
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    assert cli.main(["report", str(tmp_path / "b"), "--baseline", str(tmp_path / "a")]) in (0, 3)
    assert "no significant change" in capsys.readouterr().out
    for result in (tmp_path / "b" / "runs").glob("*/result.json"):  # inject a +3 % error into every estimate
        doc = json.loads(result.read_text())
        for row in doc["passes"]:
            for est in [*row["estimates"].values(), row["reported"]]:
                est["payload_estimate"] *= 1.03
                est["error_percent"] = (est["payload_estimate"] / row["payload_true"] - 1) * 100
        result.write_text(json.dumps(doc))
    assert cli.main(["report", str(tmp_path / "b"), "--baseline", str(tmp_path / "a")]) == 3
    assert "changed against the baseline: reported.pass_mean" in capsys.readouterr().err


def test_a_changed_campaign_never_reuses_stale_runs_and_a_truncated_result_is_rerun(tmp_path):
    path = write(tmp_path)
    path.write_text(path.read_text().replace("runs = 3", "runs = 1"))
    c = campaign.load(path)
    out = tmp_path / "out"
    assert campaign.run(c, out, workers=1, progress=False)["ran"] == 1
    (run_id,) = [s["id"] for s in campaign.run_specs(c)]
    result = out / "runs" / run_id / "result.json"
    result.write_text(result.read_text()[:100])  # truncated, as by a crash mid-write
    assert campaign.run(c, out, workers=1, progress=False) == {"runs": 1, "ran": 1, "skipped": 0, "failed": 0}
    assert json.loads(result.read_text())["spec"]["id"] == run_id
    path.write_text(path.read_text().replace("[80000.0]", "[70000.0]"))  # the campaign changed
    changed = campaign.load(path)
    assert [s["id"] for s in campaign.run_specs(changed)] != [run_id]
    assert campaign.run(changed, out, workers=1, progress=False)["ran"] == 1
    results, _ = campaign_report.load_runs(out)  # only the runs campaign.json lists now
    assert [r["passes"][0]["payload_true"] for r in results] == [70000.0]


def test_whole_truck_runs_vary_any_fmu_parameter(tmp_path):
    path = write(tmp_path)
    text = path.read_text().replace("runs = 3", "runs = 1\npasses_per_run = 2").replace("stop_time = 24.0", "stop_time = 48.0")
    text = text.replace("payload_kg = [80000.0]", "payload_kg = [60000.0, 90000.0]").replace("brake_in_swing = [false, true]",
                                                                         '"plant.dipper_mass" = [51500.0]')
    path.write_text(text)
    c = campaign.load(path)
    (spec,) = campaign.run_specs(c)
    assert len(spec["passes"]) == 2 and spec["parameters"] == {"plant.dipper_mass": 51500.0}
    assert campaign.run(c, tmp_path / "out", workers=1, progress=False)["failed"] == 0
    (result,) = campaign_report.load_runs(tmp_path / "out")[0]
    assert [p["payload_true"] for p in result["passes"]] == [spec["passes"][k]["payload_kg"] for k in range(2)]
    rows = campaign_report.rows_of([result])
    assert {r["conditions"]["plant.dipper_mass"] for r in rows} == {51500.0}
    # the dipper 3 % heavier than the estimator's model: Method II's first pass, latched before any tare, reads high
    # (the plant got the parameter); the second, after the first return swing's tare, much less, and so does the
    # first once weighed again with that tare
    first, second = sorted((r["pass"], r["error"]) for r in rows if r["method"] == "method_ii")
    latched = result["passes"][0]["estimates"]["method_ii"]["latched"]["payload_estimate"]
    latched_error = (latched / spec["passes"][0]["payload_kg"] - 1) * 100
    assert latched_error > 0.5 and abs(second[1]) < 0.5 * latched_error and abs(first[1]) < 0.5 * latched_error
    stats = campaign_report.statistics(rows, 4)
    assert stats["method_ii.all"]["trucks"] == 1  # the run is the truck


def test_a_lead_in_swing_gives_the_first_pass_its_tare(tmp_path):
    """The dipper 3 % heavier than the estimator's model: a truck's first pass reads it in full when the run
    starts cold; after the lead-in's empty swing (the previous truck's last return, as in the field) the tare
    has taken most of it off. The lead-in is not a pass of the run."""
    errors = {}
    for lead_in in (0, 1):
        path = write(tmp_path)
        text = path.read_text().replace("runs = 3", f"runs = 1\npasses_per_run = 1\nlead_in_swings = {lead_in}")
        text = text.replace("payload_kg = [80000.0]", "payload_kg = [60000.0]").replace("brake_in_swing = [false, true]",
                                                                 '"plant.dipper_mass" = [51500.0]')
        path.write_text(text)
        c = campaign.load(path)
        (spec,) = campaign.run_specs(c)
        cycle = campaign._cycle_text(spec).splitlines()
        assert len(cycle) == 2 + lead_in and all(row.split(",")[1] == "0.0" for row in cycle[1:1 + lead_in])
        out = tmp_path / f"out{lead_in}"
        assert campaign.run(c, out, workers=1, progress=False)["failed"] == 0
        (result,) = campaign_report.load_runs(out)[0]
        (row,) = result["passes"]
        assert row["pass"] == 1 and row["payload_true"] == 60000.0
        errors[lead_in] = row["estimates"]["method_ii"]["error_percent"]
    assert errors[0] > 1.5  # the dipper's 1.5 t read as payload
    assert abs(errors[1]) < 0.3 * errors[0], errors


def test_lead_in_swings_drawn_per_run_give_each_run_its_own_cold_or_warm_start(tmp_path):
    """vary.lead_in_swings draws it per run (a shift's cold start in some runs): each run's cycle table has that many
    empty swings first, the report's conditions carry it, and a campaign that does not vary it keeps its runs' ids."""
    path = write(tmp_path)
    before = [s["id"] for s in campaign.run_specs(campaign.load(path))]
    path.write_text(path.read_text().replace("runs = 3", "runs = 12").replace("[thresholds]",
                                                                          "lead_in_swings = [0, 2]\n[thresholds]"))
    specs = campaign.run_specs(campaign.load(path))
    leads = [s.get("lead_in_swings", 0) for s in specs]
    assert set(leads) == {0, 2}
    for spec, lead in zip(specs, leads):
        rows = campaign._cycle_text(spec).splitlines()[1:]
        assert [r.split(",")[1] == "0.0" for r in rows[:lead + 1]] == [True] * lead + [False]
    path.write_text(path.read_text().replace("runs = 12", "runs = 3").replace("lead_in_swings = [0, 2]\n", ""))
    assert [s["id"] for s in campaign.run_specs(campaign.load(path))] == before


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_report_renders_in_headless_chromium_with_the_verdict_first(tmp_path):
    path = write(tmp_path, limit=1e-6)
    path.write_text(path.read_text().replace("runs = 3", "runs = 1"))
    c = campaign.load(path)
    campaign.run(c, tmp_path / "out", workers=1, progress=False)
    campaign_report.write(tmp_path / "out", c.name, c.thresholds, c.passes_per_truck)
    dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom",
                          (tmp_path / "out" / "report.html").as_uri()], capture_output=True, text=True, timeout=120).stdout
    verdict = re.search(r'<p id="verdict"[^>]*><b>([^<]*)</b>', dom)
    assert verdict, dom[:500]
    assert verdict.group(1) == "0 of 1 thresholds hold; breached: method_ii.pass_p95"
    assert dom.index('id="verdict"') < dom.index("<img")  # the verdict leads, the plots follow


def test_ctrl_c_cancels_the_queue_keeps_every_finished_run_and_says_how_to_resume(tmp_path):
    import signal
    import time
    path = write(tmp_path)
    runs = 12  # enough that the queue outlasts a loaded machine's signal handling (6 once all finished first)
    path.write_text(path.read_text().replace("runs = 3", f"runs = {runs}"))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "shovelsim", "campaign", str(path), "--out", str(out), "--workers", "1"]
    # Ctrl-C as a terminal gives it: a harness started in the background (`make test &`) ignores SIGINT, which its
    # children would inherit (Python then leaves Ctrl-C ignored, as the CLI does on purpose)
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while not list((out / "runs").glob("*/result.json")) and time.monotonic() < deadline:
        time.sleep(0.2)
    child.send_signal(signal.SIGINT)  # only the main process: the running run may finish, the queue is cancelled
    _, err = child.communicate(timeout=300)
    finished = [p for p in (out / "runs").glob("*/result.json") if campaign.read_result(p.parent) is not None]
    assert child.returncode == 130, err[-2000:]
    last = err.strip().splitlines()[-1]
    assert last == (f"shovelsim campaign: interrupted: {len(finished)} of {runs} runs are finished and kept in {out}; "
                    "run the same command again to resume"), err[-2000:]
    assert 1 <= len(finished) < runs  # queued runs did not run
    c = campaign.load(path)
    assert campaign.run(c, out, workers=1, progress=False) == {"runs": runs, "ran": runs - len(finished),
                                                               "skipped": len(finished), "failed": 0}


def test_version_and_the_exit_codes_in_the_help(capsys):
    """--version names the package's version (pyproject.toml, as the model descriptions' generationTool); --help
    lists the exit codes."""
    from importlib.metadata import version
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"shovelsim {version('shovelsim')}"
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "3 a threshold breached" in " ".join(capsys.readouterr().out.split())
