"""Benchmarks (``make bench``): ratios and costs, never pass/fail.

PayloadEstimator: wall time of one 10 ms sample for n = 8..128 filters, as a real-time factor at
100 Hz (the cost per filter should stay flat: linear in n).

PayloadEstimator against shovelsim.machine.estimator_reference, the same filter step in numpy (the test oracle),
one sample of a 64-filter bank each, in the same run.

Closed loop: the truck-loading scenarios' real-time factor per plant, where the wall time goes and
each FMU's cost per doStep. Engines: the same rigid scenario in the same run under the Python master,
as one FMU container (``shovelsim export-fmu``, stepped by fmpy) and as SSP in libcosim, as ratios; each FMU's
cost per doStep inside the container (the container engine's profiling counters), and from their sum the most any
engine could reach against libcosim: one that cost nothing of its own beyond the FMUs' steps.
Campaign: single-pass runs per minute per core. The main job end to end (``shovelsim -q run``, a process from start
to exit: rigid with and without its plots, and Exudyn) against libcosim on the rigid SSP export in the same round.
The last table collects every figure.

Every figure is measured in each of ROUNDS rounds, one after the other over the run, and reported as its
fastest: this host's speed varies up to 2x for tens of seconds at a time, which a single measurement (or a
median within one) takes for the code's. The numpy reference and the campaign are measured once.

LoadPinProcessor: cost per sample [us] for both solvers, Newton iterations (median, max) over
random points of the working range, and the cost as a fraction of the 10 ms profibus period.
Each doStep spans 100 sample periods with the input held, so the C work dominates the fmpy
call overhead; the figure still includes that overhead, so it is an upper bound.
"""

from __future__ import annotations

import math
import time

import numpy as np

from shovelsim.paths import fmu_path
from shovelsim.sim.fmu import Fmu
from shovelsim.studies.loadpin_chain import pin_force

SAMPLES_PER_STEP = 100
POINTS = 300


def _points(seed: int = 1):
    rng = np.random.default_rng(seed)
    tension = rng.uniform(0.5e6, 5.0e6, POINTS)
    alpha = np.radians(rng.uniform(45.0, 90.0, POINTS))
    return pin_force(tension, alpha)


def processor_cost(solver: int) -> dict:
    fx, fy = _points()
    with Fmu(fmu_path("LoadPinSensor", 2), parameters={"noise_rms": 0.0}) as sensor, \
            Fmu(fmu_path("LoadPinProcessor", 2), parameters={"solver": solver}) as proc:
        ts = proc.get("sample_period")
        vms = []
        for x, y in zip(fx, fy):
            sensor.set(force_x=float(x), force_y=float(y))
            sensor.step(1e-3)
            vms.append(sensor.get("Vm_x", "Vm_y"))
        iterations, elapsed = [], 0.0
        for vx, vy in vms:
            proc.set(Vm_x=vx, Vm_y=vy)
            t0 = time.perf_counter()
            proc.step(SAMPLES_PER_STEP * ts)
            elapsed += time.perf_counter() - t0
            iterations.append(proc.get("iterations"))
    per_sample = elapsed / (len(vms) * SAMPLES_PER_STEP)
    return {"solver": solver, "us_per_sample": per_sample * 1e6, "fraction_of_period": per_sample / 0.01,
            "iterations_median": float(np.median(iterations)), "iterations_max": int(np.max(iterations))}


def closed_loop_real_time_factor(scenario_file: str = "truck-loading.toml", stop_time: float = 30.0) -> dict:
    """A truck-loading scenario for stop_time: simulated seconds per wall second, and where the time goes."""
    from shovelsim.sim import master
    from shovelsim.sim import scenario
    sc = scenario.load(scenario.default_scenario().parent / scenario_file)
    sc.stop_time = stop_time
    result = master.run(sc, progress=False)
    return {"plant": sc.fmus[sc.role("plant")].path.stem, "fmus": len(sc.fmus), "stop_time": stop_time,
            "wall_time": result.wall_time, "real_time_factor": stop_time / result.wall_time,
            "step_time": result.step_time}


def plant_cost(name: str, stop_time: float = 10.0, payload: float = 60000.0) -> float:
    """Wall time [s] of one 1 ms doStep of a plant FMU alone (fmpy), the median over stop_time of hoisting about
    the holding torque, swinging to and fro and crowding, the brake released, its outputs read after each step:
    the plants side by side on the same inputs, without the other FMUs and the master between their steps (in
    the closed loop they evict the plant's code and data from the caches)."""
    from shovelsim.machine import shovel_model_generated as model
    from shovelsim.plants import exudyn_parameters, exudyn_plant
    p = exudyn_parameters.exudyn_parameters({"payload_start": payload})
    holding = exudyn_plant.start_state(p, model)["start_tension"] / p["hoist_ratio"]
    with Fmu(fmu_path(name, 2)) as plant:
        outputs = [v.valueReference for v in plant.model_description.modelVariables
                   if v.causality == "output" and v.type == "Real"]
        plant.set(payload_mass=payload, hoist_brake=False, crowd_torque=1e3)
        elapsed = []
        for k in range(int(round(stop_time / 1e-3))):
            t = k * 1e-3
            plant.set(hoist_torque=holding * (1.0 + 0.05 * math.sin(math.pi * t)),
                      swing_torque=3e4 * math.sin(0.4 * math.pi * t))
            t0 = time.perf_counter()
            plant.step(1e-3)
            elapsed.append(time.perf_counter() - t0)
            plant.get_values("Real", outputs)
    return float(np.median(elapsed))


def estimator_cost(n_filters: int, samples: int = 200, method: int = 3, covariance_groups: int = 0) -> dict:
    """Wall time of one estimator sample with n filters (the median over samples), inside a loaded swing (the bank
    running), with covariance_groups covariances (the estimator's parameter; n_filters: every filter its own; 0 its
    default)."""
    import math
    from shovelsim.machine import kinematics
    from shovelsim import machine
    p = machine.model_parameters()
    v = machine.load()
    k, counts = v["hoist.rope_force_per_torque"], v["sensors.resolver_counts"]
    with Fmu(fmu_path("PayloadEstimator", 2), parameters={"n_filters": n_filters, "method": method,
                                                                   "covariance_groups": covariance_groups}) as est:
        def feed(i):
            q = (0.3 + 0.002 * i, 0.25, 10.5)
            psi = kinematics.motors_from_q(p, q, k)
            est.set(swing_resolver=int(psi[0] / (2 * math.pi) * counts), crowd_resolver=int(psi[1] / (2 * math.pi) * counts),
                    hoist_resolver=int(psi[2] / (2 * math.pi) * counts), swing_speed=0.2 * p["swing_ratio"],
                    swing_current=1200.0, crowd_current=300.0, hoist_current=1800.0, rope_tension=1.7e6)
        feed(0)
        est.step(0.01)  # the swing starts, the bank resets
        elapsed = []
        for i in range(1, samples + 1):
            feed(i)
            t0 = time.perf_counter()
            est.step(0.01)
            elapsed.append(time.perf_counter() - t0)
    per_sample = float(np.median(elapsed))  # the median: this host's stalls (up to 2x for seconds) do not count
    return {"n": n_filters, "us_per_sample": per_sample * 1e6, "real_time_factor": 0.01 / per_sample}


def numpy_bank_cost(n_filters: int = 64, method: int = 2, samples: int = 1) -> float:
    """Wall time [s] of one sample of an n-filter bank in numpy (shovelsim.machine.estimator_reference; its F by
    Richardson differences, 25 model evaluations a filter where the C FMU evaluates the generated partials once)."""
    from shovelsim.machine import estimator_reference as reference
    x = np.array([0.3, 0.25, 10.5, 0.2, 0.01, -0.02])
    m = 6 if method == 2 else 7
    z, R = np.append(x, 1.7e6)[:m], np.append(np.full(6, 1e-6), (0.035 * 1.7e6) ** 2)[:m]
    u = {"swing": 3.0e4, "crowd": 2.0e3, "tension": 1.7e6, "hoist": 2.0e4}
    hypotheses = np.linspace(0.0, 150e3, n_filters)
    t0 = time.perf_counter()
    for _ in range(samples):
        for M in hypotheses:
            reference.cdekf_step(x, np.eye(6) * 1e-6, z, R, u, M, method, 0.01, reference_mass=75e3, hoist_gain=15.0)
    return (time.perf_counter() - t0) / samples


_LIBCOSIM_RUN = """
import sys, time, zipfile, tempfile
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
from libcosimpy.CosimExecution import CosimExecution
folder = tempfile.mkdtemp()
zipfile.ZipFile(sys.argv[1]).extractall(folder)
execution = CosimExecution.from_ssp_file(folder + "/SystemStructure.ssd")
t0 = time.perf_counter()
assert execution.simulate_until(int(round(float(sys.argv[2]) * 1e9)))
print(time.perf_counter() - t0)
"""


ENGINES = ("python master", "FMU container (fmpy)", "libcosim (SSP)")


def engines(scenario_file: str = "truck-loading.toml", stop_time: float = 30.0, hosts=ENGINES) -> dict:
    """Wall time of the same scenario under the Python master, as one FMU container on fmpy (the container engine's
    own child process and loop, shovelsim.sim.engine: initialization to the last step), and as SSP in libcosim
    (simulate_until), those of ``hosts``, run one after the other (each host in a process of its own but the
    master)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path
    from shovelsim.sim import master
    from shovelsim.sim import scenario
    from shovelsim.sim import ssp
    sc = scenario.load(scenario.default_scenario().parent / scenario_file)
    sc.stop_time = stop_time
    walls = {"python master": master.run(sc, progress=False).wall_time} if "python master" in hosts else {}
    with tempfile.TemporaryDirectory(prefix="shovelsim-bench-") as folder:
        out = Path(folder) / "record.npz"

        def container_job():
            return _container_job(sc, Path(folder), [f"{i}.{v}" for i, v in sc.record], out)

        runs = {"FMU container (fmpy)": container_job,
                "libcosim (SSP)": lambda: [_LIBCOSIM_RUN, str(ssp.export(sc, Path(folder) / "system.ssp")), str(stop_time)]}
        for name, exported in runs.items():  # each exported only where its host runs
            if name not in hosts:
                continue
            script, *args = exported()
            done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=1800)
            if done.returncode != 0:
                walls[name] = math.nan
                print(f"bench: {name} failed: {(done.stderr.strip().splitlines() or ['no message'])[-1]}",
                      file=sys.stderr)
            elif name == "FMU container (fmpy)":
                with np.load(out) as data:
                    walls[name] = float(data["seconds"])
            else:
                walls[name] = float(done.stdout.split()[-1])
    return {"stop_time": stop_time, "wall_time": walls}


def _container_job(sc, folder, names: list[str], out, profiling: bool = False) -> list[str]:
    """The engine's child process (shovelsim.sim.engine) on the scenario exported as one container into ``folder``,
    recording ``names`` into ``out``: its script and argument."""
    import json
    from shovelsim.sim import engine
    from shovelsim.sim import export_fmu
    job = {"fmu": str(export_fmu.export(sc, folder / "system.fmu", profiling=profiling)), "stop_time": sc.stop_time,
           "interval": sc.record_interval, "names": names, "start_values": engine._start_values(sc), "out": str(out),
           "unzipdir": str(folder / "fmu")}
    return [engine._CHILD, json.dumps(job)]


def container_profile(scenario_file: str = "truck-loading.toml", stop_time: float = 110.0) -> dict:
    """Each FMU's wall time [s] over its doSteps inside the scenario's FMU container, from the container engine's
    profiling counters at the end of a run of stop_time (whole milliseconds: a long run), and the container's own
    wall time (initialization to the last step, counters on)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path
    from shovelsim.sim import export_fmu
    from shovelsim.sim import scenario
    sc = scenario.load(scenario.default_scenario().parent / scenario_file)
    sc.stop_time = stop_time
    counters = export_fmu.profile_variables(sc)
    with tempfile.TemporaryDirectory(prefix="shovelsim-bench-") as folder:
        out = Path(folder) / "record.npz"
        script, job = _container_job(sc, Path(folder), list(counters.values()), out, profiling=True)
        done = subprocess.run([sys.executable, "-c", script, job], capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            print(f"bench: the profiled container failed: {(done.stderr.strip().splitlines() or ['no message'])[-1]}",
                  file=sys.stderr)
            return {"stop_time": stop_time, "wall_time": math.nan, "steps": {}}
        with np.load(out) as data:
            steps = {name: stop_time / float(data[counter][-1]) for name, counter in counters.items()}
            return {"stop_time": stop_time, "wall_time": float(data["seconds"]), "steps": steps,
                    "step": {name: spec.step for name, spec in sc.fmus.items()}}


def campaign_throughput(runs: int = 4) -> dict:
    """Runs per minute per core of a small rigid-plant campaign (one worker)."""
    import tempfile
    from pathlib import Path
    from shovelsim.studies import campaign
    from shovelsim.sim.scenario import default_scenario
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(f'[campaign]\nname = "bench"\nscenario = "{default_scenario()}"\nruns = {runs}\nseed = 1\n'
                        '[vary]\npayload_kg = { min = 40000, max = 110000 }\n')
        t0 = time.perf_counter()
        campaign.run(campaign.load(path), Path(tmp) / "out", workers=1, progress=False)
        elapsed = time.perf_counter() - t0
    return {"runs": runs, "runs_per_minute_per_core": runs / elapsed * 60.0}


def main_job() -> dict:
    """What a user waits for, end to end: ``shovelsim -q run`` of the rigid truck loading (with its plots and with
    --no-plots) and of the Exudyn one (make run), each a process of its own, from its start to its exit; and in the
    same round libcosim stepping the rigid scenario's SSP export over the same stop time (simulate_until)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path
    from shovelsim.sim import scenario
    from shovelsim.sim import ssp
    walls = {}
    rigid = scenario.default_scenario().parent / "truck-loading.toml"
    exudyn = scenario.default_scenario().parent / "truck-loading-exudyn.toml"
    command = [sys.executable, "-m", "shovelsim.cli", "-q", "run"]
    with tempfile.TemporaryDirectory(prefix="shovelsim-bench-") as folder:
        for name, args in (("rigid", [str(rigid)]), ("rigid, --no-plots", [str(rigid), "--no-plots"]),
                           ("Exudyn (make run)", [str(exudyn)])):
            t0 = time.perf_counter()
            done = subprocess.run(command + args + ["--out", str(Path(folder) / "out")], capture_output=True,
                                  text=True, timeout=1800)
            walls[name] = time.perf_counter() - t0 if done.returncode == 0 else math.nan
        sc = scenario.load(rigid)
        done = subprocess.run([sys.executable, "-c", _LIBCOSIM_RUN, str(ssp.export(sc, Path(folder) / "system.ssp")),
                               str(sc.stop_time)], capture_output=True, text=True, timeout=1800)
        walls["libcosim (SSP), rigid"] = float(done.stdout.split()[-1]) if done.returncode == 0 else math.nan
    return {"wall_time": walls["rigid"], "walls": walls, "stop_time": sc.stop_time}


MAIN_JOB_TARGETS = {"rigid": 1.5, "Exudyn (make run)": 12.0}  # [s] issue 33's targets, printed beside the figures
ROUNDS = 3  # every figure measured this many times, spread over the run; each the fastest of them


def _measure(first: bool) -> dict:
    """One round of every figure's raw measurement (seconds; the closed loops' and the processor's as dicts)."""
    raw = {"processor": {solver: processor_cost(solver) for solver in (1, 2)},
           "estimator": {n: estimator_cost(n)["us_per_sample"] * 1e-6 for n in (8, 16, 32, 64, 128)},
           "methods": {(method, g): estimator_cost(64, method=method, covariance_groups=g)["us_per_sample"] * 1e-6
                       for method in (2, 3) for g in (1, 64)},
           "loops": {f: closed_loop_real_time_factor(f) for f in ("truck-loading.toml", "truck-loading-exudyn.toml")},
           "alone": {name: plant_cost(name) for name in ("ShovelPlantRigid", "ShovelPlantExudyn")},
           "exudyn container": engines("truck-loading-exudyn.toml", hosts=("FMU container (fmpy)",))}
    raw["engines"] = engines()  # right after: the rest of the Exudyn scenario is the rigid one's but for the plant
    raw["profile"] = container_profile()
    raw["main job"] = main_job()
    if first:  # slow and not a ratio: once
        raw["numpy"] = {method: numpy_bank_cost(64, method=method) for method in (2, 3)}
        raw["campaign"] = campaign_throughput()
    return raw


def _fastest(rounds: list, pick) -> object:
    """Of the rounds' values pick(raw) (seconds), the smallest: this host's slow phases (up to 2x, for tens of
    seconds) do not count; a dict is compared by its "wall_time" or "us_per_sample"."""
    def key(value):
        return value if isinstance(value, float) else value.get("wall_time", value.get("us_per_sample"))
    return min((pick(r) for r in rounds), key=key)


def main(rounds: int = ROUNDS) -> None:
    table = []  # (figure, value)
    measured = []
    for i in range(rounds):
        print(f"round {i + 1} of {rounds} ...", flush=True)
        measured.append(_measure(first=i == 0))
    first = measured[0]
    print(f"\nEach figure the fastest of {rounds} rounds, spread over the run.")
    print("LoadPinProcessor (C, FMI 2 via fmpy), random points 0.5..5 MN rope tension, alpha 45..90 deg")
    print(f"{'solver':<28} {'us/sample':>10} {'of 10 ms':>10} {'iter median':>12} {'iter max':>9}")
    names = {1: "1 Algorithm 1 (report)", 2: "2 projected Newton"}
    for solver in (1, 2):
        r = _fastest(measured, lambda raw: raw["processor"][solver])
        print(f"{names[solver]:<28} {r['us_per_sample']:10.2f} {r['fraction_of_period']:10.2e} "
              f"{r['iterations_median']:12.1f} {r['iterations_max']:9d}")
        table.append((f"processor, solver {solver}: us per sample (iterations median/max)",
                      f"{r['us_per_sample']:.2f} ({r['iterations_median']:.0f}/{r['iterations_max']})"))
    print("\nPayloadEstimator (Method III, the costliest; its default: every filter its own covariance), one 10 ms sample inside a loaded swing")
    print(f"{'n':>5} {'us/sample':>10} {'us/filter':>10} {'real-time factor at 100 Hz':>27}")
    for n in (8, 16, 32, 64, 128):
        cost = _fastest(measured, lambda raw: raw["estimator"][n])
        print(f"{n:>5} {cost * 1e6:10.0f} {cost * 1e6 / n:10.1f} {0.01 / cost:27.1f}")
        table.append((f"estimator step, n = {n}: us (real-time factor at 100 Hz)", f"{cost * 1e6:.0f} ({0.01 / cost:.1f})"))
    for method in (2, 3):
        name = "II" if method == 2 else "III"
        cost = {g: _fastest(measured, lambda raw: raw["methods"][(method, g)]) for g in (1, 64)}
        numpy_cost = first["numpy"][method]  # every filter its own covariance, as 64 groups
        print(f"  Method {name}, n = 64: C {cost[1] * 1e6:.0f} us with one covariance for the bank, "
              f"{cost[64] * 1e6:.0f} us with every filter its own ({cost[64] / cost[1]:.1f}x; the default: "
              f"{'the former' if method == 2 else 'the latter'}); the numpy reference of the latter "
              f"{numpy_cost * 1e3:.1f} ms: {numpy_cost / cost[64]:.0f}x")
        table.append((f"estimator, Method {name}, n = 64: us a sample, one covariance (each its own)",
                      f"{cost[1] * 1e6:.0f} ({cost[64] * 1e6:.0f})"))
        table.append((f"estimator, Method {name}, n = 64: numpy reference / C (same step)", f"{numpy_cost / cost[64]:.0f}x"))
    print("\nclosed loop, 30 s of truck loading (fmpy master, 1 ms base step), where the wall time goes, "
          "and each FMU's cost per doStep")
    from shovelsim.sim import scenario
    for scenario_file in ("truck-loading.toml", "truck-loading-exudyn.toml"):
        sc = scenario.load(scenario.default_scenario().parent / scenario_file)
        r = _fastest(measured, lambda raw: raw["loops"][scenario_file])
        steps = r["step_time"]
        master_time = r["wall_time"] - sum(steps.values())
        parts = ", ".join(f"{n} {t / r['wall_time']:.0%}" for n, t in sorted(steps.items(), key=lambda x: -x[1]))
        print(f"  {r['plant']:<18} real-time factor {r['real_time_factor']:5.1f} ({r['wall_time']:.1f} s): {parts}, "
              f"master (exchange, recording) {master_time / r['wall_time']:.0%}")
        per_step = {n: t / round(r["stop_time"] / sc.fmus[n].step) for n, t in steps.items()}
        print("    us per doStep: " + ", ".join(f"{n} {c * 1e6:.1f}" for n, c in sorted(per_step.items(), key=lambda x: -x[1])))
        table.append((f"closed loop, {r['plant']}: real-time factor", f"{r['real_time_factor']:.1f}"))
        table.append((f"closed loop, {r['plant']}: plant us per 1 ms doStep", f"{per_step['plant'] * 1e6:.1f}"))
    alone = {name: _fastest(measured, lambda raw: raw["alone"][name]) for name in ("ShovelPlantRigid", "ShovelPlantExudyn")}
    print("  each plant alone (fmpy, 10 s of the same hoisting, swinging and crowding, 1 ms doSteps, the median): "
          + ", ".join(f"{name} {cost * 1e6:.1f} us" for name, cost in alone.items())
          + f": {alone['ShovelPlantExudyn'] / alone['ShovelPlantRigid']:.1f}x")
    table.append(("each plant alone: us per 1 ms doStep, rigid / Exudyn (ratio)",
                  f"{alone['ShovelPlantRigid'] * 1e6:.1f} / {alone['ShovelPlantExudyn'] * 1e6:.1f} "
                  f"({alone['ShovelPlantExudyn'] / alone['ShovelPlantRigid']:.1f}x)"))
    stop_time = first["engines"]["stop_time"]
    walls = {host: _fastest(measured, lambda raw: raw["engines"]["wall_time"][host]) for host in first["engines"]["wall_time"]}
    wall = _fastest(measured, lambda raw: raw["exudyn container"]["wall_time"]["FMU container (fmpy)"])
    rest = walls["FMU container (fmpy)"] - alone["ShovelPlantRigid"] * round(stop_time / 1e-3)
    print(f"  ShovelPlantExudyn in the FMU container (fmpy, the engine of runs and campaigns): real-time factor "
          f"{stop_time / wall:.1f} ({wall:.1f} s); the other FMUs and the container's exchange among them (the rigid "
          f"scenario's container, below, less its plant's doSteps alone) {rest / wall:.0%} of it, the rest the "
          f"plant's steps and its own exchange (pythonfmu, one variable a call: docs/plant-exudyn.md)")
    table.append(("closed loop, ShovelPlantExudyn, FMU container: real-time factor (the other FMUs' share)",
                  f"{stop_time / wall:.1f} ({rest / wall:.0%})"))
    print(f"\nengines, the rigid truck-loading scenario, {stop_time:g} s: real-time factor")
    for name, host_wall in walls.items():
        print(f"  {name:<22} {stop_time / host_wall:6.1f}  ({host_wall:.2f} s)")
    container = walls["FMU container (fmpy)"]
    table.append(("engines, rigid: FMU container real-time factor", f"{stop_time / container:.1f}"))
    table.append(("engines: FMU container / Python master (speed)", f"{walls['python master'] / container:.1f}x"))
    table.append(("engines: FMU container / libcosim (speed)", f"{walls['libcosim (SSP)'] / container:.1f}x"))
    profile = _fastest(measured, lambda raw: raw["profile"])
    if profile["steps"]:
        # the FMUs' share within the profiled run (a ratio, robust to this host's speed), applied to the container's
        # fastest unprofiled run: the wall time an engine that cost nothing beyond the FMUs' steps would take
        share = sum(profile["steps"].values()) / profile["wall_time"]
        bound = walls["libcosim (SSP)"] / (share * container)
        per_step = {n: t / round(profile["stop_time"] / profile["step"][n]) for n, t in profile["steps"].items()}
        print(f"  inside the FMU container ({profile['stop_time']:g} s, its profiling counters): each FMU's us per "
              "doStep " + ", ".join(f"{n} {c * 1e6:.1f}" for n, c in sorted(per_step.items(), key=lambda x: -x[1])))
        print(f"  the FMUs' own steps {share:.0%} of the container's wall time: an engine that cost nothing beyond "
              f"them would run at {stop_time / (share * container):.0f}x real time, {bound:.1f}x libcosim")
        table.append(("engines: the FMUs' own steps / the FMU container's wall time", f"{share:.0%}"))
        table.append(("engines: the most any engine could reach / libcosim (speed)", f"{bound:.1f}x"))
    job = {name: min(r["main job"]["walls"][name] for r in measured) for name in first["main job"]["walls"]}
    lib = job.pop("libcosim (SSP), rigid")
    print(f"\nthe main job end to end (shovelsim -q run, a process from start to exit; {first['main job']['stop_time']:g} s "
          f"of truck loading), against libcosim stepping the rigid scenario's SSP export ({lib:.2f} s)")
    for name, wall in job.items():
        target = MAIN_JOB_TARGETS.get(name)
        ratio = f", {lib / wall:.1f}x libcosim" if name.startswith("rigid") else ""
        print(f"  {name:<20} {wall:6.2f} s{ratio}" + (f" (target <= {target:g} s)" if target else ""))
        table.append((f"main job end to end, {name}: s" + (" (x libcosim)" if ratio else ""),
                      f"{wall:.2f}" + (f" ({lib / wall:.1f}x)" if ratio else "")))
    c = first["campaign"]
    table.append(("campaign (rigid plant, single-pass runs): runs per minute per core", f"{c['runs_per_minute_per_core']:.1f}"))
    width = max(len(name) for name, _ in table)
    print("\nSummary")
    print(f"{'figure':<{width}}  value")
    for name, value in table:
        print(f"{name:<{width}}  {value}")
