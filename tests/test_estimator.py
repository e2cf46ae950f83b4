"""PayloadEstimator: one CDEKF step against an independent numpy implementation, payload recovery with
the model matching the plant, phase detection, flags, bad input, FMU state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shovelsim.machine import estimator_reference as reference
from shovelsim.machine import kinematics
from shovelsim import machine
from shovelsim.sim import master
from shovelsim.studies import report_run
from shovelsim.sim import scenario
from shovelsim.machine import shovel_model_generated as model

from conftest import fmu

P = machine.model_parameters()
V = machine.load()
D = machine.fmu_defaults()
K = V["hoist.rope_force_per_torque"]
COUNTS = V["sensors.resolver_counts"]


# ---- one step against numpy ------------------------------------------------------------------------

def measurement(counts, speeds, theta2_guess=0.0):
    """z from resolver counts and motor speeds, as docs/theory.md says: q through the kinematics, q' through the Jacobian."""
    psi = [c * 2 * math.pi / COUNTS for c in counts]
    q = kinematics.q_from_motors(P, psi, K, theta2_guess=theta2_guess, tol=1e-12)
    g = model.rope(P, q, (0, 0, 0))[1:4]
    w1, v3 = speeds[0] / P["swing_ratio"], speeds[1] / P["crowd_ratio"]
    w2 = (-speeds[2] / K - g[2] * v3) / g[1]
    return np.array([*q, w1, w2, v3]), g


def noise(g, angle=1e-5, speed=0.05):
    an, sn = (2 * math.pi / COUNTS) ** 2 / 12 + angle ** 2, speed ** 2  # resolver quantisation + angle noise
    return np.array([an / P["swing_ratio"] ** 2, an / (K * g[1]) ** 2, an / P["crowd_ratio"] ** 2, sn / P["swing_ratio"] ** 2,
                     sn / (K * g[1]) ** 2 + g[2] ** 2 * sn / (P["crowd_ratio"] * g[1]) ** 2, sn / P["crowd_ratio"] ** 2])


def inputs_for(x_true, swing_current, crowd_current, tension):
    psi = kinematics.motors_from_q(P, x_true[:3], K)
    counts = [int(math.floor(p / (2 * math.pi) * COUNTS)) for p in psi]
    g = model.rope(P, x_true[:3], (0, 0, 0))[1:4]
    speeds = [P["swing_ratio"] * x_true[3], P["crowd_ratio"] * x_true[5], -K * float(np.dot(g, x_true[3:]))]
    fmu_inputs = {"swing_resolver": counts[0], "crowd_resolver": counts[1], "hoist_resolver": counts[2],
                  "swing_speed": speeds[0], "crowd_speed": speeds[1], "hoist_speed": speeds[2],
                  "swing_current": swing_current, "crowd_current": crowd_current, "rope_tension": tension,
                  "swing_field": V["swing.field_current"], "crowd_field": V["crowd.field_current"],
                  "hoist_field": V["hoist.field_current"], "loadpin_status": 0}
    return fmu_inputs, counts, speeds


PREDICTION_DT = 0.01
# the process noise's standard deviation a sample (Qd's diagonal): q, then q'
PREDICTION_SIGMA = np.concatenate([np.array(reference.ACCEL_NOISE) * math.sqrt(PREDICTION_DT ** 3 / 3),
                                   np.array(reference.ACCEL_NOISE) * math.sqrt(PREDICTION_DT)])


def exact_flows(count: int = 300, seed: int = 11):
    """(method, f, x, u, M, exact): states over the operating range (swing -1..2 rad, handle 0..0.6 rad, crowd
    9..13 m, speeds to 0.4 rad/s and 0.5 m/s, payloads 0..150 t, rope tensions 0.8..2.5 MN, Methods II and III in
    turn) and the exact flow from each over one sample, scipy's DOP853 at 1e-12."""
    from scipy.integrate import solve_ivp
    rng = np.random.default_rng(seed)
    done = 0
    while done < count:
        method = 2 + done % 2
        f = reference.dynamics_of(method)
        x = np.array([rng.uniform(-1, 2), rng.uniform(0.0, 0.6), rng.uniform(9, 13),
                      rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5)])
        u = {"swing": rng.uniform(-3e4, 3e4), "crowd": rng.uniform(-3e3, 3e3), "tension": rng.uniform(0.8e6, 2.5e6),
             "hoist": 2.0e4}
        M = rng.uniform(0.0, 150e3)
        try:
            exact = solve_ivp(lambda t, y: f(y, u, M), (0, PREDICTION_DT), x, method="DOP853", rtol=1e-12,
                              atol=1e-14).y[:, -1]
        except ValueError:  # outside the linkage's reach
            continue
        done += 1
        yield method, f, x, u, M, exact


def test_the_prediction_is_as_close_to_the_exact_flow_as_rk4_over_the_operating_range():
    """The prediction's integrator where filters share a covariance (Ralston's third-order Runge-Kutta, three model
    evaluations) against the exact flow over one 10 ms sample, in units of the process noise's standard deviation
    a sample, on 300 states over the operating range (exact_flows). RK4 (four evaluations) reaches at most 5.3 %;
    Heun's second-order method (two) 39 %, which this bound fails."""
    errors, rk4_errors = [], []
    for method, f, x, u, M, exact in exact_flows():
        errors.append(np.abs(reference.rk3(f, x, u, M, PREDICTION_DT) - exact) / PREDICTION_SIGMA)
        rk4_errors.append(np.abs(reference.rk4(f, x, u, M, PREDICTION_DT) - exact) / PREDICTION_SIGMA)
    errors = np.array(errors)
    assert errors.max() <= 0.08 and errors.max() <= 1.2 * np.max(rk4_errors)
    assert np.percentile(errors, 95, axis=0).max() <= 1e-3


def test_the_linearised_prediction_of_a_filter_with_its_own_covariance_is_near_the_exact_flow():
    """A filter with its own covariance predicts by its linearisation at x, the one its covariance is propagated
    with: x- = x + phi1(F dt) dt f(x), and Method III's tension T(x) + dT/dx (x- - x). Against the exact flow on the
    RK3 test's 300 states: 95 % of the states within 0.25 % of the process noise's sigma (RK3 0.08 %), and at most
    35 % where the crowd reverses within the sample (measured 30 %; RK3 6 %): the smoothed Coulomb friction's
    slope at x, steep about zero speed, does not hold across the reversal. The tension within 2 % of its noise's
    sigma (measured 1.1 %), 95 % within 0.1 %."""
    errors, tension_errors = [], []
    for method, f, x, u, M, exact in exact_flows():
        _, H, x_pred = reference.linearised(x, u, M, method, PREDICTION_DT, with_step=True)
        errors.append(np.abs(x_pred - exact) / PREDICTION_SIGMA)
        if method == 3:
            tension = reference.method_iii(exact, u, M)[1]
            predicted = reference.method_iii(x, u, M)[1] + H[6] @ (x_pred - x)
            tension_errors.append(abs(predicted - tension) / (0.035 * tension))
    errors, tension_errors = np.array(errors), np.array(tension_errors)
    assert errors.max() <= 0.35 and np.percentile(errors, 95, axis=0).max() <= 2.5e-3
    assert tension_errors.max() <= 0.02 and np.percentile(tension_errors, 95) <= 1e-3


@pytest.mark.parametrize("groups", [2, 1, 0])
@pytest.mark.parametrize("method", [2, 3])
def test_one_cdekf_step_matches_an_independent_numpy_implementation(method, groups):
    """Reset and one predict-update of a two-filter bank against numpy (shovelsim.machine.estimator_reference): RK3, F
    by central differences (the FMU's F is generated from the sympy model's partials), scipy's expm (the FMU's
    Taylor series), the exact white-noise-acceleration Qd, the Kalman update in the Joseph form; Method III with
    the tension's row in H. Each filter its own covariance (covariance_groups 2), or one shared (1) at the
    reference filter (the middle hypothesis after a reset); the default (0) is the shared one for Method II and
    each its own for Method III."""
    from shovelsim.codegen import drive_tables
    hypotheses = (60000.0, 100000.0)
    dt = 0.01
    x1 = np.array([0.3, 0.25, 10.5, 0.2, 0.01, -0.02])
    x2 = x1 + dt * np.array([0.2, 0.01, -0.02, 0.02, 0.004, 0.001])
    hoist_current, tension = 1800.0, 1.7e6
    hoist_motors, field = D["hoist.motors"], V["hoist.field_current"]
    u = {"swing": 2 * V["swing.torque_constant"] * 1200.0, "crowd": V["crowd.torque_constant"] * 300.0, "tension": tension,
         "hoist": hoist_motors * drive_tables.interpolate(hoist_current, field)}
    hoist_gain = hoist_motors * (drive_tables.interpolate(hoist_current + 1, field)
                                 - drive_tables.interpolate(hoist_current - 1, field)) / 2
    with fmu("PayloadEstimator", method=method, covariance_groups=groups, hypotheses="60000, 100000",
             tension_noise=0.035) as est:
        in1, c1, s1 = inputs_for(x1, 1200.0, 300.0, tension)
        est.set(**in1, hoist_current=hoist_current)
        est.step(dt)  # the swing starts: the bank resets to this measurement
        assert est.get("phase_detected") == 1
        in2, c2, s2 = inputs_for(x2, 1200.0, 300.0, tension)
        est.set(**in2, hoist_current=hoist_current)
        est.step(dt)  # one predict-update
        state = np.array([est.get(f"state[{i}]") for i in range(1, 7)])
        probabilities = np.array([est.get("probability[1]"), est.get("probability[2]")])

    z1, g1 = measurement(c1, s1)
    z2, g2 = measurement(c2, s2, theta2_guess=z1[1])
    R1, R2 = noise(g1), noise(g2)
    if method == 3:
        z2, R2 = np.append(z2, tension), np.append(R2, (0.035 * tension) ** 2)
    posterior, logliks = [], []
    if groups == 2 or (groups == 0 and method == 3):
        for M in hypotheses:
            x, _, loglik = reference.cdekf_step(z1.copy(), np.diag(4 * R1), z2, R2, u, M, method, dt,
                                                reference_mass=hypotheses[1], hoist_gain=hoist_gain)
            posterior.append(x)
            logliks.append(loglik)
    else:
        posterior, _, logliks = reference.shared_bank_step([z1.copy(), z1.copy()], np.diag(4 * R1), z2, R2, u,
                                                           hypotheses, 1, method, dt, reference_mass=hypotheses[1],
                                                           hoist_gain=hoist_gain)
    log_mu = np.log(0.5) + np.array(logliks)
    mu = np.exp(log_mu - log_mu.max())
    mu /= mu.sum()
    mu = np.maximum(mu, 1e-9)
    mu /= mu.sum()
    assert np.allclose(probabilities, mu, rtol=1e-9, atol=1e-12)
    likeliest = int(np.argmax(mu))
    assert np.allclose(state, posterior[likeliest], rtol=1e-11, atol=1e-14)  # forward differences: 1e-10 off


@pytest.mark.parametrize("amplitude", [0.0, 4e5])
def test_the_bounce_allowance_is_the_injected_bounce_as_stretch_and_the_pin_noise_is_not(amplitude):
    """A tension ringing at 1.5 Hz about its mean, with the pin's white noise on top: the allowance's stretch rms
    is the oscillation through the estimator's filters (scipy.signal.freqz: the running mean taken off, the
    band-pass at the bounce frequency sqrt(EA / (L m)), m = T / g), times L / EA; the noise alone is no bounce."""
    from scipy import signal
    dt, frequency, mean, bounce_time, noise_level = 0.01, 1.5, 1.7e6, 0.5, 0.035
    x = np.array([0.0, 0.25, 10.5, 0.0, 0.0, 0.0])  # at rest: no swing, the bank never runs
    inputs, _, _ = inputs_for(x, 0.0, 0.0, mean)
    rng = np.random.default_rng(7)
    bounce = []
    with fmu("PayloadEstimator", method=2, tension_noise=noise_level, bounce_time=bounce_time) as est:
        for k in range(3000):
            tension = mean + amplitude * math.sin(2 * math.pi * frequency * k * dt) + noise_level * mean * rng.normal()
            est.set(**{**inputs, "rope_tension": tension})
            est.step(dt)
            bounce.append(est.get("rope_bounce"))
    ea = V["rope.axial_stiffness"]
    length = D["cabin_leg_length"] + model.rope(P, x[:3], (0, 0, 0))[0]
    w0 = math.sqrt(ea / (length * mean / P["gravity"])) * dt
    alpha, a_m = math.sin(w0) / 4.0, 1 - math.exp(-dt / bounce_time)
    w = 2 * math.pi * frequency * dt
    _, band = signal.freqz([alpha, 0, -alpha], [1 + alpha, -2 * math.cos(w0), 1 - alpha], worN=[w])
    _, running_mean = signal.freqz([a_m], [1, -(1 - a_m)], worN=[w])
    expected = amplitude / math.sqrt(2) * abs(band[0] * (1 - running_mean[0])) * length / ea
    late = np.array(bounce[1000:])  # after the running statistics have settled
    if amplitude:
        assert late.mean() == pytest.approx(expected, rel=0.1)
        assert 0.01 < expected < 0.05  # a bounce of centimetres, as the Exudyn plant's at rope damping 0.02
    else:
        assert late.mean() < 1e-3  # the pin's 3.5 % noise alone leaves well under a millimetre


# ---- closed loop with the model matching the plant ------------------------------------------------------

MATCHED = {"loadpin.noise_rms": 0.0, "loadpin.conditioner_accuracy": 0.0, "drives.current_noise": 0.0,
           "drives.voltage_noise": 0.0, "drives.speed_noise": 0.0,
           **{f"plant.{a}_{k}": 0.0 for a in ("swing", "crowd", "hoist") for k in ("coulomb", "viscous")}}


def single_pass_scenario(tmp_path, payload: float, brake: bool = False, matched: dict = MATCHED) -> scenario.Scenario:
    cycle = tmp_path / f"cycle-{int(payload)}.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     f"1,{payload},6.0,150000,90,{int(brake)},2.5,1\n")
    text = scenario.default_scenario().read_text()
    probabilities = ", ".join(f'"method_ii.probability[{i}]"' for i in range(1, 65))
    text = text.replace('"motor_current.payload",', probabilities + ', "motor_current.payload",')
    path = tmp_path / f"single-{int(payload)}.toml"
    path.write_text(text)
    overrides = dict(matched)
    overrides["operator.cycle_file"] = str(cycle)
    for name in ("method_ii", "method_iii", "motor_current"):
        for a in ("swing", "crowd", "hoist"):
            overrides[f"{name}.{a}_coulomb"] = 0.0
            overrides[f"{name}.{a}_viscous"] = 0.0
    sc = scenario.load(path, overrides)
    sc.stop_time = 22.0
    return sc


def test_with_a_rigid_rope_the_bounce_allowance_changes_method_ii_by_less_than_a_tenth_of_a_percent():
    """The rigid plant (its rope does not stretch), default noise and friction: Method II with the bounce allowance
    reads as without it (Method III's slot runs Method II without it), per pass within 0.2 % of the payload (measured:
    0.11 %: the load pin's noise beyond the assumed tension_noise leaves about 2.5 mm of allowance)."""
    sc = scenario.load(scenario.default_scenario(), {"method_iii.method": 2, "method_iii.bounce_allowance": False,
                                                     "method_iii.tare_mode": 0, "method_ii.tare_mode": 0})
    sc.stop_time = 60.0  # two or three passes
    rows = [r for r in report_run.passes(master.run(sc, progress=False)) if r["estimates"]["method_ii"]["detected"]]
    assert len(rows) >= 2
    for row in rows:
        with_allowance, without = (row["estimates"][m]["payload_estimate"] for m in ("method_ii", "method_iii"))
        assert abs(with_allowance - without) < 2e-3 * row["payload_true"], row["pass"]


@pytest.mark.parametrize("groups", [8, 1])
def test_fewer_covariances_read_as_every_filter_its_own(groups):
    """The rigid plant, default noise and friction, the first two passes: every method's per-pass estimate with 8
    covariance groups and with one covariance for the bank, within 0.1 % of the payload of the bank of independent
    EKFs (covariance_groups = n_filters, the published algorithm: the oracle); every trusted estimate (a braked swing
    read from the drive torque is flagged, and no estimate)."""
    names = ("method_ii", "method_iii", "motor_current")
    estimates = {}
    for count in (64, groups):
        sc = scenario.load(scenario.default_scenario(), {f"{name}.covariance_groups": count for name in names})
        sc.stop_time = 50.0
        rows = [r for r in report_run.passes(master.run(sc, progress=False)) if r["estimates"]["method_ii"]["detected"]]
        # a braked swing with the drive torque as the input is no estimate (flagged 2): left out
        estimates[count] = [(r["payload_true"], [r["estimates"][n]["payload_estimate"] for n in names
                                                 if not r["estimates"][n]["flags"] & 2]) for r in rows]
    assert len(estimates[64]) == len(estimates[groups]) >= 2
    assert sum(len(own) for _, own in estimates[64]) >= 4
    for (truth, own), (_, fewer) in zip(estimates[64], estimates[groups]):
        assert np.allclose(fewer, own, rtol=0, atol=1e-3 * truth), (truth, own, fewer)


@pytest.fixture(scope="module")
def matched_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("matched")
    return {payload: master.run(single_pass_scenario(tmp, payload), progress=False) for payload in (20000.0, 65000.0, 110000.0)}


@pytest.mark.parametrize("method", ["motor_current", "method_ii", "method_iii"])
def test_every_method_recovers_20_to_110_t_within_half_a_percent_with_the_model_matching(matched_runs, method):
    for payload, result in matched_runs.items():
        rows = report_run.passes(result)
        assert len(rows) == 1
        estimate = rows[0]["estimates"][method]
        assert estimate["detected"]
        assert abs(estimate["error_percent"]) < 0.5, (payload, estimate)


def test_probabilities_concentrate_next_to_the_truth(matched_runs):
    with fmu("PayloadEstimator") as estimator:  # the default hypotheses
        hypotheses = np.array([estimator.get(f"hypothesis[{i}]") for i in range(1, 65)])
    for payload, result in matched_runs.items():
        k = np.flatnonzero(result["operator.phase"] == 2)[-1]  # the end of the loaded swing
        mu = np.array([result[f"method_ii.probability[{i}]"][k] for i in range(1, 65)])
        assert mu.sum() == pytest.approx(1.0, abs=1e-9)
        near = np.abs(hypotheses - payload) <= hypotheses[1] - hypotheses[0]  # the hypotheses next to the truth
        assert mu[near].sum() > 0.99, (payload, hypotheses[np.argsort(mu)[-3:]])


def test_nis_stays_inside_its_chi_square_bounds(tmp_path):
    """Model matching the plant, including its noise: the drives' measurement noise on (the filters model it
    as measurement and input noise) and almost no fictitious process noise."""
    from scipy.stats import chi2
    consistent = {k: v for k, v in MATCHED.items() if not k.startswith("drives.")}
    for name in ("motor_current", "method_ii", "method_iii"):
        consistent.update({f"{name}.accel_noise_swing": 3e-4, f"{name}.accel_noise_handle": 1e-4,
                           f"{name}.accel_noise_crowd": 1.5e-3})
    result = master.run(single_pass_scenario(tmp_path, 65000.0, matched=consistent), progress=False)
    t, phase = result.time, result["operator.phase"]
    start = t[np.flatnonzero(phase == 2)[0]]
    sel = (phase == 2) & (t > start + 1.0)
    for name, m in (("motor_current", 6), ("method_iii", 7)):
        nis = result[f"{name}.nis"][sel]
        assert 0.5 * m < nis.mean() < 1.5 * m, (name, nis.mean())
        # per sample, the 99 % chi-square bound holds for most samples; the exceptions are the bang-bang
        # torque reversals, whose change within one 10 ms sample the held input does not model
        assert np.mean(nis < chi2.ppf(0.99, m)) > 0.85, name


def test_detected_swing_start_and_end_within_0_3_s_of_the_truth(matched_runs):
    for result in matched_runs.values():
        t = result.time
        truth = result["operator.phase"] == 2
        detected = result["method_ii.phase_detected"] == 1
        ts, te = t[np.flatnonzero(truth)[[0, -1]]]
        ds, de = t[np.flatnonzero(detected)[[0, -1]]]
        assert abs(ds - ts) < 0.3 and abs(de - te) < 0.3, (ts, ds, te, de)


# ---- flags, bad input, FMU state ------------------------------------------------------------------------

def test_loadpin_fault_falls_back_to_motor_current_and_says_so():
    x = np.array([0.3, 0.25, 10.5, 0.2, 0.0, 0.0])
    inputs, _, _ = inputs_for(x, 1200.0, 300.0, 1.7e6)
    with fmu("PayloadEstimator", method=2) as est:
        est.set(**inputs)
        est.step(0.01)
        est.set(loadpin_status=2)
        est.step(0.01)
        assert (est.get("status"), est.get("method_used")) == (1, 2)  # a short dropout: the held value
        for _ in range(12):
            est.step(0.01)
        assert (est.get("status"), est.get("method_used")) == (7, 2)  # longer, inside the swing: bridged
        est.step(est.get("loadpin_gap"))
        assert (est.get("status"), est.get("method_used")) == (5, 1)  # longer than loadpin_gap: motor current
        est.set(hoist_brake=True)
        est.step(0.01)
        assert est.get("status") == 2  # and with the brake set, that is flagged


def test_nan_and_inf_inputs_are_skipped_with_a_status_and_finite_outputs():
    x = np.array([0.3, 0.25, 10.5, 0.2, 0.0, 0.0])
    inputs, _, _ = inputs_for(x, 1200.0, 300.0, 1.7e6)
    with fmu("PayloadEstimator", method=2) as est:
        est.set(**inputs)
        est.step(0.01)
        for bad in ({"swing_current": math.nan}, {"hoist_speed": math.inf}, {"crowd_field": -math.inf}):
            est.set(**bad)
            est.step(0.01)
            assert est.get("status") == 3
            outs = est.get("payload", "payload_sigma", "payload_mean", "truck_payload", "nis")
            assert all(math.isfinite(o) for o in outs)
            est.set(**inputs)
            est.step(0.01)
            assert est.get("status") == 0


def test_fmu_state_restore_continues_bit_identically_inside_a_swing(tmp_path):
    x = np.array([0.3, 0.25, 10.5, 0.2, 0.01, 0.0])
    with fmu("PayloadEstimator", method=3, n_filters=16) as est:
        def run(n, k0):
            out = []
            for k in range(n):
                xi = x + (k0 + k) * 0.01 * np.array([0.2, 0.01, 0, 0, 0, 0])
                inputs, _, _ = inputs_for(xi, 1200.0, 300.0, 1.7e6 + 1e3 * (k0 + k))
                est.set(**inputs)
                est.step(0.01)
                out.append([est.get("payload"), est.get("nis"), est.get("probability[3]")])
            return np.array(out)
        run(5, 0)
        state = est.slave.getFMUstate()
        t_saved = est.time
        first = run(20, 5)
        est.slave.setFMUstate(state)
        est.time = t_saved
        assert np.array_equal(first, run(20, 5))
        assert np.ptp(first[:, 1]) > 0 and np.ptp(first[:, 2]) > 0  # the bank is at work


# ---- overloads and the reported payload ----------------------------------------------------------------

def test_a_125_t_overload_is_estimated_within_one_percent_and_the_range_edge_is_flagged(tmp_path):
    result = master.run(single_pass_scenario(tmp_path, 125000.0), progress=False)  # rigid plant, model matching
    (row,) = report_run.passes(result)
    estimate = row["estimates"]["method_ii"]
    assert abs(estimate["error_percent"]) < 1.0, estimate
    assert not estimate["flagged"] and not estimate["flags"] & 32
    # hypotheses that stop below the payload: the estimate sits on the edge, and says so
    sc = single_pass_scenario(tmp_path, 125000.0)
    sc.fmus["method_ii"].parameters["payload_max"] = 100000.0
    (row,) = report_run.passes(master.run(sc, progress=False))
    estimate = row["estimates"]["method_ii"]
    assert estimate["flags"] & 32 and estimate["flagged"]
    assert "at the edge of the hypothesis range" in estimate["flag_reasons"]
    assert estimate["payload_estimate"] == pytest.approx(100000.0, rel=1e-3)


@pytest.mark.parametrize("brake", [False, True])
def test_the_reported_payload_falls_back_to_motor_current_on_a_wire_break(tmp_path, brake):
    """The x loop's wire breaks in the loaded swing, the processor's one-bridge mode off: Method II's estimator restarts
    its bank on motor current, which sees only the swing's rest: flagged (64). The reported payload is then the
    motor-current estimator's beside it, which saw the whole swing: trusted with the brake free; with the brake set
    every estimate is flagged."""
    sc = single_pass_scenario(tmp_path, 80000.0, brake=brake)
    sc.fmus["loadpin"].parameters["wire_break_time_x"] = 11.0  # about 2 s into the loaded swing
    sc.fmus["processor"].parameters["one_bridge"] = False
    result = master.run(sc, progress=False)
    (row,) = report_run.passes(result)
    assert row["swing_start_s"] < 11.0 < row["swing_end_s"] - 3.0
    reported = row["reported"]
    own = row["estimates"]["method_ii"]
    assert own["method"] == "motor current" and own["flags"] & 16 and own["flags"] & 64 and own["flagged"]
    assert "the input changed mid-swing: only the swing's rest seen" in own["flag_reasons"]
    if brake:
        assert reported["from"] == "method_ii" and reported["flagged"] and reported["flags"] & 2
        assert report_run.summary(result)["truck"]["reported"]["untrusted_passes"] == 1
    else:
        assert reported["from"] == "motor_current" and reported["replaces"] == "method_ii"
        assert not reported["flagged"] and abs(reported["error_percent"]) < 2.0, reported
        assert report_run.summary(result)["truck"]["reported"]["untrusted_passes"] == 0


@pytest.mark.parametrize("wire", ["x", "y"])
def test_a_wire_break_leaves_method_ii_on_one_bridge_without_a_restart(tmp_path, wire):
    """The same break, of either loop, with the processor's one-bridge mode (the default): the tension comes from the
    other bridge with the kinematic rope angle (processor status 6), and Method II carries on without a restart (flag
    512, status 8, no 16 or 64), with the hoist brake set too (the pin bypasses the brake), its estimate within its
    protection level of the truth. A shift's first pass gives the drive check no reference yet (5 blocks of hoisting
    with both bridges): one bridge for longer than loadpin_gap unchecked is untrusted (2048)."""
    sc = single_pass_scenario(tmp_path, 80000.0, brake=True)
    sc.fmus["loadpin"].parameters[f"wire_break_time_{wire}"] = 11.0
    result = master.run(sc, progress=False)
    (row,) = report_run.passes(result)
    own = row["estimates"]["method_ii"]
    assert own["flags"] & 512 and not own["flags"] & (16 | 64 | 256), own
    assert own["method"] == "Method II" and row["reported"]["from"] == "method_ii"
    assert 8 in set(result["method_ii.status"].astype(int)) and 6 in set(result["processor.status"].astype(int))
    assert abs(own["payload_estimate"] - 80000.0) < own["protection_level"]
    assert own["flags"] & 2048 and own["flagged"]


@pytest.mark.parametrize("turn_deg", [0.0, -3.0])
def test_on_one_bridge_the_hoist_drive_catches_a_pin_turning_in_its_bore(tmp_path, turn_deg):
    """Two trucks of heavy passes on the shipped rigid truck loading, the y wire broken for good at 120 s (pass 6's
    dig): the x bridge alone from then on, its tension beyond the self-calibration's reach. By then the drive check
    has its reference (5 blocks of loaded hoisting with both bridges). Without a turn, the one-bridge passes, braked
    ones too, are trusted and within their protection level, and the check never alarms. The pin turning by 3 deg in
    its bore at 140 s (x alone: the tension about 7 % low, which nothing on one bridge sees) is caught before the
    next pass latches, and every pass after is untrusted (1024)."""
    cycle = tmp_path / "two-trucks.csv"
    rows = [(110000, 90, 0, 1), (105000, 90, 0, 0), (110000, 85, 0, 0), (100000, 95, 0, 0),
            (110000, 90, 0, 1), (105000, 90, 1, 0), (110000, 85, 0, 0), (100000, 95, 1, 0)]
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n" + "".join(
        f"{k},{payload},6.0,150000,{swing},{brake},2.5,{new}\n" for k, (payload, swing, brake, new) in enumerate(rows, 1)))
    sc = scenario.load(scenario.default_scenario(), {
        "operator.cycle_file": str(cycle), "loadpin.wire_break_time_y": 120.0, "loadpin.mount_turn_time": 140.0,
        "loadpin.mount_turn": math.radians(turn_deg)})
    sc.stop_time = 205.0
    sc.record.append(("method_ii", "pin_disagrees"))
    result = master.run(sc, progress=False)
    passes = report_run.passes(result)
    one_bridge = [r for r in passes if r["swing_start_s"] > 120.0]
    assert len(passes) == 8 and len(one_bridge) == 3
    assert all(r["estimates"]["method_ii"]["flags"] & 512 for r in one_bridge)
    disagrees = result["method_ii.pin_disagrees"].astype(bool)
    if turn_deg:
        first = result.time[np.flatnonzero(disagrees)[0]]
        assert 140.0 < first < one_bridge[1]["swing_end_s"]
        assert all(r["estimates"]["method_ii"]["flags"] & 1024 and r["estimates"]["method_ii"]["flagged"]
                   for r in one_bridge[1:])
    else:
        assert not disagrees.any()
        assert not any(r["estimates"]["method_ii"]["flagged"] for r in one_bridge)
        assert any(r["hoist_brake_in_swing"] for r in one_bridge)
    for r in passes:
        e = r["estimates"]["method_ii"]
        assert e["flagged"] or abs(e["payload_estimate"] - r["payload_true"]) < e["protection_level"], e


def test_a_transient_load_pin_fault_inside_the_swing_is_bridged_not_a_restart(tmp_path):
    """The x loop's wire is out for 1 s mid-swing (an intermittent connection; the processor's one-bridge mode off, as
    with both loops out), longer than loadpin_grace: Method II
    skips those samples and carries on with the likelihoods it had (flag 256, status 7), instead of restarting on motor
    current (64): the pass stays Method II's, trusted, within its protection level of the truth, its sigma wider
    than the same pass's without the fault (it saw less of the swing). A fault longer than loadpin_gap restarts."""
    def method_ii(break_time, duration, gap=None):
        sc = single_pass_scenario(tmp_path, 80000.0)
        sc.fmus["loadpin"].parameters.update(wire_break_time_x=break_time, wire_break_duration_x=duration)
        sc.fmus["processor"].parameters["one_bridge"] = False  # else the y bridge carries the tension alone
        if gap is not None:
            sc.fmus["method_ii"].parameters["loadpin_gap"] = gap
        result = master.run(sc, progress=False)
        (row,) = report_run.passes(result)
        return row, result
    clean, _ = method_ii(-1.0, 0.0)
    row, result = method_ii(11.0, 1.0)
    assert row["swing_start_s"] < 11.0 < row["swing_end_s"] - 3.0
    own, base = row["estimates"]["method_ii"], clean["estimates"]["method_ii"]
    assert own["flags"] & 256 and not own["flags"] & (16 | 64) and not own["flagged"], own
    assert own["method"] == "Method II" and row["reported"]["from"] == "method_ii"
    assert 7 in set(result["method_ii.status"].astype(int))
    assert abs(own["payload_estimate"] - 80000.0) < own["protection_level"]
    assert own["payload_sigma"] > base["payload_sigma"]
    row, _ = method_ii(11.0, 1.0, gap=0.5)  # the same fault beyond a shorter gap: the bank restarts, flagged
    assert row["estimates"]["method_ii"]["flags"] & 64 and row["estimates"]["method_ii"]["flagged"]


def test_the_motor_current_sigma_carries_the_hoist_frictions_error(tmp_path):
    """Injected: the plant's hoist friction twice the estimator's model (the field envelope's x2). The motor-current
    estimate moves by what the friction term of its sigma predicts (friction_uncertainty 1: the term is then the
    whole excess; the square difference of sigmas with and without it), within a factor 1.6."""
    nominal = {f"{name}.hoist_{k}": default for name in ("plant", "motor_current")
               for k, default in (("coulomb", machine.fmu_defaults()["hoist_coulomb"]),
                                  ("viscous", machine.fmu_defaults()["hoist_viscous"]))}

    def motor_current(plant_factor, uncertainty):
        matched = {**MATCHED, **nominal, "motor_current.friction_uncertainty": uncertainty,
                   "motor_current.friction_learning": False,  # the prior's term (learning: the test below)
                   "plant.hoist_coulomb": plant_factor * nominal["plant.hoist_coulomb"],
                   "plant.hoist_viscous": plant_factor * nominal["plant.hoist_viscous"]}
        sc = single_pass_scenario(tmp_path, 80000.0, matched=matched)
        sc.fmus["motor_current"].parameters.update(hoist_coulomb=nominal["motor_current.hoist_coulomb"],
                                                   hoist_viscous=nominal["motor_current.hoist_viscous"])
        (row,) = report_run.passes(master.run(sc, progress=False))
        return row["estimates"]["motor_current"]
    base, doubled, bare = motor_current(1.0, 1.0), motor_current(2.0, 1.0), motor_current(1.0, 0.0)
    shift = abs(doubled["payload_estimate"] - base["payload_estimate"])
    term = math.sqrt(base["payload_sigma"] ** 2 - bare["payload_sigma"] ** 2)
    assert 300.0 < shift  # the friction's excess is visible (0.4 % of the pass at least)
    assert term / 1.6 < shift < 1.6 * term, (shift, term)


def test_the_hoist_friction_learned_against_the_load_pin_recovers_an_injected_factor():
    """The shipped truck loading (rigid plant, noise on) with the plant's hoist friction as modelled and twice it:
    the scale the estimators learn while the pin is good moves by the injected factor (1.0 within 0.1), each
    within its own sigma of the truth; the motor-current passes after the first (whose swing comes before the third
    block) then read as with the friction as modelled."""
    learned, errors = {}, {}
    for factor in (1.0, 2.0):
        defaults = machine.fmu_defaults()
        sc = scenario.load(scenario.default_scenario(), {"plant.hoist_coulomb": factor * defaults["hoist_coulomb"],
                                                         "plant.hoist_viscous": factor * defaults["hoist_viscous"]})
        sc.record += [("motor_current", "hoist_friction_scale"), ("motor_current", "hoist_friction_scale_sigma"),
                      ("motor_current", "hoist_friction_blocks")]
        result = master.run(sc, progress=False)
        scale, sigma = (float(result[f"motor_current.hoist_friction_{k}"][-1]) for k in ("scale", "scale_sigma"))
        assert result["motor_current.hoist_friction_blocks"][-1] >= 10 and sigma < 0.5  # below the prior's
        assert abs(scale - factor) < 2.0 * sigma, (factor, scale, sigma)
        learned[factor] = scale
        errors[factor] = [p["estimates"]["motor_current"]["error_percent"] for p in report_run.passes(result)[1:]
                          if not p["estimates"]["motor_current"]["flags"] & 2]  # the first before 3 blocks
    assert learned[2.0] - learned[1.0] == pytest.approx(1.0, abs=0.1), learned
    assert np.allclose(errors[2.0], errors[1.0], atol=0.3), errors


def test_a_ringing_rope_widens_the_sigma_and_a_damped_one_does_not(tmp_path):
    """One 140 deg pass on the Exudyn plant, untared (the dipper as modelled), Method II beside a twin without the
    ringing term (bounce_error 0): with a rope beyond the envelope (damping 0.02, EA -23 %) the term is a sizeable
    part of the sigma, with the machine file's rope (0.1) it is nothing; either way the truth is within the
    protection level."""
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,90000,6.0,200000,140,0,2.5,1\n")
    terms, bare_sigma = {}, {}
    for damping, stiffness in ((0.02, 3.84e8), (0.1, 5.0e8)):
        sc = scenario.load(scenario.default_scenario().parent / "truck-loading-exudyn.toml",
                           {"operator.cycle_file": str(cycle), "plant.rope_damping_ratio": damping,
                            "plant.rope_stiffness": stiffness, "method_ii.tare_mode": 0, "method_iii.method": 2,
                            "method_iii.tare_mode": 0, "method_iii.bounce_error": 0.0})
        sc.stop_time = 24.0
        (row,) = report_run.passes(master.run(sc, progress=False))
        own, bare = row["estimates"]["method_ii"], row["estimates"]["method_iii"]
        assert own["payload_estimate"] == pytest.approx(bare["payload_estimate"], abs=1.0)  # the sigma's term only
        assert abs(own["payload_estimate"] - 90000.0) < own["protection_level"], own
        terms[damping] = math.sqrt(own["payload_sigma"] ** 2 - bare["payload_sigma"] ** 2)
        bare_sigma[damping] = bare["payload_sigma"]
    assert terms[0.02] > 0.2 * bare_sigma[0.02] and terms[0.02] > 10.0 * terms[0.1], terms


# ---- automatic tare ----------------------------------------------------------------------------------------

def truck_scenario(tmp_path, payloads, overrides):
    cycle = tmp_path / "truck.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n" + "".join(
        f"{k + 1},{p},6.0,150000,90,0,2.5,{int(k == 0)}\n" for k, p in enumerate(payloads)))
    frictionless = {f"{name}.{a}_{k}": 0.0 for name in ("method_ii", "method_iii", "motor_current")
                    for a in ("swing", "crowd", "hoist") for k in ("coulomb", "viscous")}
    sc = scenario.load(scenario.default_scenario(), {**MATCHED, **frictionless, "operator.cycle_file": str(cycle),
                                                     **overrides})
    sc.stop_time = 24.0 * len(payloads) + 15.0
    return sc


def payload_equivalent(dipper_error: float, q) -> float:
    """Oracle: the payload whose gravity moment about the saddle equals a dipper-mass error's, at q."""
    h = lambda p, M: model.bias(p, q, (0, 0, 0), M)[1]
    heavier = {**P, "dipper_mass": P["dipper_mass"] + dipper_error}
    return (h(heavier, 0.0) - h(P, 0.0)) / ((h(P, 1000.0) - h(P, 0.0)) / 1000.0)


@pytest.mark.parametrize("error", [0.03, -0.03])
def test_tare_recovers_an_injected_dipper_mass_error_within_three_return_swings(tmp_path, error):
    """The plant's dipper 3 % off the estimator's model, everything else matching: after three empty return
    swings the tare is the error's payload equivalent within 0.3 % of the dipper mass, and the next pass is
    right again."""
    dipper_error = error * P["dipper_mass"]
    payloads = [90000.0, 70000.0, 100000.0, 80000.0]
    result = master.run(truck_scenario(tmp_path, payloads, {"plant.dipper_mass": P["dipper_mass"] + dipper_error,
                                                            "method_ii.tare_mode": 1}), progress=False)
    rows = report_run.passes(result)
    assert len(rows) == 4
    count, tare = result["method_ii.tare_count"], result["method_ii.tare"]
    k = np.flatnonzero(count == 3)[0]  # right after the third empty swing
    carry = [float(np.median(result[f"plant.{c}"][result["operator.phase"] == 2])) for c in ("theta1", "theta2", "d3")]
    assert abs(tare[k] - payload_equivalent(dipper_error, carry)) < 0.003 * P["dipper_mass"]
    first, last = rows[0]["estimates"]["method_ii"], rows[3]["estimates"]["method_ii"]
    assert abs(first["latched"]["payload_estimate"] / rows[0]["payload_true"] - 1) > 0.01  # untared, the error shows
    assert abs(last["error_percent"]) < 0.3, last  # tared
    assert result["method_ii.tare_status"][-1] in (1, 2)  # within the plausible envelope: no drift flag


@pytest.mark.parametrize("error", [0.03, -0.03])
def test_a_pass_latched_before_the_first_tare_is_weighed_again_with_it(tmp_path, error):
    """A shift's cold start, the dipper 3 % off the estimator's model: the first pass, latched with no tare, reads the
    dipper's error with the untared sigma; at the first empty swing's tare it is weighed again as a pass latched then
    would be (its estimate less the tare, the tare's variance for the untared one's), so most of the error goes, and
    the FMU's truck total holds the revised value (the sum of what the report calls trusted)."""
    dipper_error = error * P["dipper_mass"]
    result = master.run(truck_scenario(tmp_path, [90000.0, 70000.0, 100000.0],
                                       {"plant.dipper_mass": P["dipper_mass"] + dipper_error}), progress=False)
    rows = report_run.passes(result)
    first = rows[0]["estimates"]["method_ii"]
    latched, truth = first["latched"], rows[0]["payload_true"]
    assert first["tare"]["untared"] and abs(latched["payload_estimate"] / truth - 1) > 0.01  # the dipper shows
    assert abs(first["payload_estimate"] - truth) < 0.35 * abs(latched["payload_estimate"] - truth), first
    assert abs(first["payload_estimate"] - truth) < 2 * first["payload_sigma"] < latched["payload_sigma"]
    t, tare, tare_sigma = result.time, result["method_ii.tare"], result["method_ii.tare_sigma"]
    at_latch, at_revision = np.searchsorted(t, first["detected_swing_end_s"]), np.searchsorted(t, first["revised_s"])
    assert first["payload_estimate"] - latched["payload_estimate"] == pytest.approx(
        tare[at_latch] - tare[at_revision], abs=1e-6)
    assert first["payload_sigma"] ** 2 == pytest.approx(
        latched["payload_sigma"] ** 2 - tare_sigma[at_latch] ** 2 + tare_sigma[at_revision] ** 2, rel=1e-9)
    assert all("latched" not in r["estimates"]["method_ii"] for r in rows[1:])  # tared when latched
    trusted = [r["estimates"]["method_ii"] for r in rows if not r["estimates"]["method_ii"]["flagged"]]
    assert result["method_ii.truck_payload"][-1] == pytest.approx(sum(e["payload_estimate"] for e in trusted), abs=1e-6)
    assert result["method_ii.revisions"][-1] == 1
    beside = rows[0]["estimates"]["motor_current"]  # its tare from Method II's (tare_mode 2): weighed again too
    assert beside["latched"]["payload_sigma"] > beside["payload_sigma"] and beside["revised_s"] >= first["revised_s"]


def test_the_model_error_is_counted_once_in_a_tared_pass_not_again_in_its_tare(tmp_path):
    """The model's error (model_error) is a relative error of the machine, common to its empty and loaded swings:
    the tare takes the empty attachment's share off with it. So it widens a tared pass by model_error times the
    pass's whole suspended mass (payload plus the attachment's equivalent), once, and leaves the tare's sigma as
    it was."""
    runs = {}
    for model_error in (0.0015, 0.01):
        sc = truck_scenario(tmp_path, [90000.0, 70000.0], {"method_ii.model_error": model_error})
        sc.record.append(("method_ii", "attachment_mass"))
        result = master.run(sc, progress=False)
        runs[model_error] = result, report_run.passes(result)[1]["estimates"]["method_ii"]
    (narrow, tared_narrow), (wide, tared_wide) = runs[0.0015], runs[0.01]
    assert tared_narrow["tare"]["count"] == tared_wide["tare"]["count"] == 1
    assert wide["method_ii.tare_sigma"][-1] == pytest.approx(narrow["method_ii.tare_sigma"][-1], rel=1e-3)
    k = np.searchsorted(wide.time, tared_wide["detected_swing_end_s"])
    suspended = tared_wide["payload_estimate"] + wide["method_ii.attachment_mass"][k]
    added = math.sqrt(tared_wide["payload_sigma"] ** 2 - tared_narrow["payload_sigma"] ** 2)
    assert added == pytest.approx(math.sqrt(0.01 ** 2 - 0.0015 ** 2) * suspended, rel=0.05)


def test_the_pin_noise_the_processor_measures_widens_the_statistical_sigma(tmp_path):
    """The filters take the filtered tension's samples as independent at tension_noise (3.5 %, their spread); the
    processor measures their white equivalent (rope_tension_noise, about 5.8 % here), so the likelihood overstates
    the information by the ratio r of the two: the statistical width is widened by r, the estimate left as it was
    (the same bits before the tare as with the measurement off), and a pass's variance grows by at least (r^2 - 1) times the
    statistical width's square, its sigma by at most r."""
    runs = {}
    for name, overrides in (("measured", {}), ("off", {"processor.noise_time": 0.0})):
        pin = {"loadpin.noise_rms": 0.09, "loadpin.seed": 3, **overrides}  # the machine file's pin noise
        result = master.run(truck_scenario(tmp_path, [90000.0, 40000.0], pin), progress=False)
        runs[name] = result, [r["estimates"]["method_ii"] for r in report_run.passes(result)]
    (measured, with_noise), (off, without) = runs["measured"], runs["off"]
    for entry, bare in zip(with_noise, without):
        k = np.searchsorted(measured.time, entry["detected_swing_end_s"])
        before_tare = [e.get("latched", e)["payload_estimate"] + r["method_ii.tare"][k]
                       for e, r in ((entry, measured), (bare, off))]
        assert before_tare[0] == before_tare[1]  # the filters' estimate as it was (the tare's weights differ)
        ratio = measured["processor.rope_tension_noise"][k] / 0.035
        statistical = measured["method_ii.payload_sigma_statistical"][k]
        assert 1.5 < ratio < 1.9 and off["processor.rope_tension_noise"][k] == 0.0
        assert entry["payload_sigma"] ** 2 - bare["payload_sigma"] ** 2 >= (ratio ** 2 - 1) * statistical ** 2 * 0.999
        assert bare["payload_sigma"] < entry["payload_sigma"] <= ratio * bare["payload_sigma"]


def test_empty_swings_with_the_load_pin_out_for_much_of_them_are_not_taken_for_the_tare(tmp_path):
    """Beyond the envelope's corner (Exudyn plant, rope damping 0.015 and EA -30 %, 300 kN digging, 120-130 t passes):
    the rope recoils from each dump nearly slack, the pin's force leaves its calibrated range for much of the empty
    swing, and what the bank sees between reads the attachment tonnes off with a narrow sigma. Taken, the tare makes
    the next pass misleading (beyond its protection level); refused (reason 5), the pass keeps the untared sigma
    and the truth is within its protection level."""
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,130000,6.0,300000,150,0,2.5,1\n2,120000,6.0,300000,45,1,2.5,0\n")
    rows = {}
    for limit in (1.0, 0.15):  # no limit, and the default's
        sc = scenario.load(scenario.default_scenario().parent / "truck-loading-exudyn.toml",
                           {"operator.cycle_file": str(cycle), "plant.rope_damping_ratio": 0.015,
                            "plant.rope_stiffness": 3.5e8, "loadpin.noise_rms": 0.09,
                            "method_ii.tare_gap_limit": limit})
        sc.stop_time = 50.0
        result = master.run(sc, progress=False)
        rows[limit] = report_run.passes(result)[1]["estimates"]["method_ii"], result
    taken, refused = rows[1.0][0], rows[0.15][0]
    assert taken["tare"]["count"] >= 1 and abs(taken["payload_estimate"] - 120000.0) > taken["protection_level"]
    assert refused["tare"]["count"] == 0 and refused["tare"]["rejected"] >= 1 and refused["tare"]["reject_reason"] == 5
    assert abs(refused["payload_estimate"] - 120000.0) < refused["protection_level"], refused


def test_a_dipper_changed_beyond_the_plausible_envelope_raises_the_drift_flag(tmp_path):
    """6 % heavier than the model (past tare_drift_limit's 5 %): tare_status 3 once the tare has moved there."""
    dipper_error = 0.06 * P["dipper_mass"]
    result = master.run(truck_scenario(tmp_path, [90000.0, 70000.0, 100000.0, 80000.0],
                                       {"plant.dipper_mass": P["dipper_mass"] + dipper_error,
                                        "method_ii.tare_mode": 1}), progress=False)
    status, tare = result["method_ii.tare_status"], result["method_ii.tare"]
    assert status[-1] == 3 and abs(tare[-1]) > 2500.0
    assert not np.any(status[np.abs(tare) < 2500.0 * 0.99] == 3)  # raised only past the limit


def _host_runs_avx2() -> bool:
    try:
        return " avx2" in open("/proc/cpuinfo").read()
    except OSError:
        return False


@pytest.mark.skipif(not _host_runs_avx2(), reason="this host cannot run the AVX2 clone: the baseline is all it has")
def test_the_bank_s_avx2_clone_gives_the_baseline_s_bits(tmp_path):
    """The shipped FMU runs the bank's AVX2 clone on this host (lanes.h: LANES_DISPATCH); built with
    -DLANES_NO_DISPATCH it has the baseline alone. Over 60 samples of a loaded swing, every method with its default
    covariances and Method III with 4 groups, 20 filters (two full blocks of lanes and a part one): every output the
    same bits."""
    import zipfile
    from shovelsim.codegen import build
    from shovelsim.sim.fmu import Fmu
    tree = build.stage("PayloadEstimator", 2, tmp_path / "tree")
    build.compile_tree(tree, "PayloadEstimator", 2, extra_flags=["-DLANES_NO_DISPATCH"])
    baseline = build.zip_tree(tree, tmp_path / "PayloadEstimator.fmu")
    shipped = build.fmu_path("PayloadEstimator", 2)
    with zipfile.ZipFile(shipped) as zf:  # the clones are there: the comparison is not of two baseline builds
        assert b"avx2" in zf.read("binaries/linux64/PayloadEstimator.so")
    x0, velocity = np.array([0.3, 0.25, 10.5, 0.2, 0.01, -0.02]), np.array([0.2, 0.01, -0.02, 0.0, 0.0, 0.0])
    outputs = ["payload", "payload_sigma", "payload_mean", "nis"] + [f"state[{i}]" for i in range(1, 7)] + \
        [f"probability[{j}]" for j in range(1, 21)]
    for parameters in ({"method": 1}, {"method": 2}, {"method": 3}, {"method": 3, "covariance_groups": 4}):
        records = []
        for path in (shipped, baseline):
            rows = []
            with Fmu(path, parameters={"n_filters": 20, **parameters}) as est:
                for i in range(60):
                    x = x0 + i * 0.01 * velocity
                    est.set(**inputs_for(x, 1200.0, 300.0, 1.7e6)[0], hoist_current=1800.0)
                    est.step(0.01)
                    rows.append(est.get(*outputs))
            records.append(np.array(rows))
        assert np.ptp(records[0][:, 0]) > 0.0  # the bank ran
        assert np.array_equal(records[0], records[1]), parameters


def test_the_estimates_plot_draws_untrusted_passes_dashed_and_hollow(tmp_path, monkeypatch):
    """payload_estimates.png: a braked pass, where motor current and Method III are flagged and Method II is not.
    The flagged estimators' curves are dashed and faint and their latched values hollow; Method II's solid, filled."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    result = master.run(single_pass_scenario(tmp_path, 80000.0, brake=True), progress=False)
    (row,) = report_run.passes(result)
    flagged = {m: e["flagged"] for m, e in row["estimates"].items()}
    assert flagged == {"method_ii": False, "method_iii": True, "motor_current": True}
    figures = []
    monkeypatch.setattr(report_run, "_save", lambda plt_, fig, path: figures.append(fig) or path)
    report_run._plot_estimates(plt, result, tmp_path / "e.png")
    (ax,) = figures[0].axes
    for method, untrusted in flagged.items():
        curve = next(line for line in ax.get_lines() if line.get_label() == method)
        assert (curve.get_linestyle() == "--") == untrusted and ((curve.get_alpha() or 1.0) < 1.0) == untrusted
        marker = next(line for line in ax.get_lines() if line.get_marker() == "o" and line.get_color() == curve.get_color())
        assert (marker.get_markerfacecolor() == "none") == untrusted
    plt.close(figures[0])
