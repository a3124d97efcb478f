"""Shared fixtures: the default cilium, its NumPy reference twin, and random configurations
covering both bending directions, near-zero curvature and the kernels' branch switch."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import cilia
import numpy_reference as ref


@pytest.fixture(scope="session")
def params() -> cilia.CiliumParams:
    return cilia.CiliumParams.default()


def to_reference(p: cilia.CiliumParams) -> ref.RefParams:
    d = p.to_dict()
    d.pop("name")
    return ref.RefParams(**{k: np.asarray(v) if isinstance(v, list) else v for k, v in d.items()})


@pytest.fixture(scope="session")
def ref_params(params) -> ref.RefParams:
    return to_reference(params)


def configurations(length, n: int, seed: int) -> np.ndarray:
    """Fixed awkward configurations plus random ones with bends up to ±2.5 rad per segment."""
    l1, l2 = length
    rng = np.random.default_rng(seed)
    fixed = np.array(
        [
            [0.0, 0.0],
            [1e-9, -1e-9],
            [1e-6 / l1, 3e-7 / l2],
            [1.0 / l1, 1.0 / l2],  # |q L| = 1: the Taylor/closed-form switch
            [-(1.0 + 1e-9) / l1, (1.0 - 1e-9) / l2],
            [2.0 / l1, -2.5 / l2],
        ]
    )
    rand = rng.uniform(-2.5, 2.5, size=(n, 2)) / np.array([l1, l2])
    return np.vstack([fixed, rand])
