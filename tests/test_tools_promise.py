"""What the tools promise (docs/architecture.md): a user's data is never lost, bad values are refused before any
work in one line naming the file and the key, a refused step or a crash says why, and SIGINT and SIGTERM end a
run or a campaign the same way, leaving no child, staging or scratch folder."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shovelsim import cli, files
from shovelsim.sim import scenario
from shovelsim.studies import campaign
from shovelsim.paths import SCENARIOS

RIGID = SCENARIOS / "truck-loading.toml"
EXUDYN = SCENARIOS / "truck-loading-exudyn.toml"
SHOVELSIM = [sys.executable, "-m", "shovelsim.cli"]


def short_scenario(tmp_path: Path, stop_time: float = 3.0, base: Path = RIGID, extra: str = "") -> Path:
    path = tmp_path / "short.toml"
    path.write_text(f'extends = "{base}"\n[scenario]\nstop_time = {stop_time}\n{extra}')
    return path


def one_line_error(capsys, *names: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    for name in names:
        assert name in err, err
    return err


# ---- a user's folders and files ------------------------------------------------------------------

def test_run_refuses_a_folder_with_other_files_before_any_work(tmp_path, capsys):
    out = tmp_path / "d"
    (out / "sub").mkdir(parents=True)
    (out / "keep.txt").write_text("x")
    started = time.perf_counter()
    assert cli.main(["run", str(RIGID), "--out", str(out)]) == 1
    assert time.perf_counter() - started < 5.0  # refused before the run (which takes longer)
    one_line_error(capsys, "keep.txt", "--out")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "sub"] and (out / "keep.txt").read_text() == "x"


def test_run_replaces_its_own_earlier_run_and_keeps_a_link(tmp_path, capsys):
    sc = short_scenario(tmp_path)
    target = tmp_path / "runs" / "a"
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)  # dangling until the first run makes the folder
    assert cli.main(["run", str(sc), "--out", str(link)]) == 0
    assert link.is_symlink() and (target / "summary.json").is_file()
    assert json.loads((target / files.MARKER).read_text())["kind"] == "run"
    (target / "results.csv").write_text("stale")
    assert cli.main(["run", str(sc), "--out", str(link)]) == 0  # an earlier run's folder: replaced whole
    assert link.is_symlink() and (target / "results.csv").read_text() != "stale"
    assert oct(target.stat().st_mode & 0o777) != oct(0o700)  # an ordinary folder, not mkdtemp's private one
    assert not [p for p in target.parent.iterdir() if p.name.startswith(".")]  # no staging left beside it


def test_a_loop_of_links_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    assert cli.main(["run", str(RIGID), "--out", str(tmp_path / "a")]) == 1
    one_line_error(capsys, "symbolic links")


def test_a_failed_swap_says_where_the_finished_results_are(tmp_path, monkeypatch):
    staging = files.staging_beside(tmp_path / "out", tmp_path / "out")
    (staging / "summary.json").write_text("{}")
    real_rename = Path.rename

    def rename(self, target):
        if self == staging:
            raise OSError(errno.EPERM, "Operation not permitted")
        return real_rename(self, target)
    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(files.OutputError) as err:
        files.swap_in(staging, tmp_path / "out", tmp_path / "out")
    assert str(staging) in str(err.value) and (staging / "summary.json").is_file()


def test_an_export_that_fails_to_write_keeps_the_earlier_file(tmp_path):
    out = tmp_path / "old.ssp"
    out.write_bytes(b"the earlier export")
    script = ("import resource, sys; from shovelsim import cli; "
              "resource.setrlimit(resource.RLIMIT_FSIZE, (200 * 1024, 200 * 1024)); "
              f"sys.exit(cli.main(['export-ssp', {str(EXUDYN)!r}, {str(out)!r}]))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and "File too large" in done.stderr and "\n" not in done.stderr.strip()
    assert out.read_bytes() == b"the earlier export"
    assert [p.name for p in tmp_path.iterdir()] == ["old.ssp"]  # no temporary left


CAMPAIGN = f"""[campaign]
name = "t"
scenario = "{RIGID}"
runs = 2
seed = 1
stop_time = 24.0
[vary]
payload_kg = [60000.0, 80000.0]
"""


def test_a_campaign_folder_is_locked_while_a_campaign_runs_in_it(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "o"
    with files.FolderLock(out, "a campaign"):
        assert cli.main(["campaign", str(path), "--out", str(out)]) == 1
        one_line_error(capsys, "already running", str(os.getpid()))
        assert cli.main(["report", str(out)]) == 1  # nor is a report drawn over runs still coming
    assert not (out / "runs").exists()


@pytest.mark.parametrize("content, message", [
    ({"keep.txt": "x"}, "not a campaign's"),
    ({"campaign.json": json.dumps({"name": "other", "file": "f", "runs": []})}, "campaign 'other'"),
])
def test_a_campaign_refuses_a_folder_that_is_not_its_own(tmp_path, capsys, content, message):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "o"
    out.mkdir()
    for name, text in content.items():
        (out / name).write_text(text)
    assert cli.main(["campaign", str(path), "--out", str(out)]) == 1
    one_line_error(capsys, message)
    assert sorted(p.name for p in out.iterdir()) == sorted(content)


# ---- values refused at load, one line naming the file and the key ---------------------------------

@pytest.mark.parametrize("change, key", [
    (("payload_kg = [60000.0, 80000.0]", 'brake_in_swing = ["false"]'), "vary.brake_in_swing"),
    (("[60000.0, 80000.0]", "[-5.0]"), "vary.payload_kg"),
    (("[60000.0, 80000.0]", "[nan]"), "vary.payload_kg"),
    (("[60000.0, 80000.0]", '["heavy"]'), "vary.payload_kg"),
    (("[60000.0, 80000.0]", "[1e9]"), "vary.payload_kg"),
    (("[60000.0, 80000.0]", "{ min = 1.0, max = inf }"), "vary.payload_kg"),
    (("payload_kg = [60000.0, 80000.0]", "swing_deg = [720.0]"), "vary.swing_deg"),
    (("payload_kg = [60000.0, 80000.0]", "noise_rms = [-1.0]"), "vary.noise_rms"),
    (("payload_kg = [60000.0, 80000.0]", "noise_seed = [-1]"), "vary.noise_seed"),
    (("stop_time = 24.0", "stop_time = 24.0\npasses_per_run = 100"), "campaign.passes_per_run"),
    (("stop_time = 24.0", "stop_time = 24.0\npasses_per_truck = 0"), "campaign.passes_per_truck"),
    (("runs = 2", "runs = 1000000000000"), "campaign.runs"),
    (("seed = 1", "seed = -1"), "campaign.seed"),
    (("stop_time = 24.0", "stop_time = 1e308"), "campaign.stop_time"),
    (("stop_time = 24.0", "stop_time = " + "9" * 400), "campaign.stop_time"),
    (("[vary]", '[thresholds]\n"reported.pass_p95" = nan\n[vary]'), "thresholds.reported.pass_p95"),
    (("[vary]", '[thresholds]\n"reported.pass_p95" = -1.0\n[vary]'), "thresholds.reported.pass_p95"),
    (("[vary]", '[thresholds]\n"reported.coverage" = [90.0, inf]\n[vary]'), "thresholds.reported.coverage"),
])
def test_a_campaign_value_that_would_fail_every_run_is_refused_at_load(tmp_path, capsys, change, key):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.replace(*change))
    assert path.read_text() != CAMPAIGN
    assert cli.main(["campaign", str(path), "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, str(path), key)
    assert not (tmp_path / "o" / "runs").exists()


def test_bad_command_line_numbers_are_one_line(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    assert cli.main(["campaign", str(path), "--workers", "-1", "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "--workers")
    assert cli.main(["campaign", str(path), "--runs", "0", "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "--runs")


@pytest.mark.parametrize("text, key", [
    ("[scenario]\nstop_time = 1e308", "scenario.stop_time"),
    ("[scenario]\nstop_time = " + "1" * 400, "scenario.stop_time"),
    ("[scenario]\nbase_step = 1e-300", "base_step"),
    ("[scenario]\nrecord_interval = 500.0", "scenario.record_interval"),
    ("[fmus.plant]\nstep = nan", "fmus.plant.step"),
    ("[fmus.plant]\nstep = inf", "fmus.plant.step"),
    ("[fmus.loadpin.parameters]\nseed = " + "1" * 400, "fmus.loadpin.parameters.seed"),
    ("[fmus.loadpin.parameters]\nseed = -1", "fmus.loadpin.parameters.seed"),
])
def test_a_scenario_value_that_cannot_run_is_refused_at_load(tmp_path, capsys, text, key):
    path = tmp_path / "s.toml"
    path.write_text(f'extends = "{RIGID}"\n{text}\n')
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, str(path), key)
    assert not (tmp_path / "o").exists()


def test_a_required_input_is_connected_not_set(tmp_path, capsys):
    assert cli.main(["run", str(RIGID), "--set", "plant.hoist_torque=0", "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "--set plant.hoist_torque", "must be connected")


def test_a_long_chain_of_extends_is_one_line(tmp_path, capsys):
    for k in range(60):
        (tmp_path / f"e{k}.toml").write_text(f'extends = "e{k + 1}.toml"\n')
    (tmp_path / "e60.toml").write_text(f'extends = "{RIGID}"\n')
    assert cli.main(["run", str(tmp_path / "e0.toml"), "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "a chain of more than")


def test_a_relative_fmu_path_is_relative_to_the_file_that_names_it(tmp_path):
    from shovelsim.paths import fmu_path
    base_dir = tmp_path / "base"
    base_dir.mkdir()
    (base_dir / "Plant.fmu").write_bytes(fmu_path("ShovelPlantRigid").read_bytes())
    (base_dir / "base.toml").write_text(f'extends = "{RIGID}"\n[fmus.plant]\nfmu = "Plant.fmu"\n')
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "child.toml").write_text('extends = "../base/base.toml"\n[scenario]\nstop_time = 1.0\n')
    sc = scenario.load(other / "child.toml")
    assert sc.fmus["plant"].path == (base_dir / "Plant.fmu").resolve()


def test_the_operator_refuses_a_payload_no_dipper_holds_and_the_reason_reaches_the_user(tmp_path, capsys):
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,1e9,6.0,150000.0,90.0,0,2.5,1\n")
    assert cli.main(["run", str(RIGID), "--set", f"operator.cycle_file={json.dumps(str(cycle))}",
                     "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "payload_limit", "cycle.csv:2")
    cycle.write_text(cycle.read_text().replace("1e9", "nan"))
    assert cli.main(["run", str(RIGID), "--set", f"operator.cycle_file={json.dumps(str(cycle))}",
                     "--out", str(tmp_path / "o")]) == 1
    one_line_error(capsys, "finite numbers", "cycle.csv:2")


def test_report_refuses_folders_it_cannot_read(tmp_path, capsys):
    folder = tmp_path / "f"
    (folder / "runs" / "0000-a").mkdir(parents=True)
    (folder / "campaign.json").write_text(json.dumps({"name": "t", "runs": [{"id": "0000-a"}]}))
    assert cli.main(["report", str(folder)]) == 1
    one_line_error(capsys, "campaign.json", "a name, a file and runs")
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    (folder / "campaign.json").write_text(json.dumps({"name": "t", "file": str(path), "runs": [{"id": "0000-a"}]}))
    (folder / "runs" / "0000-a" / "result.json").write_text("{}")  # not a run's result: as if not run
    assert campaign.read_result(folder / "runs" / "0000-a") is None
    assert cli.main(["report", str(folder)]) == 1
    assert "no finished run" in capsys.readouterr().err
    assert cli.main(["report", str(folder), "--baseline", str(folder)]) == 1
    one_line_error(capsys, "--baseline", "no finished run")


# ---- errors that say why --------------------------------------------------------------------------

def test_an_exudyn_solver_failure_says_why_in_both_engines(tmp_path, capsys):
    sc = short_scenario(tmp_path, 3.0, EXUDYN)
    for engine in ("container", "master"):
        assert cli.main(["run", str(sc), "--set", "plant.rope_stiffness=1e30", "--engine", engine,
                         "--out", str(tmp_path / engine)]) == 1
        err = capsys.readouterr().err
        assert "Exudyn solver failed" in err and "did not converge" in err, err
        assert not (tmp_path / engine).exists()


# ---- signals --------------------------------------------------------------------------------------

def _start(args: list[str], tmp_path: Path) -> subprocess.Popen:
    """A shovelsim command in a session of its own, its scratch folders in tmp_path/tmp, SIGINT as a terminal
    gives it (not ignored, as it is for a background job)."""
    scratch = tmp_path / "tmp"
    scratch.mkdir(exist_ok=True)
    return subprocess.Popen(SHOVELSIM + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(scratch)}, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _descendants(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout.split()
    children: dict[int, list[int]] = {}
    for child, parent in zip(map(int, out[::2]), map(int, out[1::2])):
        children.setdefault(parent, []).append(child)
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _is_container_child(pid: int) -> bool:
    """Whether process pid is the container engine's child (its program imports fmpy: shovelsim.sim.engine)."""
    try:
        return b"import fmpy" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def _wait_for(condition, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(state) and not state.startswith("Z")


@pytest.mark.parametrize("number, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_ends_a_run_leaving_nothing_behind(tmp_path, number, code):
    out = tmp_path / "out"
    process = _start(["run", str(EXUDYN), "--out", str(out)], tmp_path)
    _wait_for(lambda: any(_is_container_child(c) for c in _descendants(process.pid)))  # the run is under way
    children = _descendants(process.pid)  # the container's child and the plots' workers
    time.sleep(1.0)
    os.killpg(process.pid, number) if number == signal.SIGINT else process.send_signal(number)
    _, err = process.communicate(timeout=30)
    assert process.returncode == code, err
    assert "interrupted" in err and "nothing written" in err
    _wait_for(lambda: not any(_alive(c) for c in children), 10.0)
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    assert list((tmp_path / "tmp").iterdir()) == []  # no scratch folder of the run or of its child


SIGNAL_CAMPAIGN = f"""[campaign]
name = "s"
scenario = "{EXUDYN}"
runs = 6
seed = 1
passes_per_run = 1
[vary]
payload_kg = {{ min = 50000, max = 100000 }}
"""


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_a_signal_ends_a_campaign_and_its_workers(tmp_path, how):
    path = tmp_path / "c.toml"
    path.write_text(SIGNAL_CAMPAIGN)
    out = tmp_path / "o"
    process = _start(["campaign", str(path), "--out", str(out), "--workers", "2"], tmp_path)
    runs = out / "runs"
    _wait_for(lambda: runs.is_dir() and len([r for r in runs.iterdir() if (r / campaign.RUNNING).exists()]) == 2)
    workers = _descendants(process.pid)
    if how == "SIGINT":
        os.killpg(process.pid, signal.SIGINT)
    else:
        process.send_signal(getattr(signal, how))
    _, err = process.communicate(timeout=30)
    _wait_for(lambda: not any(_alive(w) for w in workers), 10.0)  # after kill -9 too: they watch their parent
    if how != "SIGKILL":
        assert process.returncode == {"SIGTERM": 143, "SIGINT": 130}[how], err
        assert "runs are finished and kept" in err
        started = [r for r in runs.iterdir()]
        assert len(started) <= 2 + sum((r / "result.json").exists() for r in started)  # no queued run started
        assert not [r for r in started if (r / campaign.RUNNING).exists()]
    left = [p.name for p in (tmp_path / "tmp").iterdir()]
    # after kill -9 only multiprocessing's own folder of the dead process (its fork server's socket) can stay
    assert left == [] or how == "SIGKILL" and all(name.startswith("pymp-") for name in left), left


def test_ctrl_c_ends_a_regression_suite_keeping_its_finished_cases(tmp_path):
    """Ctrl-C mid-suite: exit 130, the running cases ended (no marker left, no worker alive), what finished kept."""
    out = tmp_path / "o"
    process = _start(["regress", str(SCENARIOS / "suites" / "cycles.toml"), "--out", str(out), "--workers", "2",
                      "--case", "truck-loading-exudyn", "--case", "tight-spot-exudyn", "--case", "long-swing-exudyn"],
                     tmp_path)
    cases = out / "cases"
    _wait_for(lambda: cases.is_dir() and len([c for c in cases.iterdir() if (c / campaign.RUNNING).exists()]) == 2)
    workers = _descendants(process.pid)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=30)
    _wait_for(lambda: not any(_alive(w) for w in workers), 10.0)
    assert process.returncode == 130, err
    assert "finished cases are kept in the output folder; run the same command again to resume" in err
    assert not [c for c in cases.iterdir() if (c / campaign.RUNNING).exists()]
    assert not (out / "report.html").exists()  # no verdict from a suite that did not finish


def test_a_truncated_fmu_binary_is_refused_before_it_is_loaded(tmp_path, capsys):
    import zipfile
    from shovelsim.paths import fmu_path
    broken = tmp_path / "LoadPinSensor.fmu"
    with zipfile.ZipFile(fmu_path("LoadPinSensor")) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, data[:len(data) // 2] if item.filename.endswith(".so") else data)
    sc = short_scenario(tmp_path, extra=f'[fmus.loadpin]\nfmu = "{broken}"\n')
    for engine in ("master", "container"):  # loading it would kill the master's process with SIGBUS
        assert cli.main(["run", str(sc), "--engine", engine, "--out", str(tmp_path / "o")]) == 1
        one_line_error(capsys, "fmus.loadpin.fmu", "is truncated")


def test_a_worker_that_crashes_costs_only_its_own_run(tmp_path):
    """SIGSEGV to a worker mid-run, as a crash in an FMU's native code: the run is run again alone; when it dies
    again it gets error.txt naming the signal; every other run finishes and the report is written."""
    path = tmp_path / "c.toml"
    path.write_text(SIGNAL_CAMPAIGN)
    out = tmp_path / "o"
    process = _start(["campaign", str(path), "--out", str(out), "--workers", "2"], tmp_path)
    runs = out / "runs"

    def running() -> list[Path]:
        return [r for r in runs.iterdir() if (r / campaign.RUNNING).exists()] if runs.is_dir() else []

    def pid_of(run: Path) -> int | None:
        try:
            return int((run / campaign.RUNNING).read_text())
        except (OSError, ValueError):
            return None
    _wait_for(lambda: running())
    first = running()[0]
    crashed = pid_of(first)
    os.kill(crashed, signal.SIGSEGV)
    # run again, alone, by a new worker: its pid in the run's marker
    _wait_for(lambda: pid_of(first) not in (None, crashed) and _alive(pid_of(first)), 120.0)
    assert len([r for r in running() if pid_of(r) and _alive(pid_of(r))]) == 1
    os.kill(pid_of(first), signal.SIGSEGV)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 1, err  # a run failed
    assert "killed by SIGSEGV" in (first / "error.txt").read_text()
    others = [r for r in runs.iterdir() if r != first]
    assert len(others) == 5 and all((r / "result.json").is_file() for r in others)
    report = json.loads((out / "report.json").read_text())
    assert report["runs"] == 5 and len(report["failed_runs"]) == 1
