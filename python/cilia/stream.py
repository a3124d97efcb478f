"""A run's record streamed to disk: constant memory whatever the run's length.

The simulator hands the record over in chunks of samples (dicts of arrays); :class:`RecordStream`
appends each chunk to one structured NumPy ``.npy`` file (one field per recorded quantity:
``time``, ``q``, ``pressure``, ...), written under a temporary name and renamed into place when
the run ends (or removed if it fails). :func:`load_record` maps the file back without reading it
into memory (``numpy.load(..., mmap_mode='r')``), so an hour at 1 kHz (3.6 million samples,
about 0.8 GB on disk) needs no more memory than a chunk.

The simulator hands over ``CHUNK_SAMPLES`` (16384) samples per chunk: a few MB.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cilia._io import atomic_path

__all__ = ["CHUNK_SAMPLES", "RecordStream", "load_record"]

CHUNK_SAMPLES = 16384
"""Samples per chunk handed from the simulator to the stream (a few MB)."""

_HEADER_BYTES = 4096  # fixed-size .npy header, rewritten with the final length at the end
_MAGIC = b"\x93NUMPY\x01\x00"


class RecordStream:
    """Appends record chunks to a structured ``.npy`` file (a callable for the simulator).

    Besides the samples it keeps what metrics over the whole run need and a bounded record
    cannot recompute cheaply: per-valve saturation counts and the last sample whose tip error
    exceeded ``tolerance`` (for the convergence time).

    Parameters
    ----------
    path : str or Path
        The ``.npy`` file the record ends up in. It is written under a temporary name next
        to it (opened at once) and appears only when :meth:`close` is told the run succeeded.
    tolerance : float [m]
        Tip error ``|tip_ref − tip|`` at or below which a sample counts as converged
        (default 0).

    Attributes
    ----------
    path : Path
        The final file.
    tolerance : float [m]
        The convergence tolerance.
    rows : int
        Samples written so far.

    Notes
    -----
    Calling the stream with a chunk, ``stream(chunk)``, appends it: ``chunk`` is a dict of
    arrays with one row per sample (``time``, ``tip``, ``saturated``, ... and, closed loop,
    ``tip_ref``); the first chunk fixes the file's fields.
    """

    def __init__(self, path: str | Path, tolerance: float = 0.0) -> None:
        self.path = Path(path)
        self.tolerance = tolerance
        self._context = atomic_path(self.path, suffix=".npy")
        self._temporary = self._context.__enter__()
        self._file = open(self._temporary, "wb")  # noqa: SIM115 - closed in close()
        self._file.write(b"\0" * _HEADER_BYTES)
        self.dtype: np.dtype | None = None
        self.rows = 0
        self.saturated = np.zeros(2, dtype=np.int64)
        self.first_time = math.nan
        self.last_bad: int | None = None  # index of the last sample off by more than tolerance
        self.last_error = math.nan

    def __call__(self, chunk: dict[str, NDArray]) -> None:
        if self.dtype is None:
            self.dtype = np.dtype(
                [(k, np.asarray(v).dtype, np.shape(v)[1:]) for k, v in chunk.items()]
            )
        n = len(chunk["time"])
        rec = np.empty(n, dtype=self.dtype)
        for k in self.dtype.names:
            rec[k] = chunk[k]
        self._file.write(rec.tobytes())
        if self.rows == 0 and n:
            self.first_time = float(rec["time"][0])
        self.saturated += np.asarray(chunk["saturated"], dtype=bool).sum(axis=0)
        if "tip_ref" in chunk and n:
            error = np.linalg.norm(np.asarray(chunk["tip_ref"]) - np.asarray(chunk["tip"]), axis=1)
            bad = np.flatnonzero(~(error <= self.tolerance))
            if bad.size:
                self.last_bad = self.rows + int(bad[-1])
            self.last_error = float(error[-1])
        self.rows += n

    def close(self, ok: bool) -> None:
        """Writes the header; on success renames the file into place, else removes it.

        Parameters
        ----------
        ok : bool
            Whether the run succeeded. With True (and at least one chunk written) the header
            gets the final length and the file is renamed into place; otherwise the
            temporary file is removed.
        """
        try:
            if ok and self.dtype is not None:
                self._file.seek(0)
                self._file.write(_header(self.dtype, self.rows))
            self._file.close()
        finally:
            if ok and self.dtype is not None:
                self._context.__exit__(None, None, None)
            else:
                with contextlib.suppress(Exception):
                    self._context.__exit__(RuntimeError, RuntimeError("run failed"), None)

    def saturation_fraction(self) -> tuple[float, float]:
        """Fraction of the run's samples with each valve saturated.

        Returns
        -------
        (float, float) [-]
            Per valve, the saturated samples over all samples written (0 before any).
        """
        n = max(self.rows, 1)
        return (float(self.saturated[0]) / n, float(self.saturated[1]) / n)

    def convergence_index(self) -> int | None:
        """First sample after which the tip error stays within the tolerance.

        Returns
        -------
        int or None
            Index of that sample in the record; ``None`` if the last sample is not within
            the tolerance, or no chunk with ``tip_ref`` (closed loop) was written.
        """
        if self.rows == 0 or not (self.last_error <= self.tolerance):
            return None
        return 0 if self.last_bad is None else self.last_bad + 1


def _header(dtype: np.dtype, rows: int) -> bytes:
    descr = np.lib.format.dtype_to_descr(dtype)
    text = repr({"descr": descr, "fortran_order": False, "shape": (rows,)})
    body_len = _HEADER_BYTES - len(_MAGIC) - 2
    body = text.encode("latin1")
    if len(body) + 1 > body_len:  # pragma: no cover - the record has a dozen fields
        raise ValueError("record header too long")
    body = body + b" " * (body_len - len(body) - 1) + b"\n"
    return _MAGIC + len(body).to_bytes(2, "little") + body


def load_record(path: str | Path) -> dict[str, Any]:
    """The arrays of a streamed record, memory-mapped (read-only views into the file).

    Parameters
    ----------
    path : str or Path
        A ``.npy`` file written by :class:`RecordStream`.

    Returns
    -------
    dict of str to ndarray
        Each recorded quantity by name (``time``, ``q``, ``pressure``, ...), in the units of
        :class:`cilia.SimulationResult`'s fields.

    Raises
    ------
    ValueError
        The file is not a streamed cilia record (a structured array with a ``time`` field).
    """
    rec = np.load(Path(path), mmap_mode="r")
    if rec.dtype.names is None or "time" not in rec.dtype.names:
        raise ValueError(f"{str(path)!r} is not a streamed cilia record")
    return {name: rec[name] for name in rec.dtype.names}
