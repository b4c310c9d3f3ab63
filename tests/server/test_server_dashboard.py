"""The built dashboard is served at / with a strict CSP; when unbuilt, / says how to build it."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from server.core.config import Settings
from server.main import create_app


def _client(tmp_path: Path, web_dir: Path) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path / "data", web_dir=web_dir)))


def test_the_page_and_its_hashed_assets_are_served_with_a_csp_and_long_caching(tmp_path: Path) -> None:
    web = tmp_path / "dist"
    (web / "assets").mkdir(parents=True)
    page_html = '<!doctype html><script type="module" src="/assets/index-abc.js"></script>'
    (web / "index.html").write_text(page_html)
    (web / "assets" / "index-abc.js").write_text("console.log('cowalk')")
    with _client(tmp_path, web) as client:
        page = client.get("/")
        asset = client.get("/assets/index-abc.js")
        missing = client.get("/assets/nope.js")
        api = client.get("/api/v1/users/me")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert "default-src 'self'" in page.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in page.headers["content-security-policy"]
    assert page.headers["cache-control"] == "no-cache"
    assert asset.status_code == 200 and asset.text == "console.log('cowalk')"
    assert "immutable" in asset.headers["cache-control"]
    assert missing.status_code == 404
    assert api.status_code == 401  # the API is untouched by the mount


def test_an_unbuilt_dashboard_answers_503_naming_the_build_command(tmp_path: Path) -> None:
    with _client(tmp_path, tmp_path / "no-dist") as client:
        page = client.get("/")
    assert page.status_code == 503
    assert "make setup" in page.text


def test_the_dashboard_is_not_part_of_the_api_document(tmp_path: Path) -> None:
    with _client(tmp_path, tmp_path / "no-dist") as client:
        paths = client.get("/openapi.json").json()["paths"]
    assert "/" not in paths
