"""The committed generated module is what tools/generate_dynamics.py produces today."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[3]
GENERATOR = ROOT / "tools" / "generate_dynamics.py"
GENERATED = ROOT / "cowalk" / "dynamics" / "_generated.py"


def _load_generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("generate_dynamics", GENERATOR)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while being defined
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module


def test_generated_dynamics_module_is_not_stale() -> None:
    generator = _load_generator()
    expected = generator.generate()
    actual = GENERATED.read_text(encoding="utf-8")
    assert actual == expected, "run `uv run python tools/generate_dynamics.py` and commit the result"
