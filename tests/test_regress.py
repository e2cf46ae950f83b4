"""Regression suites: the shipped suite's quick cases against their goldens, a new noise draw not a regression,
a 1 % plant change and an estimator's re-tuning caught, the tube against a brute-force oracle, goldens updated,
JUnit and HTML, broken suites refused before any run."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from shovelsim import cli
from shovelsim.paths import SCENARIOS
from shovelsim.studies import regress, suite

SUITE = SCENARIOS / "suites" / "cycles.toml"


def _regress(tmp_path, *args, out="out"):
    return cli.main(["-q", "regress", str(args[0]), "--out", str(tmp_path / out), "--quick", *args[1:]])


# -- the tube and the comparison against independent oracles ---------------------------------------------------

def _brute_tube(golden, half, width):
    n = len(golden)
    lower = [min(golden[max(0, k - half):k + half + 1]) - width for k in range(n)]
    upper = [max(golden[max(0, k - half):k + half + 1]) + width for k in range(n)]
    return np.array(lower), np.array(upper)


def test_the_tube_is_the_golden_windows_min_and_max_widened():
    rng = np.random.default_rng(5)
    golden = np.cumsum(rng.normal(size=200))
    t = np.arange(200) * 0.1
    for time_tol, half in ((0.0, 0), (0.1, 1), (0.35, 3)):
        lower, upper = regress.tube(t, golden, {"time": time_tol, "value": 0.5, "rel": 0.0})
        want_lower, want_upper = _brute_tube(list(golden), half, 0.5)
        assert np.allclose(lower, want_lower) and np.allclose(upper, want_upper)
    lower, upper = regress.tube(t, golden, {"time": 0.0, "value": 0.0, "rel": 0.01})
    assert np.allclose(upper - golden, 0.01 * np.ptp(golden))


def _doc(values, interval=0.1):
    return {"passes": [], "trucks": [], "signals": {"interval": interval, "values": {"x": list(values)}}}


def test_a_step_shifted_within_the_time_tolerance_stays_in_its_tube_and_beyond_it_leaves_at_the_shift():
    t = np.arange(100) * 0.1
    golden = np.where(t >= 5.0, 1.0, 0.0)
    spec = {"signals": {"x": {"time": 0.1, "value": 0.01}}, "flags": True}
    late_by_one = np.where(t >= 5.1 - 1e-9, 1.0, 0.0)
    late_by_three = np.where(t >= 5.3 - 1e-9, 1.0, 0.0)
    ok = regress.compare("c", _doc(golden), _doc(late_by_one), spec)
    assert [c.ok for c in ok if c.quantity == "signal x"] == [True]
    bad = [c for c in regress.compare("c", _doc(golden), _doc(late_by_three), spec) if c.quantity == "signal x"][0]
    assert not bad.ok and bad.tube["first_exit"] == pytest.approx(5.1)  # the first sample outside the tube
    short = [c for c in regress.compare("c", _doc(golden), _doc(golden[:90]), spec) if c.quantity == "signal x"][0]
    assert not short.ok and "ends at" in short.message


def _passes(payload, sigma, trusted=True, flags=0):
    return {"passes": [{"pass": 1, "payload_true": 100000.0, "estimates": {
        "m": {"payload": payload, "sigma": sigma, "flags": flags, "trusted": trusted, "detected": True}}}],
        "trucks": [{"payload": payload, "sigma": sigma, "untrusted_passes": 0}], "signals": {"values": {}}}


def test_an_injected_offset_beyond_its_sigmas_is_a_regression_and_within_them_is_not():
    tol = {"payload": {"sigmas": 4.0, "abs": 100.0, "rel": 0.0}, "payload_sigma": {"abs": 20.0, "rel": 0.1},
           "truck": {"sigmas": 4.0, "abs": 200.0}, "flags": True, "signals": {}}
    golden = _passes(100000.0, 300.0)
    combined = np.hypot(300.0, 300.0)
    within = {c.quantity: c.ok for c in regress.compare("c", golden, _passes(100000.0 + 3.9 * combined, 300.0), tol)}
    assert within["pass 1 m payload"] and within["truck 1 payload"]
    beyond = {c.quantity: c for c in regress.compare("c", golden, _passes(100000.0 + 4.1 * combined, 300.0), tol)}
    assert not beyond["pass 1 m payload"].ok and not beyond["truck 1 payload"].ok
    assert beyond["pass 1 m payload"].tolerance == pytest.approx(4 * combined)
    wider = {c.quantity: c.ok for c in regress.compare("c", golden, _passes(100000.0, 340.0), tol)}
    assert not wider["pass 1 m sigma"]  # 13 % wider than the golden's sigma
    flagged = {c.quantity: c for c in regress.compare("c", golden, _passes(100000.0, 300.0, False, 128), tol)}
    assert not flagged["pass 1 m flags"].ok and "trusted True -> False" in flagged["pass 1 m flags"].message
    # two untrusted estimates: "I don't know" twice; their values and the reasons the noise adds are not compared
    both = regress.compare("c", _passes(0.0, 9000.0, False, 2), _passes(-500.0, 12000.0, False, 34), tol)
    assert all(c.ok for c in both)


# -- the shipped suite ------------------------------------------------------------------------------------------

def test_the_shipped_suite_is_checked_and_its_goldens_exist():
    s = suite.load(SUITE)
    assert len(s.cases) >= 16 and {c.plant or "ShovelPlantRigid" for c in s.cases.values()} == {
        "ShovelPlantRigid", "ShovelPlantExudyn"}
    cycles = {c.cycle for c in s.cases.values()}
    assert len(cycles) >= 8 and all(p.read_text().startswith("#") for p in cycles)  # each documented
    assert all(s.golden_file(name).is_file() for name in s.cases)
    for name in s.cases:
        golden = regress.read_golden(s.golden_file(name))
        assert set(golden["made_from"]) >= {"binaries", "documents"}
        assert len(golden["passes"]) == sum(len(t) for t in s.cases[name].trucks)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The quick subset against the shipped goldens (its results shared by the tests below)."""
    tmp = tmp_path_factory.mktemp("quick")
    code = cli.main(["-q", "regress", str(SUITE), "--quick", "--out", str(tmp / "out"), "--workers", "2"])
    return code, tmp / "out"


def test_the_quick_cases_match_their_goldens_and_write_junit_and_html(quick):
    code, out = quick
    assert code == cli.EXIT_OK
    root = ET.parse(out / "junit.xml").getroot()
    cases = root.findall(".//testcase")
    report = json.loads((out / "regress.json").read_text())
    assert len(cases) == len(report["checks"]) > 50 and root.find("testsuite").get("failures") == "0"
    assert {c.get("classname") for c in cases} == {f"cycles.{n}" for n in ("truck-loading", "brake-heavy",
                                                                           "shift-start")}
    assert report["verdict"].startswith("PASSED")
    assert (out / "report.html").read_text().index("PASSED") < (out / "report.html").read_text().index("<h2>Cases")


def test_finished_cases_are_not_run_again(quick, tmp_path):
    _, out = quick
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    before = {p: p.stat().st_mtime_ns for p in copy.glob("cases/*/result.json")}
    assert cli.main(["-q", "regress", str(SUITE), "--quick", "--out", str(copy)]) == cli.EXIT_OK
    assert {p: p.stat().st_mtime_ns for p in copy.glob("cases/*/result.json")} == before


def test_a_new_noise_draw_is_not_a_regression(tmp_path):
    assert _regress(tmp_path, SUITE, "--set", "loadpin.seed=4242", "--set", "drives.seed=99") == cli.EXIT_OK


def test_a_one_percent_heavier_dipper_is_caught_in_the_plants_signals(tmp_path, capsys):
    assert _regress(tmp_path, SUITE, "--set", "plant.dipper_mass=50500") == cli.EXIT_BREACHED
    err = capsys.readouterr().err
    assert "regressed: truck-loading: signal plant.rope_tension: leaves its tube at" in err
    html = (tmp_path / "out" / "report.html").read_text()
    assert html.startswith("<!doctype html>") and "REGRESSED" in html and "data:image/png;base64," in html
    failures = ET.parse(tmp_path / "out" / "junit.xml").getroot().findall(".//failure")
    assert any("leaves its tube" in f.get("message") for f in failures)


def test_an_estimator_retuned_is_caught_in_its_stated_sigma(tmp_path, capsys):
    assert _regress(tmp_path, SUITE, "--set", "method_ii.model_error=0.002") == cli.EXIT_BREACHED
    assert "method_ii sigma" in capsys.readouterr().err


def _copy_suite(tmp_path, edit=lambda text: text):
    """The shipped suite (edited) in a folder of its own, the scenarios and cycles referred to where they are."""
    text = edit(SUITE.read_text()).replace('"../', f'"{SUITE.parent.parent}/')
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def test_update_writes_the_goldens_and_prints_what_changed(tmp_path, capsys):
    mine = _copy_suite(tmp_path)
    s = suite.load(mine)
    shutil.copytree(SUITE.parent / "cycles.golden", s.golden)
    golden = json.loads(s.golden_file("truck-loading").read_text())
    golden["passes"][0]["estimates"]["method_ii"]["payload"] += 10000.0  # a golden 10 t off (its tolerance: 5.9 t)
    s.golden_file("truck-loading").write_text(json.dumps(golden))
    assert _regress(tmp_path, mine, "--case", "truck-loading") == cli.EXIT_BREACHED
    capsys.readouterr()
    assert cli.main(["regress", str(mine), "--out", str(tmp_path / "out"), "--case", "truck-loading",
                     "--update"]) == cli.EXIT_OK
    out = capsys.readouterr().out
    assert "changed: truck-loading: pass 1 method_ii payload:" in out and "updated 1 golden(s)" in out
    assert _regress(tmp_path, mine, "--case", "truck-loading") == cli.EXIT_OK


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('name = "cycles"', 'name = "cycles"\ncolour = 1'), "suite.colour: unknown key"),
    (lambda t: t.replace('cycle = "../cycles/tight-spot.csv"', 'cycle = "../cycles/nope.csv"'),
     "cases.tight-spot: cycle"),
    (lambda t: t.replace('extends = "tight-spot"', 'extends = "tight-spot-exudyn"'), "comes back to"),
    (lambda t: t.replace('"operator.phase" = { time = 0.1, value = 0.0 }',
                         '"operator.phase" = { value = 0.0 }'), "compare.signals.operator.phase: a tube"),
    (lambda t: t.replace('"operator.phase" = {', '"plant.no_such" = {'), "plant.no_such is not recorded"),
    (lambda t: t.replace('plant = "ShovelPlantExudyn"\ndescription = "The main',
                         'plant = "ShovelPlantFlexible"\ndescription = "The main'), "plant: one of"),
    (lambda t: t.replace('stop_time = 90.0', 'stop_time = -1.0'), "stop_time: a positive number"),
    (lambda t: t.replace('"loadpin.mount_turn_time" = 0.0', '"loadpin.mount_turn_time" = "soon"'),
     "cases.pin-mounted-off"),
])
def test_a_broken_suite_is_one_line_before_any_run(tmp_path, capsys, edit, message):
    path = _copy_suite(tmp_path, edit)
    assert cli.main(["regress", str(path), "--out", str(tmp_path / "out")]) == cli.EXIT_ERROR
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_usage_errors_are_one_line_before_any_run(tmp_path, capsys):
    mine = _copy_suite(tmp_path)
    for args, message in (
            (["--update", "--set", "plant.dipper_mass=50500"], "--update with --set"),
            (["--case", "nope"], "--case nope: no such case"),
            (["--engines", "container,warp"], "--engines container,warp"),
            (["--set", "plant.dipper_mass=-1"], "--set: case truck-loading"),
            ([], "no golden result: run shovelsim regress with --update")):  # its cycles.golden is not copied
        assert cli.main(["regress", str(mine), "--out", str(tmp_path / "out"), *args]) == cli.EXIT_ERROR
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
        assert not (tmp_path / "out").exists()


def test_the_engines_cross_check_each_other(tmp_path):
    """--engines container,master,libcosim: the master's and libcosim's (an independent host's, on the SSP export)
    runs of a case compared with the container's, a testcase each."""
    out = tmp_path / "out"
    assert cli.main(["-q", "regress", str(SUITE), "--case", "brake-heavy", "--engines", "container,master,libcosim",
                     "--out", str(out)]) == cli.EXIT_OK
    classes = {c.get("classname") for c in ET.parse(out / "junit.xml").getroot().findall(".//testcase")}
    assert classes == {"cycles.brake-heavy", "cycles.brake-heavy@master", "cycles.brake-heavy@libcosim"}
    runs = {r["engine"]: r for r in (json.loads(p.read_text()) for p in out.glob("cases/*/result.json"))}
    assert set(runs) == {"container", "master", "libcosim"}
    for other in ("master", "libcosim"):
        for a, b in zip(runs["container"]["passes"], runs[other]["passes"]):  # README: within 0.1 % per pass
            for name, e in a["estimates"].items():
                if e["trusted"]:
                    assert b["estimates"][name]["payload"] == pytest.approx(e["payload"], rel=1e-3, abs=1.0)


def test_check_reads_a_suite_and_says_which_goldens_are_missing(tmp_path, capsys):
    assert cli.main(["check", str(SUITE)]) == cli.EXIT_OK
    assert "a suite of 18 cases (3 quick), every golden present" in capsys.readouterr().out
    assert cli.main(["check", str(_copy_suite(tmp_path))]) == cli.EXIT_OK
    assert "18 without a golden" in capsys.readouterr().out
