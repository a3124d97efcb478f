"""
A manufacturing-yield sweep on a local Dask cluster
===================================================

A mould does not make one cilium but thousands, each off the design by a little. Which
fraction of them meets the spec (here: swept area at least 90% of the design loop's) with the
paper's open loop, the paper's controller and the robust one, as the spread grows? The sweep
draws the population, runs every plant under every law on Dask distributed (a local cluster by
default; ``scheduler="tcp://host:8786"`` or ``client=`` for a cluster you have), writes each
finished chunk as Parquet atomically, and summarises the yield with 95% Wilson intervals.
Install with ``pip install ".[sweep]"``.

*Short settings* (``CILIA_DOCS_QUICK=1``): 40 plants per spread instead of 300. The shipped
``examples/sweep.toml`` runs 1000 per spread at four spreads (``cilia sweep examples/sweep.toml
-o yield``; 131 s on two cores).
"""

# %%
# The population and the run
# --------------------------
# Plant ``i`` is seeded by ``(seed, i)``: the same cilium on any machine and in any chunking,
# and the same draws at every spread, so yield differences between spreads are not noise.

import os
import tempfile
from pathlib import Path

import dask
import matplotlib.pyplot as plt

import cilia
from cilia import population

QUICK = os.environ.get("CILIA_DOCS_QUICK") == "1"
# Dask starts its worker processes by "spawn", which re-imports the calling script: a script
# run as a file needs an ``if __name__ == "__main__":`` guard around the sweep, or "fork" as here.
dask.config.set({"distributed.worker.multiprocessing-method": "fork"})
spec = cilia.SweepSpec(
    spreads=(0.05, 0.1, 0.2, 0.3),
    plants=40 if QUICK else 300,
    parameters={
        "stiffness": cilia.Spread(),
        "area": cilia.Spread(),
        "damping": cilia.Spread("lognormal"),
    },
    chunk=80,
)
out = Path(tempfile.mkdtemp(prefix="cilia-sweep-")) / "yield"
run = cilia.sweep(spec, out, workers=2)
print(f"{run.computed} chunks computed in {run.seconds:.1f} s; summary page: {run.summary.name}")

# %%
# The yield curves
# ----------------
# ``load_results`` reads every finished chunk back (one row per plant and law); the yield is the
# fraction of plants meeting the spec, with its 95% Wilson interval.

rows = population.load_results(out)
curves = population.yield_curves(rows)
fig, ax = plt.subplots(figsize=(6, 4))
for law in spec.laws:
    points = sorted((p for p in curves if p.law == law), key=lambda p: p.spread)
    spreads = [100 * p.spread for p in points]
    ax.plot(spreads, [100 * p.fraction for p in points], "o-", label=law)
    ax.fill_between(
        spreads,
        [100 * p.interval[0] for p in points],
        [100 * p.interval[1] for p in points],
        alpha=0.2,
    )
    print(law, [f"{100 * p.fraction:.0f}%" for p in points])
ax.set_xlabel("spread of the parameters [% standard deviation]")
ax.set_ylabel("yield [% of plants meeting the spec]")
ax.set_ylim(-5, 105)
ax.legend()
fig.tight_layout()

# %%
# Which parameter costs the yield: plants whose factor is above the median against those below
# (:func:`cilia.population.sensitivities`). The open loop meets the area spec surprisingly
# often at 1 cycle/s because the segments' lags open its loop, but in the wrong sense
# (:doc:`../concepts/limits`); the spec is on area only.

robust = [s for s in population.sensitivities(rows) if s.law == "robust"]
for s in robust[:3]:
    print(
        f"robust law at {100 * s.spread:.0f}%: {s.parameter} of segment {s.segment}: "
        f"yield {100 * s.yield_low:.0f}% below the median, {100 * s.yield_high:.0f}% above"
    )
