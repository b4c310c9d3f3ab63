"""Writing simulated telemetry to files a researcher opens: CSV (optionally gzip) or NumPy .npz (and which
name asks for an MCAP recording, written by ``sim_recording``)."""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cowalk.errors import CowalkError

FORMATS = (".csv", ".csv.gz", ".npz", ".mcap")
RECORDING_FORMAT = ".mcap"
"""Written by ``sim_recording`` through the server's session recorder, not here."""


class OutputFormatError(CowalkError):
    """The output file's name does not say a format we write."""


def _format_of(path: Path) -> str:
    name = path.name.lower()
    for suffix in sorted(FORMATS, key=len, reverse=True):
        if name.endswith(suffix):
            return suffix
    raise OutputFormatError(
        f"expected an output file ending in one of {', '.join(FORMATS)}, got {path.name!r}"
    )


def check_output_path(path: Path) -> None:
    """Fail early, before a long run, when the format is unknown."""
    _format_of(path)


def is_recording_path(path: Path) -> bool:
    """Whether the name asks for an MCAP session recording."""
    return _format_of(path) == RECORDING_FORMAT


def write_telemetry(
    path: Path,
    columns: tuple[str, ...],
    samples: npt.NDArray[np.float64],
    heel_strikes: npt.NDArray[np.float64],
) -> None:
    """Write every sample (one row per 1 ms tick) and, for .npz, the heel strikes too.

    CSV has a header row of the column names; heel strikes can be read from the ``*_stance`` columns'
    rising edges. The .npz holds ``samples`` (n, columns), ``columns`` and ``heel_strikes`` (k, 2: time s,
    leg 0 right / 1 left).
    """
    fmt = _format_of(path)
    if fmt == RECORDING_FORMAT:
        raise OutputFormatError(f"{path.name!r} is a recording: write it with cowalk_cli.sim_recording")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    if fmt == ".npz":
        with tmp.open("wb") as handle:
            np.savez_compressed(handle, samples=samples, columns=np.array(columns), heel_strikes=heel_strikes)
    else:
        buffer = io.StringIO()
        np.savetxt(buffer, samples, delimiter=",", header=",".join(columns), comments="", fmt="%.9g")
        data = buffer.getvalue().encode("utf-8")
        if fmt == ".csv.gz":
            data = gzip.compress(data, compresslevel=6)
        tmp.write_bytes(data)
    tmp.replace(path)  # a reader never sees a half-written file
