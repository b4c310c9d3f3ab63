"""How the CLI prints results: JSON for scripts, aligned text for people."""

from __future__ import annotations

import dataclasses
import json
import sys
from typing import Any

import numpy as np


def to_jsonable(value: Any) -> Any:
    """Plain JSON types from dataclasses, numpy scalars and arrays, tuples and dicts."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def print_json(payload: Any) -> None:
    """Write ``payload`` as indented JSON on stdout."""
    json.dump(to_jsonable(payload), sys.stdout, indent=2)
    sys.stdout.write("\n")


def print_table(rows: list[tuple[str, str]]) -> None:
    """Write label/value rows with the labels aligned."""
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value}")


def progress(text: str) -> None:
    """Report a stage of long work on stderr, so that stdout stays clean for JSON."""
    print(f"... {text}", file=sys.stderr, flush=True)
