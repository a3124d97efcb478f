"""Identification: the cilium's model fitted to curvatures and pressures (paper Sec. II-C).

The model is eq. (1) with the paper's diagonal damping, eq. (2)::

    M(q) q'' + C(q, q') q' + K q + D(q) q' = A P,   d_i(q_i) = d0_i + d2_i q_i^2 + d4_i q_i^4.

Lengths, masses, inertias, densities and gravity are known (a prior
:class:`~cilia.CiliumParams`), so ``delta = M q'' + C q' + G(q)`` (the paper's dynamic forces
plus the buoyant gravity when it is on) is computed from the measured motion and the unknowns
``k_i, d·_i, a_i`` (or the ratios ``k_i/a_i, d·_i/a_i`` the controller needs) follow from a
linear regression: the paper's eq. (3) (``formulation="paper"``, determined only up to scale
when inertia is negligible) or eq. (1) divided by ``a_i`` and regressed on the pressure
(``formulation="ratio"``, the default, well conditioned), DESIGN.md §7.

One module per step of the pipeline:

* :mod:`~cilia.identify.data` — measured curvatures and pressures to regression rows
  ``q, q', q'', P`` (:func:`identification_data`; derivatives from a fold or a filter);
* :mod:`~cilia.identify.regression` — the two formulations, their solution and statistics,
  the positive-damping refit and the coupled-drag check;
* :mod:`~cilia.identify.validation` — the identified model simulated with the measured
  pressures (:func:`validate`);
* :mod:`~cilia.identify.refinement` — output-error refinement of the ratios;
* :mod:`~cilia.identify.coupled` — the coupled-drag formulation (:func:`identify_coupled`):
  ``D(q) = d ∫ J_sᵀ J_s ds`` instead of eq. (2), what a continuum cilium needs;
* :mod:`~cilia.identify.report` — :class:`IdentificationReport`;
* :mod:`~cilia.identify.fit` — :func:`identify`, which runs them in order.

Accuracy and its limits (what ``tests/python/test_identify.py`` measures): at 25 frames/s the
default cilium's time constants (80 ms base, 40 ms tip) span one to two frames, and the valves'
switches put kinks into ``q'`` that a truncated Fourier series (or any filter) smears over
several frames. The derivative error near the switches, not the noise, limits the equation-error
fit: noise-free it recovers ``k_i/a_i`` to ~1e-4 and ``d0_i/a_i`` to ~1 % but the collinear
``d2_i``, ``d4_i`` (whose terms are ≤ 15 % and ≤ 2 % of the damping, itself a few percent of the
pressure balance) only to tens of percent. ``refine=True`` then minimises the simulation error
(output error: simulate the model with the measured pressure and match the measured curvatures,
the maximum-likelihood estimate for white curvature noise), which needs no derivatives.
"""

from __future__ import annotations

from cilia.identify.coupled import CoupledFit, identify_coupled
from cilia.identify.data import IdentificationData, PressureRecord, identification_data
from cilia.identify.fit import identify
from cilia.identify.refinement import Refinement
from cilia.identify.regression import (
    COUPLING_THRESHOLD,
    PARAMETER_NAMES,
    RATIO_NAMES,
    Coupling,
    LinearFit,
)
from cilia.identify.report import IdentificationReport, IdentificationWarning
from cilia.identify.validation import Validation, validate

__all__ = [
    "COUPLING_THRESHOLD",
    "PARAMETER_NAMES",
    "RATIO_NAMES",
    "CoupledFit",
    "Coupling",
    "IdentificationData",
    "IdentificationReport",
    "IdentificationWarning",
    "LinearFit",
    "PressureRecord",
    "Refinement",
    "Validation",
    "identification_data",
    "identify",
    "identify_coupled",
    "validate",
]
