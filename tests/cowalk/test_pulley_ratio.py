"""The pulley-ratio optimiser (paper §II.C, Eq. 6-8), held to our own analysis of Winter's data."""

import numpy as np
import pytest

from cowalk.actuator import ActuatorLimits
from cowalk.cable_differential import PulleyRatios
from cowalk.design_spec import design_load
from cowalk.pulley_ratio import (
    OptimizationResult,
    cost_landscape,
    evaluate,
    normalised_trajectories,
    optimize,
)

PAPER_OPTIMUM = PulleyRatios(1.88, 0.67)


@pytest.fixture(scope="module")
def default_result() -> OptimizationResult:
    return optimize()


def test_equal_ratios_overload_pulley_a_as_the_paper_says() -> None:
    # Paper Fig. 4a: at 1:1 the torque required exceeds the actuator limit.
    result = evaluate(PulleyRatios(1.0, 1.0))
    assert result.j == pytest.approx(2.113, abs=0.005)
    assert result.pulley_a.peak_torque_nm == pytest.approx(46.7, abs=0.2)
    assert result.pulley_a.peak_torque_nm > 31.25


def test_minimum_reaches_the_heel_strike_floor(default_result: OptimizationResult) -> None:
    assert default_result.j_min == pytest.approx(1.842, abs=0.002)
    assert default_result.j_floor == pytest.approx(57.57 / 31.25, abs=1e-3)
    assert default_result.j_min >= default_result.j_floor - 1e-9


def test_papers_optimum_lies_inside_the_optimal_region(default_result: OptimizationResult) -> None:
    region = default_result.optimal_region
    assert region.contains(PAPER_OPTIMUM)
    assert region.contains(PulleyRatios())  # the built 1.86 / 0.64 too
    assert evaluate(PAPER_OPTIMUM).j <= default_result.j_min + region.tolerance


def test_optimal_region_is_flat_and_wide(default_result: OptimizationResult) -> None:
    region = default_result.optimal_region
    assert region.gamma_a[1] - region.gamma_a[0] > 0.2
    assert region.gamma_b[1] - region.gamma_b[0] > 0.5
    # Its corners of our analysis: γa ≈ 1.84-2.23, γb ≈ 0.43-1.50.
    assert region.gamma_a == pytest.approx((1.84, 2.23), abs=0.02)
    assert region.gamma_b == pytest.approx((0.44, 1.50), abs=0.02)


def test_chosen_point_is_optimal_and_within_the_limits(default_result: OptimizationResult) -> None:
    chosen = default_result.chosen
    assert default_result.optimal_region.contains(chosen.ratios)
    assert chosen.j <= default_result.j_min + 1e-3
    assert chosen.pulley_a.nu_max <= 1.0
    assert chosen.pulley_b.nu_max <= 1.0


def test_tie_break_balances_the_two_pulleys(default_result: OptimizationResult) -> None:
    chosen = default_result.chosen
    assert chosen.pulley_a.nu_max == pytest.approx(chosen.pulley_b.nu_max, abs=2e-3)


def test_slow_actuator_has_a_unique_optimum_near_1_30_0_63() -> None:
    result = optimize(limits=ActuatorLimits(speed_limit_rad_s=7.49))
    assert result.j_min == pytest.approx(2.016, abs=0.005)
    assert result.argmin.gamma_a == pytest.approx(1.30, abs=0.02)
    assert result.argmin.gamma_b == pytest.approx(0.63, abs=0.02)
    region = result.optimal_region
    assert region.gamma_a[1] - region.gamma_a[0] < 0.02
    assert region.gamma_b[1] - region.gamma_b[0] < 0.02


def test_landscape_agrees_with_pointwise_evaluation() -> None:
    rng = np.random.default_rng(7)
    gamma_a = rng.uniform(0.1, 4.0, 6)
    gamma_b = rng.uniform(0.1, 4.0, 5)
    limits = ActuatorLimits(torque_limit_nm=25.0, speed_limit_rad_s=10.0)
    land = cost_landscape(gamma_a, gamma_b, limits=limits)
    for i, a in enumerate(gamma_a):
        for j, b in enumerate(gamma_b):
            assert land.j[i, j] == pytest.approx(evaluate(PulleyRatios(a, b), limits=limits).j)


def test_normalised_trajectories_peak_at_the_evaluated_loads() -> None:
    ratios = PulleyRatios(1.5, 0.8)
    nu_a, _ = normalised_trajectories(ratios)
    result = evaluate(ratios)
    assert np.abs(nu_a).max() == pytest.approx(result.pulley_a.nu_max)
    assert np.abs(nu_a[:, 1]).max() * 31.25 == pytest.approx(result.pulley_a.peak_torque_nm)


def test_minimum_is_no_worse_than_a_dense_random_search() -> None:
    rng = np.random.default_rng(3)
    samples = rng.uniform(0.05, 4.0, size=(4000, 2))
    limits = ActuatorLimits(speed_limit_rad_s=7.49)
    best = min(evaluate(PulleyRatios(a, b), limits=limits).j for a, b in samples)
    assert optimize(limits=limits).j_min <= best + 1e-9


def test_a_valley_narrower_than_the_grid_still_gives_a_region_holding_the_best_grid_point() -> None:
    # A light user on a very slow actuator: Nelder-Mead finds J* below every grid point by more than the
    # tolerance (a valley narrower than the fine step); the region once came out empty and raised.
    result = optimize(load=design_load(mass_kg=20.0), limits=ActuatorLimits(speed_limit_rad_s=3.0))
    region = result.optimal_region
    assert region.n_points >= 1
    assert region.gamma_a[0] <= result.chosen.ratios.gamma_a <= region.gamma_a[1]
    assert region.gamma_b[0] <= result.chosen.ratios.gamma_b <= region.gamma_b[1]
    assert result.j_min <= result.chosen.j
