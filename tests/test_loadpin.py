"""LoadPinSensor and LoadPinProcessor against independent oracles: hand-computed stage I,
force-balance formulas, scipy.optimize.root on the same bilinear table, scipy.signal.firwin /
lfilter, the analytic alignment error, and the report's noise levels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import root
from scipy.signal import firwin, lfilter

from shovelsim.studies import calibration
from shovelsim.studies.alignment import tension_ratio
from shovelsim.studies.loadpin_chain import STEADY_WINDOWS, pin_force, run_chain, static_error, steady_statistics

from conftest import PHI, PSI1, PSI2, fmu, vm_from_bridge

GRID = calibration.grid()
LOADS, BETAS, VX, VY = GRID


def bilinear(P, beta):
    """Independent bilinear interpolation of the calibration grid (oracle)."""
    i = min(max(np.searchsorted(LOADS, P, side="right") - 1, 0), len(LOADS) - 2)
    j = min(max(np.searchsorted(BETAS, beta, side="right") - 1, 0), len(BETAS) - 2)
    t = (P - LOADS[i]) / (LOADS[i + 1] - LOADS[i])
    u = (beta - BETAS[j]) / (BETAS[j + 1] - BETAS[j])
    out = []
    for V in (VX, VY):
        out.append((1 - t) * (1 - u) * V[j, i] + t * (1 - u) * V[j, i + 1] + (1 - t) * u * V[j + 1, i] + t * u * V[j + 1, i + 1])
    return np.array(out)


def process(proc, vm_x, vm_y):
    proc.set(Vm_x=vm_x, Vm_y=vm_y)
    proc.step(proc.get("sample_period"))
    return dict(zip(["P", "beta", "T", "alpha", "wrap", "it", "status", "lx", "ly", "bx", "by"],
                    proc.get("pin_force", "load_angle", "rope_tension", "rope_angle", "wrap_angle", "iterations",
                             "status", "loop_state_x", "loop_state_y", "bridge_x", "bridge_y")))


# ---- calibration ---------------------------------------------------------------------------------

def test_committed_calibration_table_regenerates_identically(tmp_path):
    path = calibration.write_csv(calibration.rig_readings(), tmp_path / "cal.csv")
    assert path.read_text() == calibration.CALIBRATION_CSV.read_text()


def test_calibration_surfaces_are_curved_and_gains_match_the_fmu():
    kx, ky = calibration.least_squares_gains()
    with fmu("LoadPinProcessor") as p:
        assert p.get("gain_x") == pytest.approx(kx, rel=1e-12)
        assert p.get("gain_y") == pytest.approx(ky, rel=1e-12)
        assert (p.get("grid_loads"), p.get("grid_angles")) == (11, len(BETAS))
    P, B = np.meshgrid(LOADS, BETAS)
    linear_error = np.abs(kx * VX - P * np.cos(B)).max() / LOADS[-1]
    assert linear_error > 0.01  # no constant gain fits: the surfaces are curved and cross-sensitive
    assert 1.3e-3 < VY.max() < 1.7e-3  # about 1.5 mV/V near 1e7 N


def test_broken_calibration_file_is_a_clear_error(tmp_path):
    from shovelsim.sim.fmu import FmuError
    bad = tmp_path / "bad.csv"
    text = calibration.CALIBRATION_CSV.read_text().splitlines()
    bad.write_text("\n".join(l for l in text if not l.startswith("48,3000000.0")) + "\n")
    with pytest.raises(FmuError, match=r"no reading at beta 48 deg, load 3e\+06 N"):
        fmu("LoadPinProcessor", calibration_file=str(bad))
    bad.write_text("beta,load\n1,2\n")
    with pytest.raises(FmuError, match="expected the header"):
        fmu("LoadPinProcessor", calibration_file=str(bad))
    with pytest.raises(FmuError, match="cannot be opened"):
        fmu("LoadPinProcessor", calibration_file=str(tmp_path / "missing.csv"))


# ---- sensor -------------------------------------------------------------------------------------

def true_pin(px, py, v):
    u, w = px / 1e7, py / 1e7
    bx = v["sx"] * (u - 0.05 * u * abs(u) + 0.02 * u ** 3 + 0.08 * w - 0.03 * u * w)
    by = v["sy"] * (w - 0.04 * w * abs(w) + 0.015 * w ** 3 + 0.06 * u + 0.025 * u * w)
    return bx, by


@pytest.mark.parametrize("version", [2, 3])
def test_sensor_true_pin_and_conditioner_by_hand(version):
    with fmu("LoadPinSensor", version, noise_rms=0.0, conditioner_accuracy=0.0) as s:
        for P, theta in ((3e6, 1.2), (8e6, 0.7), (0.5e6, 1.4)):
            s.set(force_x=P * math.cos(theta), force_y=P * math.sin(theta))
            s.step(1e-3)
            beta = theta - PSI2
            bx, by = true_pin(P * math.cos(beta), P * math.sin(beta), {"sx": 1.6e-3, "sy": 1.55e-3})
            assert s.get("bridge_x") == pytest.approx(bx, rel=1e-12)
            assert s.get("bridge_y") == pytest.approx(by, rel=1e-12)
            assert s.get("current_x") == pytest.approx(4e-3 + 16e-3 * bx * 10 / 0.02, rel=1e-12)
            assert s.get("Vm_y") == pytest.approx((4e-3 + 16e-3 * by * 10 / 0.02) * 250, rel=1e-12)
            assert s.get("load_angle_true") == pytest.approx(beta, abs=1e-12)


def test_sensor_noise_is_reproducible_per_seed_and_at_its_level():
    def run(seed):
        with fmu("LoadPinSensor", seed=seed, force_x=1e6, force_y=3e6) as s:
            out = []
            for _ in range(4000):
                s.step(1e-3)
                out.append(s.get("bridge_x", "bridge_y"))
        return np.array(out)
    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    rel = a.std(axis=0) / a.mean(axis=0)
    assert np.all((rel > 0.085) & (rel < 0.095))  # the report's 8.5-10 % bridge noise, default 9 %
    rho = np.corrcoef(a[:, 0], a[:, 1])[0, 1]
    assert rho == pytest.approx(-0.3, abs=0.05)


def test_sensor_faults_wire_break_drift_saturation():
    with fmu("LoadPinSensor", noise_rms=0.0, wire_break_time_y=0.005, offset_drift_x=1e-4,
             bridge_limit=1.0e-3, force_x=1e6, force_y=9e6) as s:
        for _ in range(10):
            s.step(1e-3)
        assert s.get("current_y") == 0.0 and s.get("Vm_y") == 0.0  # broken wire from 5 ms on
        clean_x = true_pin(*(lambda P, b: (P * math.cos(b), P * math.sin(b)))(math.hypot(1e6, 9e6),
                                                                             math.atan2(9e6, 1e6) - PSI2),
                           {"sx": 1.6e-3, "sy": 1.55e-3})[0]
        assert s.get("bridge_x") == pytest.approx(min(clean_x + 1e-4 * 0.01, 1e-3), rel=1e-9)
    with fmu("LoadPinSensor", noise_rms=0.0, bridge_limit=0.5e-3, force_x=0.0, force_y=9e6) as s:
        s.step(1e-3)
        assert s.get("bridge_y") == 0.5e-3  # the amplifier saturates
    with fmu("LoadPinSensor", noise_rms=0.0, force_x=0.0, force_y=-5e6) as s:
        s.step(1e-3)
        assert s.get("current_y") == pytest.approx(3.8e-3)  # the conditioner saturates at the NE 43 edge


# ---- processor: stage I ----------------------------------------------------------------------------

@pytest.mark.parametrize("current_mA, state", [
    (0.0, 3), (3.6 - 1e-6, 3), (3.6, 1), (3.7, 1), (3.8 - 1e-6, 1), (3.8, 0), (4.0, 0), (12.0, 0),
    (20.5, 0), (20.5 + 1e-6, 2), (21.0, 2), (21.0 + 1e-6, 4), (25.0, 4)])
def test_stage_one_namur_ne43_band_edges(current_mA, state):
    with fmu("LoadPinProcessor") as p:
        r = process(p, current_mA * 1e-3 * 250.0, 12e-3 * 250.0)
        assert r["lx"] == state and r["ly"] == 0
        expected_status = {0: None, 1: 1, 2: 1, 3: 2, 4: 2}[state]
        if expected_status is not None:
            assert r["status"] == expected_status


def test_stage_one_bridge_voltage_by_hand():
    with fmu("LoadPinProcessor") as p:
        r = process(p, 2.2, 3.4)  # 8.8 mA and 13.6 mA
        assert r["bx"] == pytest.approx((8.8e-3 - 4e-3) * 0.02 / 16e-3 / 10.0, rel=1e-12)  # 0.6 mV/V
        assert r["by"] == pytest.approx((13.6e-3 - 4e-3) * 0.02 / 16e-3 / 10.0, rel=1e-12)  # 1.2 mV/V


# ---- processor: stage II and III ---------------------------------------------------------------------

def scipy_solution(V, seed):
    sol = root(lambda x: (bilinear(x[0] * 1e7, x[1]) - V) * 1e3, [seed[0] / 1e7, seed[1]], method="hybr", tol=1e-12)
    # the table is only piecewise smooth, so judge scipy by its residual rather than its success flag
    residual = np.hypot(*(bilinear(sol.x[0] * 1e7, sol.x[1]) - V))
    return sol.x[0] * 1e7, sol.x[1], residual < 1e-10


def test_newton_raphson_on_grid_points_and_random_points_against_scipy_root():
    rng = np.random.default_rng(42)
    points = [(P, b) for P in LOADS if P >= 1e6 for b in BETAS]  # every grid point with an observable angle
    points += list(zip(rng.uniform(0.5e6, LOADS[-1], 1000), rng.uniform(BETAS[0], BETAS[-1], 1000)))
    results = {}
    for solver in (1, 2):
        with fmu("LoadPinProcessor", solver=solver, table_model=1) as p:
            its, failures, worst = [], 0, (0.0, 0.0)
            for P, b in points:
                V = bilinear(P, b)
                r = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
                if r["status"] != 0:
                    failures += 1
                    continue
                its.append(r["it"])
                worst = (max(worst[0], abs(r["P"] / P - 1)), max(worst[1], abs(math.degrees(r["beta"] - b))))
            results[solver] = (np.array(its), failures, worst)
    its2, failures2, worst2 = results[2]
    assert failures2 == 0
    assert worst2[0] < 1e-3 and worst2[1] < 0.05  # 0.1 % and 0.05 deg
    its1, failures1, worst1 = results[1]
    assert worst1[0] < 1e-3 and worst1[1] < 0.05
    assert its2.mean() <= its1.mean()  # the improved solver converges where Algorithm 1 does, in no more steps
    print(f"\nAlgorithm 1: {failures1} failures, iterations mean {its1.mean():.2f} max {its1.max()}; "
          f"projected Newton: {failures2} failures, mean {its2.mean():.2f} max {its2.max()} ({len(points)} points)")
    # scipy on the same table, from the same least-squares seed, agrees with the FMU
    with fmu("LoadPinProcessor", table_model=1) as p:
        kx, ky = p.get("gain_x"), p.get("gain_y")
        for P, b in points[::25]:
            V = bilinear(P, b)
            r = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
            Ps, bs, ok = scipy_solution(V, (math.hypot(kx * V[0], ky * V[1]), math.atan2(ky * V[1], kx * V[0])))
            assert ok
            assert r["P"] == pytest.approx(Ps, rel=1e-5) and r["beta"] == pytest.approx(bs, abs=2e-5)  # 0.001 deg: the FMU stops at 1e-9 V/V


def test_stage_three_force_balance():
    with fmu("LoadPinProcessor") as p:
        for P, b in ((3e6, math.radians(55)), (6e6, math.radians(45)), (1e6, math.radians(30))):
            V = bilinear(P, b)
            r = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
            alpha = 2 * (r["beta"] - PHI)
            assert r["alpha"] == pytest.approx(alpha, abs=1e-12)
            assert r["wrap"] == pytest.approx(math.pi - alpha, abs=1e-12)
            assert r["T"] == pytest.approx(r["P"] / (2 * math.cos(alpha / 2)), rel=1e-12)
            # the report's form: Tp = (Px^2 + Py^2) / (2 Px) (cos phi + cos(phi + alpha)) / (1 + cos alpha),
            # with Px, Py in the frame whose x is the cabin-side leg's direction turned back by phi
            px, py = r["P"] * math.cos(r["beta"]), r["P"] * math.sin(r["beta"])
            T_report = (px ** 2 + py ** 2) / (2 * px) * (math.cos(PHI) + math.cos(PHI + alpha)) / (1 + math.cos(alpha))
            assert r["T"] == pytest.approx(T_report, rel=1e-9)
            # the resultant of two rope-tension vectors along the legs gives back P and its direction
            legs = r["T"] * (np.array([math.cos(PSI1), math.sin(PSI1)]) + np.array([math.cos(PSI1 + alpha), math.sin(PSI1 + alpha)]))
            assert np.hypot(*legs) == pytest.approx(r["P"], rel=1e-12)
            assert math.atan2(legs[1], legs[0]) - PSI2 == pytest.approx(r["beta"], abs=1e-12)


# ---- filter --------------------------------------------------------------------------------------

def test_fir_taps_and_output_equal_scipy():
    rng = np.random.default_rng(3)
    with fmu("LoadPinProcessor") as p:
        T, Tf, A, Af = [], [], [], []
        for k in range(200):
            tension, alpha = rng.uniform(1e6, 3e6), math.radians(rng.uniform(55, 80))
            fx, fy = pin_force(tension, alpha)
            with fmu("LoadPinSensor", noise_rms=0.0, force_x=float(fx), force_y=float(fy)) as s:
                vm = s.get("Vm_x", "Vm_y")
            p.set(Vm_x=vm[0], Vm_y=vm[1])
            p.step(0.01)
            t, tf, a, af = p.get("rope_tension", "rope_tension_filtered", "rope_angle", "rope_angle_filtered")
            T.append(t), Tf.append(tf), A.append(a), Af.append(af)
        taps = firwin(9, 18.0, window=("kaiser", 5.0), fs=100.0)
        # the first output (at t = 0) saw the start input (no load, held zero), so compare from sample 1 on
        T, Tf, A, Af = (np.array(x) for x in (T, Tf, A, Af))
        assert np.allclose(lfilter(taps, 1.0, T), Tf, rtol=1e-12, atol=1e-6)
        assert np.allclose(lfilter(taps, 1.0, A), Af, rtol=1e-12, atol=1e-15)
        # recover the taps from the response (Toeplitz least squares) and compare with firwin
        X = np.array([[T[k - m] if k - m >= 0 else 0.0 for m in range(9)] for k in range(len(T))])
        recovered = np.linalg.lstsq(X, Tf, rcond=None)[0]
        assert np.max(np.abs(recovered - taps)) < 1e-12


# ---- sensor to processor --------------------------------------------------------------------------

def test_round_trip_over_the_working_range_noise_off():
    """The chain's own error: the cubic calibration surface within 0.2 % over the working range (the
    report's bilinear one within 0.5 %), against the force balance of the truth."""
    assert static_error({"table_model": 2})["max_percent"] < 0.2
    assert static_error({"table_model": 1})["max_percent"] < 0.5
    rng = np.random.default_rng(5)
    worst = 0.0
    with fmu("LoadPinProcessor", table_model=1) as p:
        for P, beta in zip(rng.uniform(0.5e6, 9e6, 300), np.radians(rng.uniform(24.5, 65.5, 300))):
            theta = beta + PSI2
            with fmu("LoadPinSensor", noise_rms=0.0, force_x=P * math.cos(theta), force_y=P * math.sin(theta)) as s:
                vm = s.get("Vm_x", "Vm_y")
            r = process(p, *vm)
            assert r["status"] == 0
            alpha = 2 * (beta - PHI)
            worst = max(worst, abs(r["T"] / (P / (2 * math.cos(alpha / 2))) - 1))
    assert worst < 0.005


def test_noise_levels_after_processing():
    stats = steady_statistics(run_chain(stop_time=20.0, progress=False), windows=((14.0, 20.0),))[0]
    assert 5.0 < stats["pin_force_noise_percent"] < 6.5       # report: 5-6 % on force
    assert 7.0 < stats["load_angle_noise_percent"] < 9.0      # report: 8 % on angle
    ratio = stats["tension_noise_filtered_percent"] / stats["tension_noise_raw_percent"]
    assert 0.45 < ratio < 0.65                                # report: 5-6 % -> 3 % through the FIR
    assert abs(stats["tension_error_filtered_percent"]) < 1.5


def test_alignment_sensitivity_follows_the_analytic_error():
    dphi = np.arange(-5.0, 5.01, 1.0)
    worst = 0.0
    for alpha_deg in (56.5, 73.0, 84.0):
        ratio = tension_ratio(dphi, alpha_deg)
        half = math.radians(alpha_deg) / 2
        analytic = np.cos(half) / np.cos(half - np.radians(dphi))
        assert np.allclose(ratio, analytic, rtol=3e-3)
        slope = abs(ratio[-1] - ratio[0]) / 10 * 100  # % per deg
        assert 0.4 < slope < 2.0
        worst = max(worst, ratio[0] - 1)
    assert worst > 0.085  # about 9 % at -5 deg near the worst calibrated case (report: over 10 %)


# ---- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("version", [2, 3])
def test_bad_input_holds_the_last_good_value(version):
    with fmu("LoadPinProcessor", version) as p:
        V = bilinear(3e6, math.radians(55))
        good = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
        assert good["status"] == 0
        cases = [((math.nan, 3.0), 4), ((math.inf, 3.0), 4), ((2.0, -math.inf), 4), ((0.0, 3.0), 2),
                 ((25e-3 * 250, 3.0), 2), ((vm_from_bridge(V[0]), 20.7e-3 * 250), 1)]
        # just outside the grid: beta 1.5 deg beyond its last angle and P 10.3 MN
        for P, b in ((3e6, math.radians(BETAS[-1] + 1.5)), (10.3e6, math.radians(50))):
            W = bilinear(P, b)
            cases.append(((vm_from_bridge(W[0]), vm_from_bridge(W[1])), 1))
        for (vx, vy), status in cases:
            r = process(p, vx, vy)
            assert r["status"] == status, (vx, vy)
            for key in ("P", "beta", "T", "alpha", "wrap"):
                assert r[key] == good[key] and math.isfinite(r[key])
            filtered = p.get("rope_tension_filtered", "rope_angle_filtered", "bridge_x", "bridge_y")
            assert all(math.isfinite(x) for x in filtered)
        again = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
        assert again["status"] == 0 and again["T"] == good["T"]


@pytest.mark.parametrize("filter_position", [1, 2])
def test_the_filtered_outputs_say_settling_until_the_filter_holds_good_samples_only(filter_position):
    """After the start and after a fault the FIR still holds what came before (its zero start, a held value):
    filtered_status is 5 for fir_order samples, then 0, and from then on the filtered tension of a constant load is
    the unfiltered one (the FIR's gain at DC is 1), so no value the filter has not finished with is called good."""
    with fmu("LoadPinProcessor", filter_position=filter_position) as p:
        order = int(p.get("fir_order"))
        V = bilinear(3e6, math.radians(55))
        good = (vm_from_bridge(V[0]), vm_from_bridge(V[1]))

        def settle():
            for k in range(order):
                assert process(p, *good)["status"] == 0 and p.get("filtered_status") == 5, k
            r = process(p, *good)
            assert p.get("filtered_status") == 0
            assert p.get("rope_tension_filtered") == pytest.approx(r["T"], rel=1e-9)
        settle()
        for _ in range(3):  # a loop fault: the sample's status, then settling again
            process(p, 0.0, good[1])
            assert p.get("filtered_status") == 2
        settle()


def test_sensor_intermittent_wire_and_a_pin_turning_in_its_bore():
    with fmu("LoadPinSensor", noise_rms=0.0, wire_break_time_x=0.005, wire_break_duration_x=0.003,
             mount_turn_time=0.004, mount_turn=math.radians(2.0), force_x=1e6, force_y=2e6) as s:
        currents, angles = [], []
        for _ in range(10):
            s.step(1e-3)
            currents.append(s.get("current_x"))
            angles.append(s.get("load_angle_true"))
        assert [c == 0.0 for c in currents] == [False] * 4 + [True] * 3 + [False] * 3  # broken 5..8 ms only
        assert angles[2] - angles[4] == pytest.approx(math.radians(2.0), abs=1e-12)  # turned from 4 ms on


# ---- one bridge ----------------------------------------------------------------------------------

def pin_voltages(P, beta):
    """The noise-free sensor's loop voltages for pin force P [N] at load angle beta [rad] in the pin frame."""
    theta = beta + PSI2
    with fmu("LoadPinSensor", noise_rms=0.0, conditioner_accuracy=0.0, force_x=P * math.cos(theta),
             force_y=P * math.sin(theta)) as s:
        return list(s.get("Vm_x", "Vm_y"))


@pytest.mark.parametrize("lost", [0, 1])
def test_one_bridge_gives_the_tension_with_the_kinematic_angle(lost):
    """One loop out (its wire broken: 0 V) and the kinematic rope angle valid: the other bridge alone gives the
    tension (status 6), within 0.3 % of the force balance of the truth, P / (2 cos(alpha/2)), as both bridges do.
    Out of range where the load lies nearly across the remaining bridge's axis (cos 75 deg < 0.3 for x); a loop
    fault without a kinematic angle, or with one_bridge off; a loop out of range is no failure."""
    with fmu("LoadPinProcessor") as p:
        for P, beta_deg in ((3e6, 55.0), (1.2e6, 44.5), (7e6, 30.0), (4e6, 66.0), (3e6, 75.0)):
            beta = math.radians(beta_deg)
            alpha = 2 * (beta - PHI)  # no mounting offset, no swing
            truth = P / (2 * math.cos(alpha / 2))
            vm = pin_voltages(P, beta)
            p.set(kinematic_rope_angle=alpha, kinematic_valid=True)
            both = process(p, *vm)
            vm[lost] = 0.0
            one = process(p, *vm)
            assert both["status"] == 0 and both["T"] == pytest.approx(truth, rel=3e-3)
            if beta_deg == 75.0 and lost == 1:  # x alone, the load 75 deg off its axis
                assert one["status"] == 1 and one["T"] == both["T"]  # held
                continue
            assert one["status"] == 6, beta_deg
            assert one["T"] == pytest.approx(truth, rel=3e-3) and one["alpha"] == pytest.approx(alpha, abs=1e-12)
            assert one["P"] == pytest.approx(P, rel=3e-3) and one["beta"] == pytest.approx(beta, abs=1e-3)
            p.set(kinematic_valid=False)
            assert process(p, *vm)["status"] == 2
    # a loop out of range (above 20.5 mA: the load beyond the span) is a reading, not a failure: no one bridge
    with fmu("LoadPinProcessor") as p:
        vm = pin_voltages(3e6, math.radians(55.0))
        vm[lost] = 20.7e-3 * 250
        p.set(kinematic_rope_angle=2 * (math.radians(55.0) - PHI), kinematic_valid=True)
        assert process(p, *vm)["status"] == 1
    with fmu("LoadPinProcessor", one_bridge=False) as p:
        vm = pin_voltages(3e6, math.radians(55.0))
        vm[lost] = 0.0
        p.set(kinematic_rope_angle=2 * (math.radians(55.0) - PHI), kinematic_valid=True)
        assert process(p, *vm)["status"] == 2


def test_one_bridge_in_the_chain_its_noise_and_an_intermittent_wire():
    """The chain with the kinematic reference, filter_position 2. The y wire broken from 1 s: filtered_status 6 from
    then on; noise off, the filtered tension within 0.25 % of the truth in every steady window (both bridges: the
    table's own 0.1 %); at the default noise within 1.5 % and its noise 0.8..1.6 times both bridges' in the same
    windows (the estimator's one_bridge_noise is 1.3). The x wire out for 1 s at 20 s: the filtered tension never
    stops: 6 during it and for the filter's length after, never a fault or settling."""
    def run(**sensor):
        return run_chain(progress=False, kinematic=True, sensor_parameters=sensor,
                         processor_parameters={"filter_position": 2})
    quiet = run(noise_rms=0.0, wire_break_time_y=1.0)
    assert np.all(quiet.columns["filtered_status"][quiet.time > 1.2] == 6)
    for window in steady_statistics(quiet):
        assert abs(window["tension_error_filtered_percent"]) < 0.25, window
    both, one = steady_statistics(run()), steady_statistics(run(wire_break_time_y=1.0))
    for b, o in zip(both, one):
        assert abs(o["tension_error_filtered_percent"]) < 1.5, o
        assert 0.8 < o["tension_noise_filtered_percent"] / b["tension_noise_filtered_percent"] < 1.6, (b, o)
    flicker = run(wire_break_time_x=20.0, wire_break_duration_x=1.0)
    status, time = flicker.columns["filtered_status"], flicker.time
    after_start = time > 1.0
    assert set(np.unique(status[after_start]).astype(int)) == {0, 6}
    out = time[(status == 6) & after_start]
    assert 20.0 <= out[0] < 20.03 and 21.0 < out[-1] < 21.2


def test_status_before_any_good_sample_is_zero_output():
    with fmu("LoadPinProcessor", Vm_x=0.0, Vm_y=0.0) as p:
        assert p.get("status") == 2 and p.get("rope_tension") == 0.0 and p.get("wrap_angle") == 0.0


def test_filtering_the_bridges_removes_the_noise_bias_of_the_force_balance():
    """filter_position 2 filters the bridge outputs while the noise is still linear in them."""
    def bias(sensor=None, processor=None):
        stats = steady_statistics(run_chain(progress=False, sensor_parameters=sensor, processor_parameters=processor))
        return np.mean([r["tension_error_filtered_percent"] for r in stats]), np.mean(
            [r["tension_noise_filtered_percent"] for r in stats])
    clean, _ = bias(sensor={"noise_rms": 0.0})           # the table's own error
    after, noise_after = bias()                           # the report's arrangement
    before, noise_before = bias(processor={"filter_position": 2})
    assert after - clean > 0.5                            # biased high by the noise
    assert abs(before - clean) < 0.25                     # filtered first: unbiased within the noise of the mean
    assert noise_before < 1.1 * noise_after               # and as quiet


def test_the_cubic_calibration_surface_is_each_rotations_least_squares_cubic_through_zero():
    """Oracle: numpy's least squares on the same averaged grid, then cubic Lagrange polynomials over the 4 x 4
    nearest grid points (numpy.polyfit through 4 points)."""
    s = LOADS / LOADS[-1]
    basis = np.stack([s, s ** 2, s ** 3], axis=1)
    fitted = [np.array([basis @ np.linalg.lstsq(basis, row, rcond=None)[0] for row in V]) for V in (VX, VY)]
    residual = math.sqrt(np.mean([np.mean((F - V) ** 2) for F, V in zip(fitted, (VX, VY))]))

    def lagrange(P, beta, F):
        i = min(max(np.searchsorted(LOADS, P, side="right") - 2, 0), len(LOADS) - 4)
        j = min(max(np.searchsorted(BETAS, beta, side="right") - 2, 0), len(BETAS) - 4)
        along = [np.polyval(np.polyfit(LOADS[i:i + 4] / 1e7, F[jj, i:i + 4], 3), P / 1e7) for jj in range(j, j + 4)]
        return np.polyval(np.polyfit(BETAS[j:j + 4], along, 3), beta)

    with fmu("LoadPinProcessor") as p:
        assert p.get("calibration_fit_residual") == pytest.approx(residual, rel=1e-9)
        for P, beta in ((3.1e6, math.radians(53.0)), (1.2e6, math.radians(44.5)), (8.7e6, math.radians(27.0))):
            V = [lagrange(P, beta, F) for F in fitted]
            r = process(p, vm_from_bridge(V[0]), vm_from_bridge(V[1]))
            assert r["status"] == 0
            assert r["P"] == pytest.approx(P, rel=1e-6) and r["beta"] == pytest.approx(beta, abs=1e-6)


def test_the_sheave_centripetal_force_is_taken_off_the_pin_force():
    """The pin carries the sheave: under swing it reads m w^2 r less towards the cabin than the ropes pull
    (the plants' pin force, tested there); the processor adds it back from the swing motor speed."""
    tension, alpha = 2.0e6, math.radians(72.0)
    mass, radius, ratio, speed = 5362.0, 17.64, 245.0, 90.0  # top swing speed at the motor
    fx, fy = pin_force(tension, alpha)
    fx -= mass * (speed / ratio) ** 2 * radius
    results = {}
    for sheave_mass in (mass, 0.0):
        with fmu("LoadPinProcessor", sheave_mass=sheave_mass, sheave_swing_radius=radius, swing_ratio=ratio) as p:
            with fmu("LoadPinSensor", noise_rms=0.0, conditioner_accuracy=0.0, force_x=fx, force_y=fy) as s:
                vm = s.get("Vm_x", "Vm_y")
            p.set(swing_motor_speed=speed)
            results[sheave_mass] = process(p, *vm)
    assert results[mass]["T"] == pytest.approx(tension, rel=2e-3)
    assert results[mass]["alpha"] == pytest.approx(alpha, abs=math.radians(0.05))
    assert abs(results[0.0]["alpha"] - alpha) > math.radians(0.3)  # uncorrected: the angle is off by ~0.3 deg


@pytest.mark.parametrize("offset_deg", [-3.0, 3.0])
def test_self_calibration_recovers_an_injected_mounting_offset(offset_deg):
    sensor = {"mount_angle": PSI2 + math.radians(offset_deg)}
    quiet = run_chain(progress=False, kinematic=True, sensor_parameters={**sensor, "noise_rms": 0.0},
                      processor_parameters={"filter_position": 2})
    offset, sigma = np.degrees(quiet.columns["mount_offset"]), np.degrees(quiet.columns["mount_offset_sigma"])
    loaded = quiet.time > 7.0  # from the first loaded second on (the profile loads the pin at 4..7 s)
    assert np.all(np.abs(offset[loaded] - offset_deg) < 0.1)
    assert quiet.columns["alignment_status"][-1] == 0 and quiet.columns["alignment_jumps"][-1] == 0
    carry = (quiet.time > 28) & (quiet.time < 34)  # steady, right-angled: the rope tension is right again
    error = quiet.columns["rope_tension_filtered"][carry] / quiet.columns["tension_true"][carry] - 1
    assert np.max(np.abs(error)) < 0.003
    # without the self-calibration, the analytic alignment error remains
    fixed = run_chain(progress=False, kinematic=True, sensor_parameters={**sensor, "noise_rms": 0.0},
                      processor_parameters={"filter_position": 2, "self_calibration": False})
    assert abs(fixed.columns["rope_tension_filtered"][carry].mean() / quiet.columns["tension_true"][carry].mean() - 1) > 0.02
    # with the default noise: within 3 of its own sigmas, and that sigma within 0.12 deg after the profile
    noisy = run_chain(progress=False, kinematic=True, sensor_parameters=sensor, processor_parameters={"filter_position": 2})
    offset, sigma = np.degrees(noisy.columns["mount_offset"][-1]), np.degrees(noisy.columns["mount_offset_sigma"][-1])
    assert abs(offset - offset_deg) < 3 * sigma and sigma < 0.12


def test_self_calibration_flags_a_pin_turning_in_its_bore_and_converges_again():
    run = run_chain(progress=False, kinematic=True, pin_turn=(20.0, math.radians(1.5)),
                    sensor_parameters={"noise_rms": 0.05}, processor_parameters={"filter_position": 2})
    c, t = run.columns, run.time
    assert np.all(c["alignment_jumps"][t < 20.0] == 0)
    turned = np.flatnonzero(c["alignment_jumps"] > 0)
    assert turned.size and 20.0 < t[turned[0]] < 23.0  # seen within 3 s
    assert c["alignment_status"][turned[0]] == 3 and c["alignment_jumps"][-1] == 1
    assert abs(math.degrees(c["mount_offset"][-1]) - 1.5) < 3 * math.degrees(c["mount_offset_sigma"][-1])


def test_self_calibration_starts_from_the_previous_shift_and_holds_it_without_a_reference():
    offset = math.radians(2.0)
    run = run_chain(stop_time=20.0, progress=False, kinematic=False,
                    sensor_parameters={"noise_rms": 0.0, "mount_angle": PSI2 + offset},
                    processor_parameters={"filter_position": 2, "mount_offset_start": offset,
                                          "mount_offset_start_sigma": math.radians(0.05)})
    c = run.columns
    assert np.all(c["mount_offset"] == offset) and np.all(c["alignment_status"] == 2)  # no reference: held
    carry = (run.time > 14) & (run.time < 20)  # the carry, with a rope bounce: its mean (the FIR delays it)
    assert abs(c["rope_tension_filtered"][carry].mean() / c["tension_true"][carry].mean() - 1) < 0.003


@pytest.mark.parametrize("noise", [0.05, 0.09])
def test_the_processor_measures_the_tension_noise_and_its_white_equivalent(noise):
    """rope_tension_noise against numpy on the same run: the raw tension's relative spread per sample in the
    profile's steady windows (within 10 %), which is also the filtered tension's white equivalent: the spread of
    its means over 0.5 s blocks times the root of the block's length (within 35 %: some 40 blocks), though its own
    per-sample spread is far smaller. Noise off, it reads next to nothing through the profile's moves and bounce."""
    run = run_chain(sensor_parameters={"noise_rms": noise}, progress=False)
    c, t = run.columns, run.time
    raw, filtered, block = [], [], 50
    for t0, t1 in ((t0 + 0.5, t1) for t0, t1 in STEADY_WINDOWS):  # the filter flushed
        sel = (t >= t0) & (t <= t1)
        truth = c["tension_true"][sel]
        raw.append(c["rope_tension"][sel] / truth - 1)
        error = c["rope_tension_filtered"][sel] / truth - 1
        means = error[:len(error) // block * block].reshape(-1, block).mean(axis=1)
        filtered.append(means - means.mean())
    raw_sigma = float(np.sqrt(np.mean(np.concatenate([r - r.mean() for r in raw]) ** 2)))
    white = float(np.sqrt(np.mean(np.concatenate(filtered) ** 2) * block))
    measured = float(np.median(c["rope_tension_noise"][t > 5.0]))
    assert measured == pytest.approx(raw_sigma, rel=0.10)
    assert white == pytest.approx(measured, rel=0.35)
    per_sample = float(np.std(np.concatenate([c["rope_tension_filtered"][(t >= a + 0.5) & (t <= b)] /
                                              c["tension_true"][(t >= a + 0.5) & (t <= b)] for a, b in STEADY_WINDOWS])))
    assert per_sample < 0.75 * measured
    assert c["rope_tension_noise"][t < 0.5].max() == 0.0  # no figure before 1 s of samples
    quiet = run_chain(sensor_parameters={"noise_rms": 0.0}, progress=False).columns["rope_tension_noise"]
    assert quiet[-1] < 0.05 * measured
