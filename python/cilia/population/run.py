"""Running a sweep on Dask distributed: chunks as tasks, Parquet files as they complete, resume.

The results folder holds ``spec.json`` (what the sweep is; a rerun must match it), one Parquet
file per completed chunk under ``chunks/`` (written atomically by the client as each task
completes, so an interrupted sweep keeps every chunk that finished), and ``summary.html``.
Running a sweep into a folder that already has some of its chunks computes only the rest.

Without a client, :func:`sweep` starts a local cluster (one single-threaded worker process per
core, each Rust batch on one thread) and closes it afterwards; ``scheduler=`` connects to an
existing cluster instead; ``client=`` uses a client the caller owns. A worker lost mid-task is
replaced by Dask and its chunks are recomputed (``run_chunk`` is pure).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cilia._io import OutputError, atomic_open
from cilia.population.chunk import COLUMNS, ChunkKey, chunk_keys, run_chunk
from cilia.population.spec import SweepSpec

SPEC_FILE = "spec.json"
CHUNKS = "chunks"


def _need(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(
            f"cilia sweeps need {module.split('.')[0]}: pip install 'cilia[sweep]' "
            "(Dask distributed and PyArrow)"
        ) from None


@dataclass(frozen=True)
class SweepRun:
    """What one call of :func:`sweep` did.

    Made by :func:`sweep`; the fields are the constructor's arguments.

    Parameters
    ----------
    output : Path
        The results folder.
    chunks : int
        Chunks in the sweep.
    computed : int
        Chunks computed by this call.
    skipped : int
        Chunks already in the folder (resumed).
    remaining : int
        Chunks still missing (``max_chunks`` stopped the call early, or it was interrupted).
    seconds : float [s]
        Wall time of the call.
    dashboard : str or None
        The Dask dashboard's address, when the cluster has one.
    summary : Path or None
        The HTML summary, written once every chunk is in.
    """

    output: Path
    chunks: int
    computed: int
    skipped: int
    remaining: int
    seconds: float
    dashboard: str | None
    summary: Path | None

    @property
    def complete(self) -> bool:
        """Whether every chunk of the sweep is in the folder.

        ``True`` when :attr:`remaining` is 0.
        """
        return self.remaining == 0


def _prepare(spec: SweepSpec, output: Path) -> None:
    """Creates the results folder, or checks that it holds this sweep."""
    text = json.dumps(spec.to_dict(), sort_keys=True, indent=1)
    marker = output / SPEC_FILE
    if output.exists() and not output.is_dir():
        raise OutputError(f"{str(output)!r} is a file; give a folder for the sweep's results")
    if marker.exists():
        if json.loads(marker.read_text("utf-8")) != json.loads(text):
            raise OutputError(
                f"{str(output)!r} holds the results of a different sweep ({SPEC_FILE} differs); "
                "give another folder, or remove it to start over"
            )
    elif output.exists() and any(output.iterdir()):
        raise OutputError(
            f"{str(output)!r} is not empty and is not a cilia sweep folder (no {SPEC_FILE}); "
            "give a new or empty folder"
        )
    (output / CHUNKS).mkdir(parents=True, exist_ok=True)
    if not marker.exists():
        with atomic_open(marker, "w", encoding="utf-8") as f:
            f.write(text)


def chunk_path(output: Path, key: ChunkKey) -> Path:
    """Where chunk ``key``'s rows are stored."""
    return output / CHUNKS / f"{key.name}.parquet"


def write_chunk(output: Path, key: ChunkKey, rows: dict[str, Any]) -> Path:
    """Writes one chunk's rows as Parquet, atomically."""
    pa = _need("pyarrow")
    pq = _need("pyarrow.parquet")
    table = pa.table({c: rows[c] for c in COLUMNS})
    path = chunk_path(output, key)
    with atomic_open(path, "wb") as f:
        pq.write_table(table, f)
    return path


@contextlib.contextmanager
def _client(
    client: Any, scheduler: str | None, workers: int | None
) -> Iterator[tuple[Any, str | None]]:
    distributed = _need("distributed")
    if client is not None:
        yield client, getattr(client, "dashboard_link", None)
        return
    if scheduler is not None:
        with distributed.Client(scheduler) as c:
            yield c, getattr(c, "dashboard_link", None)
        return
    with local_cluster(workers) as cluster, distributed.Client(cluster) as c:
        yield c, getattr(c, "dashboard_link", None)


def local_cluster(workers: int | None = None) -> Any:
    """The local Dask cluster a sweep runs on by default.

    ``workers`` single-threaded worker processes, each Rust batch on one thread
    (``RAYON_NUM_THREADS=1``), the dashboard on a free port. Use it as a context manager.

    Parameters
    ----------
    workers : int or None, optional
        Worker processes, >= 1. Default None: one per core.

    Returns
    -------
    distributed.LocalCluster
        The cluster (started; the caller closes it).

    Raises
    ------
    ValueError
        If ``workers`` is not an integer >= 1.
    ImportError
        Without Dask distributed (the ``sweep`` extra).
    """
    distributed = _need("distributed")
    n = workers if workers is not None else (os.cpu_count() or 1)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"workers must be an integer >= 1, got {n!r}")
    return distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        env={"RAYON_NUM_THREADS": "1"},
    )


def sweep(
    spec: SweepSpec,
    output: str | Path,
    *,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    max_chunks: int | None = None,
    progress: bool | Callable[[int, int], Any] = False,
    summary: bool = True,
) -> SweepRun:
    """Runs ``spec`` into the folder ``output`` on Dask, resuming an earlier run there.

    Parameters
    ----------
    spec : SweepSpec
        The sweep (validated when it was made: nothing runs for a bad one).
    output : str or Path
        The results folder: new or empty, or an earlier run of the same sweep (resumed).
    client : distributed.Client, optional
        A client the caller owns (not closed here); used before ``scheduler``. Default None.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``). Default None: a local
        cluster (:func:`local_cluster`), closed afterwards.
    workers : int, optional
        Worker processes of the local cluster. Default None: one per core.
    max_chunks : int, optional
        Compute at most this many missing chunks in this call (a sweep in portions), >= 1.
        Default None: all of them.
    progress : bool or callable, optional
        Show a progress bar, or call ``progress(done, total)`` after each chunk. Default
        False.
    summary : bool, optional
        Write ``summary.html`` once every chunk is in. Default True.

    Returns
    -------
    SweepRun
        What the call did: chunks computed, skipped and remaining, wall time, the dashboard's
        address and the summary's path.

    Raises
    ------
    ValueError
        If ``spec`` is not a :class:`SweepSpec` or ``max_chunks`` is below 1; also (as an
        ``OutputError``, a ``ValueError``) if ``output`` is a file, holds a different sweep,
        or is a non-empty folder that is not a sweep's.
    ImportError
        Without Dask distributed and PyArrow (the ``sweep`` extra).

    Notes
    -----
    The results folder holds ``spec.json`` (what the sweep is; a rerun must match it), one
    Parquet file per completed chunk under ``chunks/`` (written atomically by the client as
    each task completes, so an interrupted sweep keeps every chunk that finished), and
    ``summary.html``. Running a sweep into a folder that already has some of its chunks
    computes only the rest. A worker lost mid-task is replaced by Dask and its chunks are
    recomputed (:func:`run_chunk` is pure; each task is retried up to twice).
    """
    if not isinstance(spec, SweepSpec):
        raise ValueError("spec must be a cilia.SweepSpec (SweepSpec.load(path) reads TOML)")
    if max_chunks is not None and (isinstance(max_chunks, bool) or max_chunks < 1):
        raise ValueError(f"max_chunks must be >= 1, got {max_chunks!r}")
    _need("distributed")
    _need("pyarrow")
    output = Path(output)
    _prepare(spec, output)
    keys = chunk_keys(spec)
    missing = [k for k in keys if not chunk_path(output, k).exists()]
    skipped = len(keys) - len(missing)
    todo = missing if max_chunks is None else missing[:max_chunks]
    t0 = time.perf_counter()
    computed = 0
    dashboard = None
    callback, bar = _progress(progress, len(keys), skipped)
    try:
        if todo:
            distributed = _need("distributed")
            with _client(client, scheduler, workers) as (c, dashboard):
                if bar is not None and dashboard:
                    bar.console.print(f"Dask dashboard: {dashboard}")
                # The spec travels with each task (a few kB); task names are unique per call so
                # that a resumed sweep on the same client never meets an earlier call's keys.
                payload = spec.to_dict()
                token = uuid.uuid4().hex[:10]
                futures = {
                    c.submit(run_chunk, payload, k, key=f"cilia-{token}-{k.name}", retries=2): k
                    for k in todo
                }
                try:
                    for future in distributed.as_completed(futures):
                        key = futures[future]
                        write_chunk(output, key, future.result())
                        computed += 1
                        callback(skipped + computed, len(keys))
                finally:
                    # Interrupted: nothing is left running on a cluster the caller keeps.
                    c.cancel([f for f in futures if not f.done()])
    finally:
        if bar is not None:
            bar.stop()
    remaining = len(missing) - computed
    page = None
    if remaining == 0 and summary:
        from cilia.population.summary import write_summary

        page = write_summary(output)
    return SweepRun(
        output=output,
        chunks=len(keys),
        computed=computed,
        skipped=skipped,
        remaining=remaining,
        seconds=time.perf_counter() - t0,
        dashboard=dashboard,
        summary=page,
    )


def run_serial(spec: SweepSpec) -> dict[str, Any]:
    """Every chunk in this process, without Dask: the reference a distributed run equals.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.

    Returns
    -------
    dict of str to ndarray
        The rows of every chunk in chunk order, one array per name of
        :data:`~cilia.population.COLUMNS`.
    """
    import numpy as np

    parts = [run_chunk(spec, k) for k in chunk_keys(spec)]
    return {c: np.concatenate([p[c] for p in parts]) for c in COLUMNS}


def load_results(output: str | Path) -> dict[str, Any]:
    """The rows of every completed chunk in ``output``, as NumPy columns (in chunk order).

    Parameters
    ----------
    output : str or Path
        A sweep's results folder (complete or not).

    Returns
    -------
    dict of str to ndarray
        One array per name of :data:`~cilia.population.COLUMNS`.

    Raises
    ------
    ValueError
        If the folder holds no completed chunk.
    ImportError
        Without PyArrow (the ``sweep`` extra).
    """
    import numpy as np

    pq = _need("pyarrow.parquet")
    folder = Path(output) / CHUNKS
    files = sorted(folder.glob("*.parquet")) if folder.is_dir() else []
    if not files:
        raise ValueError(f"{str(output)!r} holds no completed sweep chunks")
    tables = [pq.read_table(f) for f in files]
    out = {}
    for c in COLUMNS:
        values = [t.column(c).to_numpy(zero_copy_only=False) for t in tables]
        out[c] = np.concatenate(values)
    return out


def _progress(
    progress: bool | Callable[[int, int], Any], total: int, done: int
) -> tuple[Callable[[int, int], Any], Any]:
    if callable(progress):
        return progress, None
    if not progress:
        return (lambda *_: None), None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    task = bar.add_task("sweep chunks", total=total, completed=done)
    bar.start()
    return (lambda d, t: bar.update(task, completed=d)), bar
