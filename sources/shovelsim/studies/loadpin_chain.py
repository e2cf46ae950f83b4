"""The load-pin chain in fmpy: LoadPinSensor (1 ms) into LoadPinProcessor (10 ms).

``make loadpin-demo``: a scripted rope-force
profile (hoist up, carry, a rope bounce, a change of rope angle, dump) drives the sensor;
the processor recovers rope tension and included rope angle; the run reports the
rope-tension error against truth and writes a plot like the report's Figure 2.10.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shovelsim.paths import fmu_path
from shovelsim.sim.fmu import Fmu

PSI1 = math.radians(33.496)  # cabin-side rope leg to the horizontal (report)
PSI2 = math.radians(15.0)    # nominal pin mounting angle (report)
SENSOR_STEP = 1e-3           # [s]
PROCESSOR_STEP = 1e-2        # [s], the profibus period

# Scripted profile: (time [s], rope tension [N], included rope angle alpha [deg]); linear in between.
PROFILE = (
    (0.0, 0.9e6, 60.0),    # empty dipper hanging
    (4.0, 0.9e6, 60.0),
    (7.0, 2.2e6, 68.0),    # hoisting out of the bank: load comes on
    (9.0, 2.2e6, 73.0),    # carry position
    (20.0, 2.2e6, 73.0),
    (24.0, 2.1e6, 56.5),   # crowd in: right-angled configuration
    (34.0, 2.1e6, 56.5),
    (36.0, 0.9e6, 60.0),   # dump
    (45.0, 0.9e6, 60.0),
)
BOUNCE = (12.0, 0.06, 1.5, 0.6)  # rope bounce: start [s], relative amplitude, frequency [Hz], decay [1/s]
STEADY_WINDOWS = ((1.0, 4.0), (14.0, 20.0), (28.0, 34.0), (39.0, 45.0))  # [s]


def rope_profile(t: np.ndarray | float):
    """True rope tension [N] and included rope angle alpha [rad] of the scripted profile."""
    times, tensions, alphas = (np.array(c, dtype=float) for c in zip(*PROFILE))
    tension = np.interp(t, times, tensions)
    alpha = np.radians(np.interp(t, times, alphas))
    start, amplitude, freq, decay = BOUNCE
    dt = np.maximum(np.asarray(t, dtype=float) - start, 0.0)
    bounce = np.where(np.asarray(t) >= start, amplitude * np.exp(-decay * dt) * np.sin(2 * np.pi * freq * dt), 0.0)
    return tension * (1.0 + bounce), alpha


def pin_force(tension, alpha, psi1: float = PSI1):
    """The two rope legs' resultant on the sheave pin, boom-plane frame (x to the cabin, y down) [N].

    Cabin-side leg at psi1, dipper-side leg at psi1 + alpha: P = 2 Tp cos(alpha/2) at psi1 + alpha/2.
    """
    magnitude = 2.0 * np.asarray(tension) * np.cos(np.asarray(alpha) / 2.0)
    direction = psi1 + np.asarray(alpha) / 2.0
    return magnitude * np.cos(direction), magnitude * np.sin(direction)


@dataclass
class ChainRun:
    time: np.ndarray
    columns: dict[str, np.ndarray]


def run_chain(stop_time: float = PROFILE[-1][0], sensor_parameters: dict | None = None,
              processor_parameters: dict | None = None, fmi_version: int = 2, progress: bool = True,
              kinematic: bool = False, pin_turn: tuple[float, float] | None = None) -> ChainRun:
    """Run sensor and processor over the profile; returns the processor-rate record.

    kinematic: feed the processor the profile's true included rope angle as its kinematic reference
    (what the estimator's resolver kinematics give in closed loop), so it self-calibrates.
    pin_turn: (time [s], angle [rad]): the pin turns in its bore by angle at time (the load it sees
    turns the other way)."""
    n_out = int(round(stop_time / PROCESSOR_STEP))
    ratio = int(round(PROCESSOR_STEP / SENSOR_STEP))
    names = ["rope_tension", "rope_angle", "rope_tension_filtered", "rope_angle_filtered", "pin_force",
             "load_angle", "status", "filtered_status", "iterations", "mount_offset", "mount_offset_sigma",
             "alignment_status", "alignment_jumps", "rope_tension_bias_sigma", "rope_tension_noise"]
    rec = {k: np.zeros(n_out + 1) for k in ["tension_true", "alpha_true", "Vm_x", "Vm_y", *names]}
    fx0, fy0 = pin_force(*rope_profile(0.0))
    sensor_start = {**(sensor_parameters or {}), "force_x": float(fx0), "force_y": float(fy0)}
    with Fmu(fmu_path("LoadPinSensor", fmi_version), parameters=sensor_start) as sensor, \
            Fmu(fmu_path("LoadPinProcessor", fmi_version), parameters=processor_parameters) as processor:
        def sample(k, t):
            tension, alpha = rope_profile(t)
            rec["tension_true"][k], rec["alpha_true"][k] = tension, alpha
            vm = sensor.get("Vm_x", "Vm_y")
            rec["Vm_x"][k], rec["Vm_y"][k] = vm
            for name, value in zip(names, processor.get(*names)):
                rec[name][k] = value

        def drive(t):
            fx, fy = pin_force(*rope_profile(t))
            if pin_turn is not None and t >= pin_turn[0]:
                c, s = math.cos(-pin_turn[1]), math.sin(-pin_turn[1])
                fx, fy = c * fx - s * fy, s * fx + c * fy
            sensor.set(force_x=float(fx), force_y=float(fy))

        for k in tqdm(range(n_out), desc="load-pin chain", unit="sample", disable=not progress, leave=False):
            t0 = k * PROCESSOR_STEP
            processor.set(Vm_x=sensor.get("Vm_x"), Vm_y=sensor.get("Vm_y"))
            if kinematic:
                processor.set(kinematic_rope_angle=float(rope_profile(t0)[1]), kinematic_valid=True)
            if k == 0:
                sample(0, 0.0)
            processor.step(PROCESSOR_STEP)
            for j in range(ratio):
                drive(t0 + j * SENSOR_STEP)
                sensor.step(SENSOR_STEP)
            sample(k + 1, (k + 1) * PROCESSOR_STEP)
    time = np.arange(n_out + 1) * PROCESSOR_STEP
    return ChainRun(time=time, columns=rec)


def steady_statistics(run: ChainRun, windows=STEADY_WINDOWS) -> list[dict]:
    """Per steady window: bias and noise of rope tension and angle, raw and filtered [%]."""
    out = []
    c = run.columns
    for t0, t1 in windows:
        sel = (run.time >= t0) & (run.time <= t1)
        truth = c["tension_true"][sel].mean()
        alpha = c["alpha_true"][sel].mean()
        row = {"window_s": [t0, t1], "tension_true_N": float(truth), "alpha_true_deg": math.degrees(alpha)}
        for key, col in (("raw", "rope_tension"), ("filtered", "rope_tension_filtered")):
            x = c[col][sel]
            row[f"tension_error_{key}_percent"] = float((x.mean() / truth - 1) * 100)
            row[f"tension_noise_{key}_percent"] = float(x.std() / truth * 100)
        for key, col in (("raw", "rope_angle"), ("filtered", "rope_angle_filtered")):
            x = c[col][sel]
            row[f"alpha_error_{key}_deg"] = float(math.degrees(x.mean() - alpha))
            row[f"alpha_noise_{key}_percent"] = float(x.std() / alpha * 100)
        p = c["pin_force"][sel]
        row["pin_force_noise_percent"] = float(p.std() / p.mean() * 100)
        b = c["load_angle"][sel]
        row["load_angle_noise_percent"] = float(b.std() / b.mean() * 100)
        row["samples_not_ok"] = int(np.count_nonzero(c["status"][sel]))
        out.append(row)
    return out


def plot_chain(run: ChainRun, path: Path) -> Path:
    """Raw and filtered rope tension and included rope angle against truth (cf. report Figure 2.10)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = run.columns
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(11, 9), sharex=True,
                                        gridspec_kw={"height_ratios": [3, 3, 1]})
    ax1.plot(run.time, c["rope_tension"] / 1e6, color="tab:blue", alpha=0.35, lw=0.8, label="load pin, raw")
    ax1.plot(run.time, c["rope_tension_filtered"] / 1e6, color="tab:blue", lw=1.5, label="load pin, FIR")
    ax1.plot(run.time, c["tension_true"] / 1e6, "k--", lw=1.0, label="truth")
    ax1.set_ylabel("rope tension Tp [MN]")
    ax1.legend(loc="upper right")
    ax1.grid(alpha=0.3)
    ax2.plot(run.time, np.degrees(c["rope_angle"]), color="tab:green", alpha=0.35, lw=0.8, label="load pin, raw")
    ax2.plot(run.time, np.degrees(c["rope_angle_filtered"]), color="tab:green", lw=1.5, label="load pin, FIR")
    ax2.plot(run.time, np.degrees(c["alpha_true"]), "k--", lw=1.0, label="truth")
    ax2.set_ylabel("included rope angle alpha [deg]")
    ax2.legend(loc="upper right")
    ax2.grid(alpha=0.3)
    ax3.step(run.time, c["status"], where="post", color="tab:red")
    ax3.set_ylabel("status")
    ax3.set_yticks([0, 1, 2, 3, 4])
    ax3.set_xlabel("time [s]")
    ax3.grid(alpha=0.3)
    fig.suptitle("Load-pin chain: LoadPinSensor -> LoadPinProcessor (scripted rope force, default noise)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def demo(out_dir: Path) -> dict:
    """``make loadpin-demo``: run the chain, print the table, write results.csv, summary.json and the plot."""
    out_dir = Path(out_dir)
    run = run_chain()
    stats = steady_statistics(run)
    from shovelsim.studies.report_run import write_csv
    write_csv(run, out_dir / "results.csv")
    plot = plot_chain(run, out_dir / "loadpin_chain.png")
    summary = {"scenario": "loadpin-chain", "steady_windows": stats}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print("Load-pin chain, scripted rope force with default noise (rope tension from the load pin vs truth)")
    print(f"{'window [s]':>12} {'Tp true':>9} {'alpha':>6} | {'error raw':>9} {'noise raw':>9} | "
          f"{'error FIR':>9} {'noise FIR':>9} | {'P noise':>7} {'beta noise':>10} | not ok")
    for r in stats:
        print(f"{r['window_s'][0]:5.0f}..{r['window_s'][1]:<5.0f} {r['tension_true_N'] / 1e6:7.3f}MN "
              f"{r['alpha_true_deg']:5.1f}d | {r['tension_error_raw_percent']:+8.2f}% {r['tension_noise_raw_percent']:8.2f}% | "
              f"{r['tension_error_filtered_percent']:+8.2f}% {r['tension_noise_filtered_percent']:8.2f}% | "
              f"{r['pin_force_noise_percent']:6.2f}% {r['load_angle_noise_percent']:9.2f}% | {r['samples_not_ok']}")
    print(f"wrote {out_dir / 'results.csv'}, {out_dir / 'summary.json'}, {plot}")
    return summary


# ---- where the rope-tension error comes from -------------------------------------------------------

WORKING_RANGE = {"pin_force_N": (1.0e6, 9.0e6), "load_angle_deg": (26.0, 64.0)}  # in service: loaded dig and swing


def static_error(processor_parameters: dict | None = None, points: int = 300, seed: int = 5) -> dict:
    """The chain's own rope-tension error with noise and conditioner error off [%]: random pin forces
    over WORKING_RANGE through the true pin (LoadPinSensor) and back (LoadPinProcessor), against the
    force balance of the truth."""
    rng = np.random.default_rng(seed)
    phi = PSI1 - PSI2
    errors = []
    with Fmu(fmu_path("LoadPinProcessor", 2), parameters=processor_parameters) as processor:
        for force, beta in zip(rng.uniform(*WORKING_RANGE["pin_force_N"], points),
                               np.radians(rng.uniform(*WORKING_RANGE["load_angle_deg"], points))):
            theta = beta + PSI2
            with Fmu(fmu_path("LoadPinSensor", 2), parameters={"noise_rms": 0.0, "conditioner_accuracy": 0.0,
                                                               "force_x": force * math.cos(theta),
                                                               "force_y": force * math.sin(theta)}) as sensor:
                vm = sensor.get("Vm_x", "Vm_y")
            processor.set(Vm_x=vm[0], Vm_y=vm[1])
            processor.step(processor.get("sample_period"))
            if processor.get("status") != 0:
                raise RuntimeError(f"the processor refused a point of the working range: {force:.0f} N, "
                                   f"{math.degrees(beta):.2f} deg")
            truth = force / (2.0 * math.cos(beta - phi))
            errors.append((processor.get("rope_tension") / truth - 1) * 100)
    errors = np.abs(np.array(errors))
    return {"max_percent": float(errors.max()), "p95_percent": float(np.percentile(errors, 95)), "points": points}


def closed_loop_error(result, edge: float = 0.5) -> dict:
    """Rope-tension error of the load-pin chain in a closed-loop run over the loaded swings [%], noise off
    for a decomposition. The processor's output at t is computed from the voltages it sampled at the
    start of its step (one sample period earlier) and the FIR delays by half its order more, so:
    ``chain``: the unfiltered tension against the plant's one sample earlier (the chain's own error);
    ``sampled``: the unfiltered against the plant's now (adds the sample-and-hold on a changing tension);
    ``filtered``: the filtered against the plant's now (adds the FIR's delay);
    ``filtered_delayed``: the filtered against the plant's as delayed as the FIR and the sampling delay it."""
    t = result.time
    sc = result.scenario
    swing = result.by_role("operator", "phase") == 2
    core = np.zeros_like(swing)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], swing.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        core |= (t >= t[a] + edge) & (t <= t[b - 1] - edge)
    truth = result.by_role("plant", "rope_tension")
    record = t[1] - t[0]
    processor = sc.fmus[sc.role("processor")]
    order = int(processor.parameters.get("fir_order", processor.variables["fir_order"].start))
    period = float(processor.parameters.get("sample_period", processor.variables["sample_period"].start))

    def delayed(samples):
        lag = int(round(samples * period / record))
        return np.concatenate([np.full(lag, truth[0]), truth[:-lag]]) if lag else truth

    def figures(x, ref):
        e = (x[core] / ref[core] - 1) * 100
        return {"mean_percent": float(e.mean()), "p95_percent": float(np.percentile(np.abs(e), 95)),
                "max_percent": float(np.abs(e).max())}
    unfiltered = result.by_role("processor", "rope_tension")
    filtered = result.by_role("processor", "rope_tension_filtered")
    return {"chain": figures(unfiltered, delayed(1)), "sampled": figures(unfiltered, truth),
            "filtered": figures(filtered, truth), "filtered_delayed": figures(filtered, delayed(1 + 0.5 * order))}


def error_budget(scenario_path: Path, out: Path | None = None) -> dict:
    """``shovelsim chain-error``: the static chain error per calibration-surface model, and the closed-loop
    decomposition on the scenario with noise off, with and without the sheave's centripetal correction."""
    from shovelsim.sim import master
    from shovelsim.sim import scenario as scenario_mod

    budget = {"static": {"table_model_1_bilinear": static_error({"table_model": 1}),
                         "table_model_2_cubic": static_error({"table_model": 2})}, "closed_loop": {}}
    roles = scenario_mod.load(scenario_path)
    quiet = {roles.column("loadpin", "noise_rms"): 0.0, roles.column("loadpin", "conditioner_accuracy"): 0.0}
    cases = [("as shipped", scenario_path, {}),
             ("without the centripetal correction", scenario_path, {roles.column("processor", "sheave_mass"): 0.0}),
             ("bilinear table", scenario_path, {roles.column("processor", "table_model"): 1})]
    for label, path, extra in cases:
        sc = scenario_mod.load(path, {**quiet, **extra})
        sc.stop_time = min(sc.stop_time, 45.0)  # two passes
        budget["closed_loop"][label] = closed_loop_error(master.run(sc, progress=False))
    print(f"Load-pin chain error budget (noise and conditioner error off), {scenario_path}")
    print("static, pin force 1..9 MN, load angle 26..64 deg, |rope tension error| max / p95:")
    for name, e in budget["static"].items():
        print(f"  {name:24s} {e['max_percent']:.3f} % / {e['p95_percent']:.3f} %")
    print("closed loop, loaded swings, rope tension error p95 / max of |error|, mean [%]:")
    print(f"  {'':36s} {'chain (1 sample aligned)':>26} {'+ sample-and-hold':>26} {'+ FIR delay':>26} "
          f"{'FIR, delays aligned':>26}")
    for label, e in budget["closed_loop"].items():
        print(f"  {label:36s}" + "".join(f" {e[k]['p95_percent']:8.3f} /{e[k]['max_percent']:6.3f} /{e[k]['mean_percent']:+7.3f}"
                                         for k in ("chain", "sampled", "filtered", "filtered_delayed")))
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "chain_error.json").write_text(json.dumps(budget, indent=2) + "\n")
    return budget
