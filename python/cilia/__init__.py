"""cilia: a robotic brain for soft pneumatic artificial cilia.

Measure a cilium's shape from video, identify a dynamic model of it, and drive its valves with
a model-based controller so that its tip traces a large, frequency-independent swept area.
The per-step work (model, simulation, controller, estimator) runs in the Rust core
``cilia._cilia``; :mod:`cilia.plants` holds the plants a loop can run on (the built-in model, a
Cosserat-rod cilium, and the protocol a real rig implements); :mod:`cilia.population` the
manufacturing-yield sweeps (:func:`sweep`, on Dask distributed with the ``sweep`` extra).
"""

from __future__ import annotations

from cilia import plants
from cilia._cilia import SimulationError, TipLoop
from cilia._cilia import __version__ as __version__
from cilia.external import Estimator, Sensing, simulate_external
from cilia.geometry import CiliumGeometry
from cilia.model import Cilium
from cilia.params import CiliumParams
from cilia.population import Spread, SweepSpec, sweep
from cilia.simulation import (
    Controller,
    Metrics,
    SimulationResult,
    Trapezoid,
    simulate,
    simulate_batch,
)

__all__ = [
    "Cilium",
    "CiliumGeometry",
    "CiliumParams",
    "Controller",
    "Estimator",
    "Metrics",
    "Sensing",
    "SimulationError",
    "SimulationResult",
    "Spread",
    "SweepSpec",
    "TipLoop",
    "Trapezoid",
    "plants",
    "simulate",
    "simulate_batch",
    "simulate_external",
    "sweep",
]
