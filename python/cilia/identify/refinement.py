"""Output-error refinement: the ratios that minimise the simulation error.

The equation-error fit of :mod:`cilia.identify.regression` is limited by the derivatives at the
valve switches, where ``q''`` jumps and the smooth fit smears it over several frames.
``refine=True`` then minimises the simulation error (output error: simulate the model with the
measured pressure and match the measured curvatures, the maximum-likelihood estimate for white
curvature noise), which needs no derivatives. The free ratios ``k_i/a_i``, ``d·_i/a_i`` are the
unknowns, the area factors are held; Gauss-Newton standard errors come from the Jacobian of the
simulated curvatures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from cilia.identify.data import Array, IdentificationData
from cilia.identify.regression import _TERMS, _name
from cilia.identify.validation import _plan, _run, _run_many
from cilia.params import CiliumParams


@dataclass(frozen=True)
class Refinement:
    """The output-error refinement: ratios that minimise the simulation error.

    Made by :func:`~cilia.identify.identify` with ``refine=True`` (the report's
    ``refinement``); the fields are the constructor's arguments.

    Parameters
    ----------
    ratios, standard_errors : dict of str to float [Pa m, Pa m s, Pa m^3 s, Pa m^5 s]
        Refined ``k_i/a_i``, ``d0_i/a_i``, ``d2_i/a_i``, ``d4_i/a_i`` (in these units, keyed by
        :data:`~cilia.identify.RATIO_NAMES`) and their standard errors (Gauss-Newton, from the
        Jacobian of the simulated curvatures and the residual variance); ratios held fixed keep
        their starting value.
    initial_rms, final_rms : ndarray, shape (2,) [1/m]
        Simulation error per segment before and after.
    evaluations : int
        Simulations run.
    converged : bool
        Whether the optimiser met its tolerance.
    covariance : tuple of ndarray, optional [product of the two ratios' units]
        Per segment the 4x4 covariance of ``(k, d0, d2, d4)/a`` (zero rows for fixed ones).
        Default: zeros.
    """

    ratios: dict[str, float]
    standard_errors: dict[str, float]
    initial_rms: Array
    final_rms: Array
    evaluations: int
    converged: bool
    covariance: tuple[Array, Array] = field(
        repr=False, default=(np.zeros((4, 4)), np.zeros((4, 4)))
    )


def _refine(
    params: CiliumParams,
    data: IdentificationData,
    fixed: dict[str, float],
    max_evaluations: int,
) -> tuple[CiliumParams, Refinement]:
    """Output-error least squares over the free ratios, the areas held (module notes)."""
    plan = _plan(params, data)
    area = np.array(params.area)
    start = (
        np.array([[params.stiffness[i], *params.damping[i]] for i in range(2)], dtype=float)
        / area[:, None]
    )
    free = [
        (i, j) for i in range(2) for j, term in enumerate(_TERMS) if _name(term, i) not in fixed
    ]
    # Scale each ratio by its term's typical contribution, so that every unknown is O(1)
    # and the finite-difference steps are meaningful even for d4 ~ 0.
    q_scale = np.nanmax(np.abs(data.q), axis=0)
    qd_scale = np.sqrt(np.mean(data.qd**2, axis=0))
    term_scale = np.stack([q_scale, qd_scale, q_scale**2 * qd_scale, q_scale**4 * qd_scale], axis=1)
    pressure_scale = np.sqrt(np.mean(data.pressure**2, axis=0))
    unit = np.array([pressure_scale[i] / term_scale[i, j] for i, j in free])
    x_start = np.array([start[i, j] for i, j in free]) / unit
    initial = np.sqrt(np.mean((_run(params, plan) - plan.measured) ** 2, axis=0))
    # Residuals weighted by the measurement noise per segment (maximum likelihood for white
    # noise); a floor keeps noise-free data well scaled.
    floor = np.maximum(np.asarray(data.noise, dtype=float), 1e-6 * np.ptp(plan.measured, axis=0))
    sigma = np.maximum(floor, 1e-12)
    # The initial state comes from the smooth fit, not the truth: skip its transient (five of
    # the slowest viscous time constants d0/k) so the parameters do not absorb it.
    tau = max(params.damping[i][0] / params.stiffness[i] for i in range(2))
    used = plan.times >= plan.start + 5.0 * tau

    def plant(x: Array) -> CiliumParams | None:
        ratio = start.copy()
        for (i, j), v, u in zip(free, x, unit, strict=True):
            ratio[i, j] = v * u
        absolute = ratio * area[:, None]
        try:
            return params.replace(
                stiffness=(float(absolute[0, 0]), float(absolute[1, 0])),
                damping=(tuple(map(float, absolute[0, 1:])), tuple(map(float, absolute[1, 1:]))),
            )
        except ValueError:
            return None

    bad = np.full(2 * int(used.sum()), 1e6)
    count = [0]
    cache: dict[bytes, Array] = {}

    def residual_of(run: Array | None) -> Array:
        if run is None:
            return bad
        return ((run[used] - plan.measured[used]) / sigma).ravel()

    def fun(x: Array) -> Array:
        key = x.tobytes()
        if key not in cache:
            p = plant(x)
            count[0] += 1
            cache.clear()
            cache[key] = residual_of(_run_many([p], plan)[0] if p is not None else None)
        return cache[key]

    def jac(x: Array) -> Array:
        base = fun(x)
        steps = 1e-5 * np.maximum(np.abs(x), 1e-2)
        plants = [plant(x + np.eye(x.size)[j] * steps[j]) for j in range(x.size)]
        runs = iter(_run_many([p for p in plants if p is not None], plan))
        count[0] += sum(p is not None for p in plants)
        columns = []
        for j, p in enumerate(plants):
            run = next(runs) if p is not None else None
            columns.append((residual_of(run) - base) / steps[j])
        return np.stack(columns, axis=1)

    solution = optimize.least_squares(
        fun,
        x_start,
        jac=jac,
        method="trf",
        x_scale="jac",
        max_nfev=max_evaluations,
        xtol=1e-10,
        ftol=1e-10,
        gtol=1e-10,
    )
    best = plant(solution.x)
    assert best is not None
    dof = max(solution.fun.size - x_start.size, 1)
    s2 = 2.0 * solution.cost / dof
    cov_x = s2 * np.linalg.pinv(solution.jac.T @ solution.jac)
    ratios: dict[str, float] = {}
    errors: dict[str, float] = {}
    covariance = (np.zeros((4, 4)), np.zeros((4, 4)))
    for k, (i, j) in enumerate(free):
        for m, (i2, j2) in enumerate(free):
            if i2 == i:
                covariance[i][j, j2] = cov_x[k, m] * unit[k] * unit[m]
    for i in range(2):
        for j, term in enumerate(_TERMS):
            label = f"{_name(term, i)}/a{i + 1}"
            k = free.index((i, j)) if (i, j) in free else None
            ratios[label] = float(solution.x[k] * unit[k]) if k is not None else float(start[i, j])
            errors[label] = float(math.sqrt(max(covariance[i][j, j], 0.0)))
    final = _run(best, plan)
    refinement = Refinement(
        ratios=ratios,
        standard_errors=errors,
        initial_rms=initial,
        final_rms=np.sqrt(np.mean((final - plan.measured) ** 2, axis=0)),
        evaluations=count[0],
        converged=bool(solution.status > 0),
        covariance=covariance,
    )
    return best, refinement
