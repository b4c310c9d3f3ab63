"""The SBOMs of `make sbom` (which `make test` runs first): CycloneDX 1.5 JSON listing every locked package.

The expected packages come from the lock files themselves (``uv.lock``, ``web/package-lock.json``), read
here with ``tomllib`` and ``json``. The shape is checked against the parts of the CycloneDX 1.5 JSON schema
that matter here (transcribed from the specification, since the official schema cannot be fetched here),
plus what a schema cannot say: unique ``bom-ref`` values that every dependency refers to.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import jsonschema_rs
import pytest

ROOT = Path(__file__).resolve().parents[1]
SBOM = ROOT / "out" / "sbom"

CYCLONEDX_1_5_CORE: dict[str, Any] = {
    "type": "object",
    "required": ["bomFormat", "specVersion"],
    "properties": {
        "bomFormat": {"type": "string", "enum": ["CycloneDX"]},
        "specVersion": {"type": "string"},
        "serialNumber": {
            "type": "string",
            "pattern": "^urn:uuid:[0-9a-f]{8}-[0-9a-f]{4}-[1-5][0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}$",
        },
        "version": {"type": "integer", "minimum": 1},
        "metadata": {"type": "object", "properties": {"component": {"$ref": "#/$defs/component"}}},
        "components": {"type": "array", "items": {"$ref": "#/$defs/component"}, "uniqueItems": True},
        "dependencies": {
            "type": "array",
            "uniqueItems": True,
            "items": {
                "type": "object",
                "required": ["ref"],
                "properties": {
                    "ref": {"type": "string", "minLength": 1},
                    "dependsOn": {"type": "array", "uniqueItems": True, "items": {"type": "string"}},
                },
            },
        },
    },
    "$defs": {
        "component": {
            "type": "object",
            "required": ["type", "name"],
            "properties": {
                "type": {
                    "enum": [
                        "application",
                        "framework",
                        "library",
                        "container",
                        "platform",
                        "operating-system",
                        "device",
                        "device-driver",
                        "firmware",
                        "file",
                        "machine-learning-model",
                        "data",
                    ]
                },
                "name": {"type": "string"},
                "version": {"type": "string"},
                "bom-ref": {"type": "string", "minLength": 1},
                "purl": {"type": "string", "pattern": "^pkg:"},
            },
        }
    },
}


def _bom(name: str) -> dict[str, Any]:
    path = SBOM / name
    if not path.is_file():
        pytest.fail(f"{path.relative_to(ROOT)} is missing: `make sbom` writes it (`make test` runs it first)")
    bom: dict[str, Any] = json.loads(path.read_text("utf-8"))
    return bom


def _check_shape(bom: dict[str, Any]) -> None:
    errors = [error.message for error in jsonschema_rs.validator_for(CYCLONEDX_1_5_CORE).iter_errors(bom)]
    assert errors == []
    assert bom["specVersion"] == "1.5"
    refs = [component["bom-ref"] for component in [bom["metadata"]["component"], *bom["components"]]]
    assert len(refs) == len(set(refs)), "bom-ref values must be unique"
    for dependency in bom.get("dependencies", []):
        assert {dependency["ref"], *dependency.get("dependsOn", [])} <= set(refs), dependency


def _components(bom: dict[str, Any], ecosystem: str) -> set[tuple[str, str]]:
    found = set()
    for component in bom["components"]:
        assert component["purl"].startswith(f"pkg:{ecosystem}/"), component["purl"]
        found.add((component["name"], component["version"]))
    return found


def test_the_python_sbom_lists_every_package_of_uv_lock_at_its_locked_version() -> None:
    bom = _bom("python.cdx.json")
    _check_shape(bom)
    lock = tomllib.loads((ROOT / "uv.lock").read_text("utf-8"))
    locked = {(p["name"], p["version"]) for p in lock["package"] if p.get("source") != {"editable": "."}}
    fastapi = next(p["version"] for p in lock["package"] if p["name"] == "fastapi")
    listed = _components(bom, "pypi")
    assert ("fastapi", fastapi) in listed
    assert listed == locked
    assert bom["metadata"]["component"]["name"] == "cowalk"


def test_the_web_sbom_lists_every_package_of_the_dashboards_lock_at_its_locked_version() -> None:
    bom = _bom("web.cdx.json")
    _check_shape(bom)
    lock = json.loads((ROOT / "web" / "package-lock.json").read_text("utf-8"))
    locked = {
        (entry.get("name") or path.rsplit("node_modules/", 1)[1], entry["version"])
        for path, entry in lock["packages"].items()
        if path
    }
    listed = _components(bom, "npm")
    assert ("uplot", lock["packages"]["node_modules/uplot"]["version"]) in listed
    assert listed == locked
    # npm names the root after its folder ("web"); its purl carries the package's own name.
    assert bom["metadata"]["component"]["purl"] == f"pkg:npm/{lock['name']}@{lock['version']}"
