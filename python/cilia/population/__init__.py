"""Population studies: manufacturing-yield sweeps on Dask distributed.

A :class:`SweepSpec` (TOML or Python) says which cilia a mould makes (a base cilium and how
its parameters spread), which laws drive them, at which frequencies and loop sizes; :func:`sweep`
runs it on a local Dask cluster (or an existing one), chunk by chunk through the Rust batch
simulator, into a results folder of Parquet files that survives interruptions and resumes;
:mod:`cilia.population.yields` turns the rows into yield curves and parameter sensitivities, and the
folder gets an HTML summary. Needs the ``sweep`` extra (``pip install 'cilia[sweep]'``).
"""

from cilia.population.chunk import COLUMNS, ChunkKey, chunk_keys, run_chunk
from cilia.population.run import SweepRun, load_results, local_cluster, run_serial, sweep
from cilia.population.spec import DISTRIBUTIONS, LAWS, PARAMETERS, Spread, SweepSpec
from cilia.population.yields import YieldPoint, sensitivities, wilson_interval, yield_curves

__all__ = [
    "COLUMNS",
    "DISTRIBUTIONS",
    "LAWS",
    "PARAMETERS",
    "ChunkKey",
    "Spread",
    "SweepRun",
    "SweepSpec",
    "YieldPoint",
    "chunk_keys",
    "load_results",
    "local_cluster",
    "run_chunk",
    "run_serial",
    "sensitivities",
    "sweep",
    "wilson_interval",
    "yield_curves",
]
