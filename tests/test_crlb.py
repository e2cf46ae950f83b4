"""The Cramér-Rao bound of each pass (shovelsim.studies.crlb): its recursion against closed forms, its step against
10 ms, information that never decreases, the run's summary and the campaign's efficiency."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shovelsim.sim import engine, scenario
from shovelsim.studies import campaign_report, crlb, report_run


def test_a_static_mass_weighed_under_gaussian_force_noise_is_bounded_by_sigma_over_root_n():
    """m constant, each sample measures m g + v, v ~ N(0, sigma^2): 1/B_N = 1/B_0 + N g^2 / sigma^2 (the closed form;
    with a prior of no information, sigma / (g sqrt(N)))."""
    g, sigma, prior = 9.81, 2000.0, 1e12
    B = np.array([[prior]])
    for n in range(1, 401):
        B = crlb.information_step(B, np.eye(1), np.zeros((1, 1)), np.array([[g]]), np.array([sigma ** 2]))
        if n in (1, 10, 400):
            assert B[0, 0] == pytest.approx(1.0 / (1.0 / prior + n * g ** 2 / sigma ** 2), rel=1e-9)
    assert math.sqrt(B[0, 0]) == pytest.approx(sigma / (g * math.sqrt(400)), rel=1e-6)


def test_a_random_walk_observed_in_noise_reaches_the_riccati_equations_fixed_point():
    """x_{k+1} = x_k + w (variance q), z = x + v (variance r): the bound's steady prediction P solves
    P = P - P^2 / (P + r) + q, i.e. P = (q + sqrt(q^2 + 4 q r)) / 2, and the filtered one P r / (P + r)."""
    q, r = 0.3, 2.0
    B = np.array([[100.0]])
    for _ in range(500):
        B = crlb.information_step(B, np.eye(1), np.array([[q]]), np.eye(1), np.array([r]))
    predicted = (q + math.sqrt(q * q + 4 * q * r)) / 2
    assert B[0, 0] == pytest.approx(predicted * r / (predicted + r), rel=1e-9)


@pytest.fixture(scope="module")
def truck():
    sc = scenario.load(scenario.default_scenario())
    result = engine.run(sc, progress=False)
    return result, report_run.passes(result)


def test_the_bound_steps_every_0_1_s_as_it_would_every_10_ms_and_information_never_decreases(truck):
    result, rows = truck
    columns = {key: result.by_role(*key) for key in crlb.RECORD}
    noise = crlb.noise_of(result.scenario.fmus["method_ii"])
    row = rows[2]
    start, end = row["swing_start_s"], row["swing_end_s"]
    coarse = crlb.pass_bound(result.time, columns, start, end, row["payload_true"], noise)
    fine = crlb.pass_bound(result.time, columns, start, end, row["payload_true"], noise, step=0.01)
    assert coarse == pytest.approx(fine, rel=0.02)
    halves = [crlb.pass_bound(result.time, columns, start, start + f * (end - start), row["payload_true"], noise)
              for f in (0.25, 0.5, 1.0)]
    assert halves[0] > halves[1] > halves[2] == pytest.approx(coarse)  # a longer swing: more information
    assert 0.0005 < coarse / row["payload_true"] < 0.01  # 0.05..1 %: the sensors' stated noise over a swing


def test_the_run_summary_carries_each_passes_bound_under_the_pins_measured_noise(truck):
    """summary.json: pass_crlb_sigma per loaded pass, under the load pin's noise as the processor measured it (its
    white equivalent, about 5.8 %). Under the estimator's own tension_noise (3.5 %, the same model with the same
    noise) the bound lies below the Method II filter's own statistical sigma of a tared pass; under the pin's real
    noise it is higher, by less than the noises' ratio (the resolvers' information is the same)."""
    result, rows = truck
    s = report_run.summary(result, report_run.pass_bounds(result))
    bounds = [r["pass_crlb_sigma"] for r in s["passes"]]
    assert all(b is not None and b > 0 for b in bounds)
    columns = {key: result.by_role(*key) for key in crlb.RECORD}
    own_noise = crlb.noise_of(result.scenario.fmus["method_ii"])
    latch = [k for k in report_run._latches(result, "method_ii")]
    statistical = [float(result["method_ii.payload_sigma_statistical"][k]) for k in latch]
    for (start, end, mass, _), bound, sigma in list(zip(crlb.windows(result, rows), bounds, statistical))[1:]:
        own = crlb.pass_bound(result.time, columns, start, end, mass, own_noise)  # tared passes, as the filter sees
        ratio = crlb.measured_noise(result, start, end) / own_noise["tension_noise"]
        assert sigma >= 0.95 * own, (sigma, own)
        assert 1.5 < ratio < 1.9 and own < bound < ratio * own, (own, bound, ratio)


def test_efficiency_is_the_rms_error_over_the_rms_bound_of_the_trusted_passes():
    def row(error_kg, bound, flagged=False):
        return {"truth": 100000.0, "estimate": 100000.0 + error_kg, "error": error_kg / 1000.0, "sigma": 500.0,
                "flagged": flagged, "missed": False, "settle_s": None, "crlb": bound}
    rows = [row(300.0, 200.0), row(-400.0, 100.0), row(5000.0, 100.0, flagged=True)]  # the flagged one left out
    stats = campaign_report._pass_statistics(rows)
    assert stats["efficiency"] == pytest.approx(math.sqrt((300 ** 2 + 400 ** 2) / 2) / math.sqrt((200 ** 2 + 100 ** 2) / 2))


def test_monte_carlo_on_the_rigid_plant_with_the_model_matching_stays_above_the_bound_and_near_it(tmp_path):
    """The same 90 t pass on the rigid plant, frictionless on both sides (the estimator's model is the plant's), the
    tare off, only the sensors' noise drawn anew (12 seeds): the spread of Method II's estimates is a lower bound's
    business, so it is not below the bound under the pin's measured noise (within the spread's own 25 % sampling
    error at 12 draws), and an efficient filter stays near it (below twice); the bound at the filters' own 3.5 %,
    which takes the FIR's correlated samples as independent, lies below what the runs scatter by."""
    cycle = tmp_path / "cycle.csv"
    cycle.write_text("pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck\n"
                     "1,90000,6.0,150000,90,0,2.5,1\n")
    frictionless = {f"{role}.{a}_{k}": 0.0 for role in ("plant", "method_ii") for a in ("swing", "crowd", "hoist")
                    for k in ("coulomb", "viscous")}
    estimates, bounds, own_bounds = [], [], []
    for seed in range(1, 13):
        sc = scenario.load(scenario.default_scenario(), {
            **frictionless, "operator.cycle_file": str(cycle), "method_ii.tare_mode": 0, "loadpin.seed": seed,
            "drives.seed": seed, "loadpin.conditioner_accuracy": 0.0})
        sc.stop_time = 24.0
        result = engine.run(sc, progress=False)
        (row,) = report_run.passes(result)
        estimates.append(row["estimates"]["method_ii"]["payload_estimate"])
        (window,) = crlb.windows(result, [row])
        bounds.append(crlb.window_bound(result, *window))
        columns = {key: result.by_role(*key) for key in crlb.RECORD}
        own_bounds.append(crlb.pass_bound(result.time, columns, *window[:3], crlb.noise_of(sc.fmus["method_ii"])))
    spread, bound, own = float(np.std(estimates, ddof=1)), float(np.mean(bounds)), float(np.mean(own_bounds))
    assert 0.75 * bound < spread < 2.0 * bound, (spread, bound)
    assert own < 0.8 * bound and own < spread, (own, bound, spread)
