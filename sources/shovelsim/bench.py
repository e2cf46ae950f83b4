"""Benchmarks (``make bench``): ratios and costs, never pass/fail.

PayloadEstimator: wall time of one 10 ms sample for n = 8..128 filters, as a real-time factor at
100 Hz (the cost per filter should stay flat: linear in n).

Closed loop: the truck-loading scenarios' real-time factor per plant and where the wall time goes.
Campaign: single-pass runs per minute per core. The last table collects every figure.

LoadPinProcessor: cost per sample [us] for both solvers, Newton iterations (median, max) over
random points of the working range, and the cost as a fraction of the 10 ms profibus period.
Each doStep spans 100 sample periods with the input held, so the C work dominates the fmpy
call overhead; the figure still includes that overhead, so it is an upper bound.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .build import fmu_path
from .fmu import Fmu
from .loadpin_chain import PSI1, pin_force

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
    from . import master, scenario
    sc = scenario.load(scenario.default_scenario().parent / scenario_file)
    sc.stop_time = stop_time
    result = master.run(sc, progress=False)
    return {"plant": sc.fmus["plant"].path.stem, "fmus": len(sc.fmus), "stop_time": stop_time,
            "wall_time": result.wall_time, "real_time_factor": stop_time / result.wall_time,
            "step_time": result.step_time}


def estimator_cost(n_filters: int, samples: int = 200) -> dict:
    """Wall time of one estimator sample with n filters, inside a loaded swing (the bank running)."""
    import math
    from . import kinematics, machine
    p = machine.model_parameters()
    v = machine.load()
    k, counts = v["hoist.rope_force_per_torque"], v["sensors.resolver_counts"]
    with Fmu(fmu_path("PayloadEstimator", 2), parameters={"n_filters": n_filters, "method": 3}) as est:
        def feed(i):
            q = (0.3 + 0.002 * i, 0.25, 10.5)
            psi = kinematics.motors_from_q(p, q, k)
            est.set(swing_resolver=int(psi[0] / (2 * math.pi) * counts), crowd_resolver=int(psi[1] / (2 * math.pi) * counts),
                    hoist_resolver=int(psi[2] / (2 * math.pi) * counts), swing_speed=0.2 * p["swing_ratio"],
                    swing_current=1200.0, crowd_current=300.0, hoist_current=1800.0, rope_tension=1.7e6)
        feed(0)
        est.step(0.01)  # the swing starts, the bank resets
        elapsed = 0.0
        for i in range(1, samples + 1):
            feed(i)
            t0 = time.perf_counter()
            est.step(0.01)
            elapsed += time.perf_counter() - t0
    per_sample = elapsed / samples
    return {"n": n_filters, "us_per_sample": per_sample * 1e6, "real_time_factor": 0.01 / per_sample}


def campaign_throughput(runs: int = 4) -> dict:
    """Runs per minute per core of a small rigid-plant campaign (one worker)."""
    import tempfile
    from pathlib import Path
    from . import campaign
    from .scenario import default_scenario
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(f'[campaign]\nname = "bench"\nscenario = "{default_scenario()}"\nruns = {runs}\nseed = 1\n'
                        '[vary]\npayload_kg = { min = 40000, max = 110000 }\n')
        t0 = time.perf_counter()
        campaign.run(campaign.load(path), Path(tmp) / "out", workers=1, progress=False)
        elapsed = time.perf_counter() - t0
    return {"runs": runs, "runs_per_minute_per_core": runs / elapsed * 60.0}


def main() -> None:
    table = []  # (figure, value)
    print("LoadPinProcessor (C, FMI 2 via fmpy), random points 0.5..5 MN rope tension, alpha 45..90 deg")
    print(f"{'solver':<28} {'us/sample':>10} {'of 10 ms':>10} {'iter median':>12} {'iter max':>9}")
    names = {1: "1 Algorithm 1 (report)", 2: "2 projected Newton"}
    for solver in (1, 2):
        r = processor_cost(solver)
        print(f"{names[solver]:<28} {r['us_per_sample']:10.2f} {r['fraction_of_period']:10.2e} "
              f"{r['iterations_median']:12.1f} {r['iterations_max']:9d}")
        table.append((f"processor, solver {solver}: us per sample (iterations median/max)",
                      f"{r['us_per_sample']:.2f} ({r['iterations_median']:.0f}/{r['iterations_max']})"))
    print("\nPayloadEstimator (Method III, the costliest), one 10 ms sample inside a loaded swing")
    print(f"{'n':>5} {'us/sample':>10} {'us/filter':>10} {'real-time factor at 100 Hz':>27}")
    for n in (8, 16, 32, 64, 128):
        r = estimator_cost(n)
        print(f"{n:>5} {r['us_per_sample']:10.0f} {r['us_per_sample'] / n:10.1f} {r['real_time_factor']:27.1f}")
        table.append((f"estimator step, n = {n}: us (real-time factor at 100 Hz)",
                      f"{r['us_per_sample']:.0f} ({r['real_time_factor']:.1f})"))
    print("\nclosed loop, 30 s of truck loading (fmpy master, 1 ms base step), and where the wall time goes")
    for scenario_file in ("truck-loading.toml", "truck-loading-exudyn.toml"):
        r = closed_loop_real_time_factor(scenario_file)
        steps = r["step_time"]
        master_time = r["wall_time"] - sum(steps.values())
        parts = ", ".join(f"{n} {t / r['wall_time']:.0%}" for n, t in sorted(steps.items(), key=lambda x: -x[1]))
        print(f"  {r['plant']:<18} real-time factor {r['real_time_factor']:5.1f} ({r['wall_time']:.1f} s): {parts}, "
              f"master (exchange, recording) {master_time / r['wall_time']:.0%}")
        table.append((f"closed loop, {r['plant']}: real-time factor", f"{r['real_time_factor']:.1f}"))
    c = campaign_throughput()
    table.append(("campaign (rigid plant, single-pass runs): runs per minute per core", f"{c['runs_per_minute_per_core']:.1f}"))
    width = max(len(name) for name, _ in table)
    print("\nSummary")
    print(f"{'figure':<{width}}  value")
    for name, value in table:
        print(f"{name:<{width}}  {value}")
