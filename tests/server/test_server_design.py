"""``GET /design/pulley-ratio``: the optimiser's answer through the API, bounded inputs, any login."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from cowalk.actuator import ActuatorLimits
from cowalk.cable_differential import PulleyRatios
from cowalk.design_spec import design_load
from cowalk.pulley_ratio import cost_landscape, evaluate
from tests.server.server_helpers import API, Headers

URL = f"{API}/design/pulley-ratio"


def test_defaults_give_the_flat_optimum_that_contains_the_built_ratios(
    client: TestClient, viewer_headers: Headers
) -> None:
    response = client.get(URL, headers=viewer_headers)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["tau_lim_nm"] == 31.25
    assert body["qdot_lim_rad_s"] == 15.0
    assert body["j_min"] == pytest.approx(1.8421, abs=1e-4)
    assert body["j_floor"] == pytest.approx(body["j_min"], abs=1e-4)
    (a_low, a_high), (b_low, b_high) = body["optimal_region"]["gamma_a"], body["optimal_region"]["gamma_b"]
    assert a_low <= 1.86 <= a_high
    assert b_low <= 0.64 <= b_high
    assert body["built"]["gamma_a"] == 1.86
    assert body["built"]["in_optimal_region"] is True
    assert body["paper"]["gamma_a"] == 1.88
    assert body["paper"]["in_optimal_region"] is True
    assert body["chosen"]["in_optimal_region"] is True
    assert body["chosen"]["j"] == pytest.approx(body["j_min"], abs=1e-3)


def test_a_low_speed_limit_gives_a_single_optimum_near_1_304_and_0_631(
    client: TestClient, viewer_headers: Headers
) -> None:
    response = client.get(URL, params={"qdot_lim_rad_s": 7.49}, headers=viewer_headers)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["j_min"] == pytest.approx(2.016, abs=1e-3)
    assert body["argmin"]["gamma_a"] == pytest.approx(1.304, abs=2e-3)
    assert body["argmin"]["gamma_b"] == pytest.approx(0.631, abs=2e-3)
    region = body["optimal_region"]
    assert region["gamma_a"][1] - region["gamma_a"][0] < 0.01
    assert region["gamma_b"][1] - region["gamma_b"][0] < 0.01
    assert body["built"]["in_optimal_region"] is False
    assert body["built"]["j"] > body["j_min"]


def test_the_chosen_pair_carries_the_domain_evaluation_of_its_pulley_loads(
    client: TestClient, viewer_headers: Headers
) -> None:
    params = {"tau_lim_nm": 40.0, "qdot_lim_rad_s": 12.0, "body_mass_kg": 80.0, "assist_fraction": 0.5}
    body = client.get(URL, params=params, headers=viewer_headers).json()
    chosen = body["chosen"]
    expected = evaluate(
        PulleyRatios(chosen["gamma_a"], chosen["gamma_b"]), design_load(80.0, 0.5), ActuatorLimits(40.0, 12.0)
    )
    pulley_a, pulley_b = chosen["pulley_a"], chosen["pulley_b"]
    assert pulley_a["peak_torque_nm"] == pytest.approx(expected.pulley_a.peak_torque_nm, abs=1e-3)
    assert pulley_b["peak_speed_rad_s"] == pytest.approx(expected.pulley_b.peak_speed_rad_s, abs=1e-3)
    assert chosen["j"] == pytest.approx(expected.j, abs=1e-3)
    assert chosen["within_limits"] is (expected.pulley_a.nu_max <= 1.0 and expected.pulley_b.nu_max <= 1.0)
    assert body["body_mass_kg"] == 80.0
    assert body["assist_fraction"] == 0.5


@pytest.mark.parametrize("key", ["landscape", "landscape_zoom"])
def test_the_landscapes_are_modest_grids_of_the_domain_cost(
    client: TestClient, viewer_headers: Headers, key: str
) -> None:
    landscape = client.get(URL, headers=viewer_headers).json()[key]
    gamma_a, gamma_b, j = (np.asarray(landscape[name]) for name in ("gamma_a", "gamma_b", "j"))
    assert 10 <= gamma_a.size <= 80
    assert 10 <= gamma_b.size <= 80
    assert j.shape == (gamma_a.size, gamma_b.size)
    assert np.all(np.diff(gamma_a) > 0)
    expected = cost_landscape(gamma_a, gamma_b)
    np.testing.assert_allclose(j, expected.j, atol=1e-3)


def test_the_zoomed_landscape_frames_the_optimal_region(client: TestClient, viewer_headers: Headers) -> None:
    body = client.get(URL, params={"qdot_lim_rad_s": 7.49}, headers=viewer_headers).json()
    zoom, region = body["landscape_zoom"], body["optimal_region"]
    assert zoom["gamma_a"][0] < region["gamma_a"][0] <= region["gamma_a"][1] < zoom["gamma_a"][-1]
    assert zoom["gamma_b"][0] < region["gamma_b"][0] <= region["gamma_b"][1] < zoom["gamma_b"][-1]
    assert zoom["gamma_a"][-1] - zoom["gamma_a"][0] < 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("tau_lim_nm", 0.0),
        ("tau_lim_nm", 1000.0),
        ("qdot_lim_rad_s", 1.0),
        ("qdot_lim_rad_s", "fast"),
        ("body_mass_kg", 500.0),
        ("assist_fraction", 1.5),
        ("assist_fraction", 0.0),
    ],
)
def test_out_of_range_inputs_are_refused_with_422_naming_the_field(
    client: TestClient, viewer_headers: Headers, field: str, value: float | str
) -> None:
    response = client.get(URL, params={field: value}, headers=viewer_headers)
    assert response.status_code == 422, response.text
    (error,) = response.json()["detail"]
    assert error["loc"] == ["query", field]
    assert error["msg"].startswith(f"{field}:")


def test_the_design_tool_needs_a_login(client: TestClient) -> None:
    assert client.get(URL).status_code == 401
