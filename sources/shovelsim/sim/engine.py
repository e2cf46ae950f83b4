"""Run a scenario with one of three engines; each gives a master.Result with the same record.

- ``container`` (the default wherever it can): the scenario as one FMU container (shovelsim.sim.export_fmu:
  the base-step FMUs nested in a container of the slower ones, the exchange in C), stepped by fmpy at the
  slower rate in a process of its own, recorded at the scenario's record interval. The container is built
  once per scenario structure (FMU binaries, wiring, which parameters are set, the record) and cached
  under build/containers/; the parameters' values are set on it at each run.
- ``master``: the Python master (shovelsim.sim.master), every base tick visible from Python: for debugging,
  and for what a container cannot hold (FMUs at more than two rates, a record interval off the container's
  step). The Exudyn plant (a Python FMU) is contained like the others: the container runs in a Python
  process, and no Python runs inside the plant's solver step.

- ``libcosim``: the scenario's SSP export in libcosim (shovelsim.sim.libcosim_child), an independent host with its
  own master algorithm, for cross-checks (``shovelsim regress --engines container,libcosim``); its record's first
  instant holds the values after the first base step (libcosim shows none before).

``auto`` takes the container where the scenario can be contained and the master otherwise. The two
engines exchange the same way (a slower FMU's outputs held to its next communication point), so their
records agree to the rounding of the FMUs' own arithmetic: per-pass estimates within 0.1 % (tests).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shovelsim.sim import export_fmu
from shovelsim.sim import master
from shovelsim.sim.fmu import FMU_LOG, LOG_LEVELS
from shovelsim.errors import exit_reason
from shovelsim.paths import BUILD
from shovelsim.sim.scenario import Scenario, ScenarioError

ENGINES = ("auto", "container", "master", "libcosim")
CONTAINERS = BUILD / "containers"
KEEP_CONTAINERS = 20

# The container's run, in a child process: a C host's failure must not take the caller along, and the
# container's embedded FMUs must not meet FMUs the caller has loaded itself. The loop is fmpy's simulate_fmu's
# for a co-simulation FMU without inputs (communication points k * interval, the record at each), on fmpy's
# FMU2Slave, but reads the record with one getReal/getInteger/getBoolean a type straight into the record's row,
# where simulate_fmu's recorder builds the value references' array and a Python tuple of the values at every point
# (most of the host's time: 0.28 M instructions a 10 ms point with the truck-loading scenario's 110 variables).
# The loop calls doStep and the getters as plain C function pointers with plain numbers and addresses, not through
# fmpy's per-call wrappers (their status is checked here), so Python adds little to each step.
# It writes the record and the seconds from the initialization to the last step (libcosim's simulate_until's span).
_CHILD = """
import ctypes, json, os, shutil, signal, sys, time
signal.signal(signal.SIGTERM, lambda number, frame: sys.exit(143))  # its parent gone, or ended: clean up first
# Ctrl-C reaches the whole process group: the parent decides (it ends this child with SIGTERM), as a campaign's
# workers do; a child dying of it would fail its run, and the worker would take the next queued one
signal.signal(signal.SIGINT, signal.SIG_IGN)
import numpy as np
import fmpy
from fmpy import fmi2
from fmpy.simulation import apply_start_values, settable_in_initialization_mode, settable_in_instantiated
job = json.loads(sys.argv[1])
PROGRESS_INTERVAL = 0.5  # [s] of wall time between progress lines
errors = []  # what the contained FMUs logged at error level ("operator.fmu: ..."), less the container's banner:
# the first is the cause (a nested FMU's own reason), those after it the containers passing the failure up


def log(env, instance, status, category, message):
    text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
    if status >= 3 and not text.endswith("Solver configure...."):
        errors.append(" ".join(text.split()))  # one line: a message may end in a table's row and its newline
    if job["verbose"]:  # for the parent's log (shovelsim -v), one line each
        print(job["log_prefix"] + str(status) + " " + " ".join(text.split()), file=sys.stderr, flush=True)


KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}
DTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}  # fmi2Real, fmi2Integer, fmi2Boolean


def c_function(fmu, name, *argtypes):  # the FMU's FMI function as a plain C function pointer (an fmi2Status)
    address = ctypes.cast(getattr(fmu.dll, name), ctypes.c_void_p).value
    return ctypes.CFUNCTYPE(ctypes.c_int, *argtypes)(address)


def checked(name, status):
    if status > fmi2.fmi2Warning:
        raise Exception(f"{name} failed with status {status}")


unzipdir = None
try:
    md = fmpy.read_model_description(job["fmu"])
    unzipdir = fmpy.extract(job["fmu"], job.get("unzipdir"))  # inside the parent's scratch folder, which it removes
    fmu = fmpy.instantiate_fmu(unzipdir, md, fmi_type="CoSimulation", logger=log)
    started = time.perf_counter()
    fmu.setupExperiment(startTime=0.0)
    start_values = apply_start_values(fmu, md, dict(job["start_values"]), settable=settable_in_instantiated)
    fmu.enterInitializationMode()
    start_values = apply_start_values(fmu, md, start_values, settable=settable_in_initialization_mode)
    fmu.exitInitializationMode()
    if start_values:
        raise Exception("the start values of " + ", ".join(start_values) + " could not be set")
    variables = {v.name: v for v in md.modelVariables}
    points = int(round(job["stop_time"] / job["interval"]))
    address, size = ctypes.c_void_p, ctypes.c_size_t
    component = fmu.component
    do_step = c_function(fmu, "fmi2DoStep", address, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    records = []  # a type's (names, record: a row a point)
    reads = []  # a type's (getter, its name, value references' address, count, row 0's address, a row's bytes)
    for kind in ("Real", "Integer", "Boolean"):
        names = [name for name in job["names"] if KIND[variables[name].type] == kind]
        if names:
            vrs = np.array([variables[name].valueReference for name in names], dtype=np.uint32)
            record = np.empty((points + 1, len(names)), dtype=DTYPE[kind])
            records.append((names, record, vrs))  # vrs: kept alive for its address
            reads.append((c_function(fmu, "fmi2Get" + kind, address, address, size, address), "fmi2Get" + kind,
                          vrs.ctypes.data, len(names), record.ctypes.data, record.strides[0]))

    def sample(row):
        for getter, name, vrs, count, row0, row_size in reads:
            checked(name, getter(component, vrs, count, row0 + row * row_size))

    sample(0)
    report_at = time.perf_counter() + PROGRESS_INTERVAL if job["progress"] else float("inf")
    for k in range(points):
        t, next_point = k * job["interval"], (k + 1) * job["interval"]
        checked("fmi2DoStep", do_step(component, t, next_point - t, fmi2.fmi2True))
        sample(k + 1)
        if time.perf_counter() >= report_at or (k + 1 == points and job["progress"]):  # the points done, for
            print(k + 1, flush=True)                                                   # the parent's progress bar
            report_at += PROGRESS_INTERVAL
    seconds = time.perf_counter() - started
    if job["inject_crash"] == "before_record":  # tests only: a crash at the run's end
        os.kill(os.getpid(), signal.SIGABRT)
    # the record, whole, before the FMUs are released (renamed into place: a crash while releasing them leaves it
    # complete or absent, never half written)
    part = job["out"] + ".part.npz"
    np.savez(part, time=np.arange(points + 1) * job["interval"], seconds=seconds,
             **{name: record[:, i].astype(float) for names, record, _ in records for i, name in enumerate(names)})
    os.replace(part, job["out"])
    if job["inject_crash"] == "after_record":  # tests only: a crash releasing the FMUs
        os.kill(os.getpid(), signal.SIGABRT)
    fmu.terminate()
    fmu.freeInstance()
except Exception as err:
    sys.exit(f"{errors[0] + ' (' if errors else ''}{err}{')' if errors else ''}")
finally:
    if unzipdir:
        shutil.rmtree(unzipdir, ignore_errors=True)
"""


def why_not_container(sc: Scenario) -> str | None:
    """Why the container engine cannot run the scenario, or None when it can."""
    reason = export_fmu.containable(sc)
    if reason:
        return reason
    slow = max(s.step for s in sc.fmus.values())
    for name, value in (("record_interval", sc.record_interval), ("stop_time", sc.stop_time)):
        if abs(value / slow - round(value / slow)) > 1e-9 or round(value / slow) < 1:
            return f"{name} = {value:g} s is not a multiple of the container's step, {slow:g} s"
    return _recorded_inputs_reason(sc)


def choose(sc: Scenario, engine: str = "auto") -> str:
    """The engine that runs the scenario: "container" or "master"; ScenarioError if "container" cannot."""
    if engine not in ENGINES:
        raise ScenarioError(f"engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if engine in ("master", "libcosim"):
        return engine
    reason = why_not_container(sc)
    if reason is None:
        return "container"
    if engine == "container":
        raise ScenarioError(f"{sc.path}: the container engine cannot run it: {reason} (use --engine master)")
    return "master"


def run(sc: Scenario, engine: str = "auto", progress: bool | None = None) -> master.Result:
    """Run the scenario to its stop time with the chosen engine (see choose); progress: a progress bar (None: for
    runs longer than 5 s of simulated time, as the master shows it)."""
    chosen = choose(sc, engine)
    if chosen == "master":
        return master.run(sc, progress=progress)
    if chosen == "libcosim":
        return run_libcosim(sc)
    return run_container(sc, progress=progress)


def run_libcosim(sc: Scenario) -> master.Result:
    """Run the scenario's SSP export in libcosim (shovelsim.sim.libcosim_child, a process of its own): an
    independent host's record, for cross-checks; a failure is a ScenarioError."""
    from shovelsim.sim import ssp
    from shovelsim.sim.fmu import kind
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="shovelsim-libcosim-run-") as folder, \
            tempfile.TemporaryFile("w+") as errors:
        out = Path(folder) / "record.npz"
        job = {"ssp": str(ssp.export(sc, Path(folder) / "system.ssp")), "stop_time": sc.stop_time,
               "base_step": sc.base_step, "interval": sc.record_interval, "out": str(out),
               "record": [[i, v, kind(sc.fmus[i].variables[v])] for i, v in sc.record]}
        (Path(folder) / "job.json").write_text(json.dumps(job))
        child = subprocess.Popen([sys.executable, "-m", "shovelsim.sim.libcosim_child", str(Path(folder) / "job.json")],
                                 stdout=subprocess.DEVNULL, stderr=errors, text=True, preexec_fn=_die_with_parent)
        _wait(child, sc, "libcosim's run")
        errors.seek(0)
        stderr = errors.read()
        if child.returncode != 0 or not out.exists():
            raise ScenarioError(f"{sc.path}: libcosim's run failed ({exit_reason(child.returncode)}): "
                                f"{_child_reason(stderr)}")
        with np.load(out) as data:
            record = data["record"]
    columns = {f"{i}.{v}": record[:, k] for k, (i, v) in enumerate(sc.record)}
    return master.Result(sc, np.arange(len(record)) * sc.record_interval, columns, time.perf_counter() - started)


def _structure_key(sc: Scenario) -> str:
    """What the container depends on: the FMU binaries, steps, wiring, the parameters set (names), the record."""
    doc = {
        "fmus": {n: [hashlib.sha256(s.path.read_bytes()).hexdigest(), s.step, sorted(s.parameters)]
                 for n, s in sc.fmus.items()},
        "base_step": sc.base_step,
        "connections": [[c.source, c.output, c.target, c.input] for c in sc.connections],
        "record": [list(r) for r in sc.record],
        "export": hashlib.sha256(Path(export_fmu.__file__).read_bytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def container_for(sc: Scenario) -> Path:
    """The scenario's FMU container, built on first use (atomically: parallel runs may ask at once)."""
    path = CONTAINERS / f"{sc.name}-{_structure_key(sc)}.fmu"
    if not path.exists():
        CONTAINERS.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="container-", dir=CONTAINERS) as folder:
            built = export_fmu.export(sc, Path(folder) / path.name)
            os.replace(built, path)
        for old in sorted(CONTAINERS.glob("*.fmu"), key=_modified)[:-KEEP_CONTAINERS]:
            old.unlink(missing_ok=True)  # the oldest, beyond what a few campaigns in turn use
    return path


def _modified(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:  # removed meanwhile by a parallel run
        return float("inf")


def _start_values(sc: Scenario) -> dict:
    """Every parameter the scenario sets, by the container's name for it."""
    values = {}
    for name, spec in sc.fmus.items():
        for parameter, value in spec.parameters.items():
            if spec.variables[parameter].causality == "parameter":
                values[f"{name}.{parameter}"] = value
    return values


def _die_with_parent() -> None:
    """In the container's child, before it runs: SIGTERM once its parent is gone (Linux's PR_SET_PDEATHSIG), so
    that no child outlives a killed run."""
    import ctypes
    import signal
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: the parent's own cleanup still kills the child
        pass


def _end(child: subprocess.Popen, grace: float = 5.0) -> None:
    """End the container's child: SIGTERM (it removes its scratch folder), SIGKILL after ``grace`` s."""
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _wait(child: subprocess.Popen, sc: Scenario, what: str) -> None:
    """Wait for a run's child: a ScenarioError when it outlasts 20x the stop time (at least 10 min); a signal here
    (Ctrl-C, SIGTERM: Terminated) ends the child, cleaning up, first."""
    limit = max(600.0, 20.0 * sc.stop_time)
    try:
        child.wait(timeout=limit)
    except subprocess.TimeoutExpired as err:
        _end(child)
        raise ScenarioError(f"{sc.path}: {what} did not end within {limit:.0f} s") from err
    except BaseException:
        _end(child)
        raise


def _follow_progress(child: subprocess.Popen, sc: Scenario, show: bool) -> threading.Thread:
    """A thread that reads the child's progress lines (record points done) into a progress bar over the
    simulated time, as the master engine shows one; it ends with the child's stdout."""
    def follow():
        if not show:  # no bar at all: even a disabled one takes a multiprocessing lock, which a killed worker leaks
            for _ in child.stdout:
                pass
            return
        with tqdm(total=sc.stop_time, desc=sc.name, unit="s", leave=False, mininterval=0.5,
                  bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]") as bar:
            for line in child.stdout:
                if line.strip().isdigit():
                    bar.update(min(int(line) * sc.record_interval, sc.stop_time) - bar.n)
            bar.refresh()  # the last state, which the bar's rate limit may not have drawn
    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    return thread


FMU_REPORT = re.compile(r"^fmi[23] \w+: ")  # "fmi2 ShovelPlantExudyn: fmi2DoStep: ...": plant_fmu.report


def _child_reason(stderr: str) -> str:
    """The container child's reason: its exit line (the first FMU error with the failing call), else the last
    line that is not a traceback's frame; Python's own crash report says which library when it names one."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    if not lines:
        return "no message (the FMU's library crashed, or the process was killed)"
    for line in lines:
        if "cannot open shared object" in line or "Failed to load" in line or "undefined symbol" in line:
            return line
    frames = ("File ", "Traceback", "^", "~")
    meaningful = [line for line in lines if not line.startswith(frames)]
    last = (meaningful or lines)[-1][:2000]
    own = [line for line in lines if FMU_REPORT.match(line)]  # a Python FMU's reason (it logs to stderr as well)
    return f"{own[0]} ({last})" if own and own[0] not in last else last


FMU_LOG_PREFIX = "fmu-log "  # a line of the child's stderr that is a contained FMU's message (with -v)
_INJECT_CRASH = None  # tests only: "before_record" or "after_record", where the container's child aborts


def run_container(sc: Scenario, progress: bool | None = None) -> master.Result:
    """Run the scenario as its FMU container in a child process; a failure is a ScenarioError. progress: as run's."""
    fmu = container_for(sc)
    recorded = {f"{i}.{v}": "{}.{}".format(*export_fmu.recorded_port(sc, i, v)) for i, v in sc.record}
    names = list(dict.fromkeys(recorded.values()))  # the container's ports
    show = progress if progress is not None else sc.stop_time > 5.0
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="shovelsim-run-") as folder, tempfile.TemporaryFile("w+") as errors:
        out = Path(folder) / "record.npz"
        job = {"fmu": str(fmu), "stop_time": sc.stop_time, "step": max(s.step for s in sc.fmus.values()),
               "interval": sc.record_interval, "names": names, "start_values": _start_values(sc), "out": str(out),
               "unzipdir": str(Path(folder) / "fmu"), "progress": show,
               "verbose": FMU_LOG.isEnabledFor(logging.INFO), "log_prefix": FMU_LOG_PREFIX,
               "inject_crash": _INJECT_CRASH}
        # stderr to a file, stdout (progress lines) read as they come: neither pipe can fill and block the child
        child = subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(job)], stdout=subprocess.PIPE,
                                 stderr=errors, text=True, preexec_fn=_die_with_parent)
        follower = _follow_progress(child, sc, show)
        try:
            _wait(child, sc, "the FMU container's run")
        finally:
            follower.join(timeout=5.0)
            child.stdout.close()
        errors.seek(0)
        stderr = errors.read()
        _replay_fmu_log(stderr, fmu.stem)
        if child.returncode < 0 and out.exists():
            # killed by a signal after its record was whole: while releasing the FMUs (a heap corruption seen there
            # now and then with the Exudyn plant, not root-caused); the run itself ended
            print(f"warning: {sc.path}: the FMU container's child died after the run's end, releasing the FMUs "
                  f"({exit_reason(child.returncode)}: {_child_reason(stderr)}); its record is complete and used",
                  file=sys.stderr)
        elif child.returncode != 0 or not out.exists():
            raise ScenarioError(f"{sc.path}: the FMU container's run failed ({exit_reason(child.returncode)}): "
                                f"{_child_reason(stderr)}")
        with np.load(out) as data:
            record = {key: data[key] for key in data.files}
    wall = time.perf_counter() - started
    expected = int(round(sc.stop_time / sc.record_interval)) + 1
    if len(record["time"]) != expected:
        raise ScenarioError(f"{sc.path}: the FMU container recorded {len(record['time'])} instants, not {expected}")
    return master.Result(sc, np.arange(expected) * sc.record_interval,
                         {name: _held(record[port]) if port != name else record[port] for name, port in recorded.items()},
                         wall)


def _replay_fmu_log(stderr: str, container: str) -> None:
    """The contained FMUs' messages the child logged (with -v) into this process's FMU log."""
    for line in stderr.splitlines():
        if line.startswith(FMU_LOG_PREFIX):
            status, _, text = line[len(FMU_LOG_PREFIX):].partition(" ")
            level = LOG_LEVELS[int(status)] if status.isdigit() and int(status) < len(LOG_LEVELS) else logging.ERROR
            FMU_LOG.log(level, "%s: %s", container, text)


def _held(source: np.ndarray) -> np.ndarray:
    """A recorded input from the output that feeds it: at each instant what the input held over the step before it,
    the source's value one record instant (one step: _recorded_inputs_reason) earlier; at the start its first value."""
    return np.concatenate([source[:1], source[:-1]])


def _recorded_inputs_reason(sc: Scenario) -> str | None:
    """The container records an input by its source a record instant earlier, which is the value it held only when
    the record interval is the container's step: why not, otherwise (the master records any)."""
    step = max(s.step for s in sc.fmus.values())
    inputs = [f"{i}.{v}" for i, v in sc.record if export_fmu.recorded_port(sc, i, v) != (i, v)]
    if inputs and abs(sc.record_interval - step) > 1e-9 * step:
        return (f"it records an input ({', '.join(inputs[:3])}{' ...' if len(inputs) > 3 else ''}) only with "
                f"record_interval = its step, {step:g} s, not {sc.record_interval:g} s")
    return None
