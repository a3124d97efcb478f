"""The linear regression of eq. (3) and its statistics (paper Sec. II-C, DESIGN.md §7).

Per segment and sample the known ``delta = M q'' + C q' + G(q)`` and the measured
``q, q', P`` give one row. ``delta`` collects the forces of eq. (1) that the prior determines:
the paper's dynamic forces ``M q'' + C q'`` (lengths, masses, inertias) and, when the prior has
gravity on, the generalized buoyant gravity ``G(q)`` (densities and gravity, DESIGN.md §4; the
paper has none). The identified parameters keep the prior's gravity, so it must be in
``delta``: without it ``K`` would absorb ``G``. Two formulations are offered:

* ``formulation="paper"`` — eq. (3): per segment and sample the row
  ``delta_i = -k_i q_i - (d0_i + d2_i q_i^2 + d4_i q_i^4) q_i' + a_i P_i``, i.e. ``delta = Y pi``
  with ``pi = (k1, k2, d0_1, d0_2, d2_1, d2_2, d4_1, d4_2, a1, a2)``, stacked over all samples and
  solved by least squares (the pseudo-inverse of the paper). With mg-scale masses in glycerol
  and no gravity ``delta`` is ~1e-4 of ``A P``: ``Y`` has a near-null vector (the true ``pi``)
  and ``pi`` is determined only up to scale; ``pi = 0`` explains ``delta`` almost as well as
  any ``pi``. The report says so (R² of the fit, ``delta``'s share of the pressure balance).
* ``formulation="ratio"`` (default) — eq. (1) divided by ``a_i`` and regressed on the pressure,
  ``P_i = (k_i/a_i) q_i + (d0_i/a_i) q_i' + (d2_i/a_i) q_i^2 q_i' + (d4_i/a_i) q_i^4 q_i'
  + delta_i / a_i``, which estimates the ratios the controller needs (DESIGN.md §6-7) and is
  well conditioned. The ``delta_i / a_i`` term uses a known ``a_i`` (``fixed`` or the prior's)
  unless ``estimate_scale=True`` makes ``1/a_i`` a regression coefficient (identifiable only
  when inertia or gravity is significant). Fixing an absolute parameter of segment ``i``
  (``k_i`` or a ``d·_i``) also makes the scale identifiable: its term
  ``(p/a_i) x = (1/a_i)(p x)`` joins the ``delta_i`` column.

Columns are scaled to unit RMS before solving (raw units span ~30 orders of magnitude), the
condition number reported is that of the scaled regressor, and standard errors come from the
residual variance and ``(YᵀY)^-1`` of the scaled problem, per segment (the two segments'
unknowns never share a row, so the stacked problem is block diagonal), propagated to the
ratios and absolute values by the delta method.

Beyond the paper: the fit checks ``d_i(q) > 0`` over the measured range (and warns when not);
when the polynomial is positive there but not up to the simulator's check range
``|q| <= 1.5 a P_max / k``, the segment is refitted with ``d_i(q) >= eps`` imposed there (the
closest model the simulator accepts). A richer regression with coupled-drag terms (DESIGN.md
§5) measures how much of the residual the diagonal model cannot represent.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from cilia.identify.data import _MIN_ROWS, Array, IdentificationData
from cilia.model import Cilium
from cilia.params import CiliumParams

#: The paper's unknowns ``pi`` in the paper's order (Sec. II-C).
PARAMETER_NAMES = ("k1", "k2", "d0_1", "d0_2", "d2_1", "d2_2", "d4_1", "d4_2", "a1", "a2")

# Per segment: the four terms of eq. (1) that the regression weighs, then the area factor.
_TERMS = ("k", "d0", "d2", "d4")


def _name(term: str, segment: int) -> str:
    """``k1``, ``d0_1``, ``a2``, ... (segment is 0-based)."""
    return f"{term}{segment + 1}" if term in ("k", "a") else f"{term}_{segment + 1}"


_SEGMENT_PARAMETERS = tuple(tuple(_name(t, i) for t in (*_TERMS, "a")) for i in range(2))

#: The ratios the controller needs, ``k_i/a_i`` and ``d·_i/a_i``, per segment.
RATIO_NAMES = tuple(f"{_name(t, i)}/a{i + 1}" for i in range(2) for t in _TERMS)

#: Fraction of the diagonal model's residual variance that coupled drag terms must explain
#: before the report says the data show coupling the diagonal model cannot represent. On the
#: default cilium at 25 frames/s, a diagonal plant gives 5 % (noise-free) to 29 % (1 % curvature
#: noise) through the derivative errors the extra columns absorb; a full-drag plant gives 88-98 %
#: in the tip segment's rows and 21-62 % in the base segment's, where the coupling is smaller
#: relative to ``D_11`` and mostly absorbed by it (q1' and q2' are 97 % correlated under the
#: synchronous trapezoid). See ``tests/python/test_identify.py``.
COUPLING_THRESHOLD = 0.5


@dataclass(frozen=True)
class LinearFit:
    """The linear least-squares problem that was solved, and its solution.

    Made by :func:`~cilia.identify.identify` (the report's ``fit``); the fields are the
    constructor's arguments. The units of the coefficients are those of the unknowns:
    ``k_i`` in N m^3, ``d0_i, d2_i, d4_i`` in N m^3 s, N m^5 s, N m^7 s and ``a_i`` in m^4
    (``'paper'``); ``k_i/a_i`` in Pa m, ``d0_i/a_i, d2_i/a_i, d4_i/a_i`` in Pa m s, Pa m^3 s,
    Pa m^5 s and ``1/a_i`` in 1/m^4 (``'ratio'``).

    Parameters
    ----------
    formulation : {'paper', 'ratio'}
        Which regression was solved (module notes).
    unknowns : tuple of str
        Names of the regression coefficients, in column order: paper names (``k1``, ...) for
        ``'paper'``; ratio names (``k1/a1``, ...) and ``1/a1`` for ``'ratio'``.
    coefficients, standard_errors : ndarray, shape (U,) [unit of each unknown]
        The solution and its standard errors, in the units of the unknowns (above).
    covariance : ndarray, shape (U, U) [product of the two unknowns' units]
        Their covariance.
    segment_of : tuple of int
        Segment (0 or 1) of each unknown.
    lhs, fitted, residuals : ndarray, shape (N, 2) [N m^2 or Pa]
        Left-hand side per row and segment (``delta`` in N m^2 for ``'paper'``, the pressure in
        Pa for ``'ratio'``, less any fixed terms), ``Y pi`` and their difference.
    r2 : ndarray, shape (2,) [-]
        Coefficient of determination per segment, ``1 - SS_res / SS_tot`` (centered).
    residual_rms : ndarray, shape (2,) [N m^2 or Pa]
        RMS residual per segment (weighted), in the units of ``lhs``.
    condition_number : float [-]
        Of the column-scaled stacked regressor.
    segment_condition_numbers : tuple of float [-]
        Of each segment's column-scaled regressor.
    column_scales : ndarray, shape (U,) [unit of each column]
        RMS of each raw column (the scaling applied before solving); a column's unit is that
        of ``lhs`` over its unknown's.
    rows : int
        Sample times used (rows per segment).
    """

    formulation: str
    unknowns: tuple[str, ...]
    coefficients: Array
    standard_errors: Array
    covariance: Array
    segment_of: tuple[int, ...]
    lhs: Array
    fitted: Array
    residuals: Array
    r2: Array
    residual_rms: Array
    condition_number: float
    segment_condition_numbers: tuple[float, float]
    column_scales: Array
    rows: int


@dataclass(frozen=True)
class Coupling:
    """What the diagonal model leaves unexplained and a coupled drag would explain.

    A richer regression adds, for segment ``i``'s row, the other segment's rate
    ``q_j' (1, q1^2, q1 q2, q2^2)`` (the off-diagonal of ``D_full``, DESIGN.md §5) and the terms
    ``q_i' (q_j^2, q1 q2)`` that the paper drops from ``D_ii``. Made by
    :func:`~cilia.identify.identify` (the report's ``coupling``).

    Parameters
    ----------
    residual_rms : ndarray, shape (2,) [N m^2 or Pa]
        RMS residual of the diagonal model, in the units of the left-hand side (N m^2 for
        ``'paper'``, Pa for ``'ratio'``).
    coupled_residual_rms : ndarray, shape (2,) [N m^2 or Pa]
        RMS residual with the coupling terms.
    explained : ndarray, shape (2,) [-]
        Fraction of the diagonal model's residual variance the coupling terms explain.
    detected : tuple of bool
        ``explained >= COUPLING_THRESHOLD``.
    """

    residual_rms: Array
    coupled_residual_rms: Array
    explained: Array
    detected: tuple[bool, bool]


def _dynamic_forces(prior: CiliumParams, data: IdentificationData) -> tuple[Array, Array]:
    """The forces of eq. (1) that the prior determines, per row (N m^2).

    Returns the inertial forces ``M(q) q'' + C(q, q') q'`` (known masses, inertias, lengths) and
    the generalized buoyant gravity ``G(q)`` (known densities and gravity, DESIGN.md §4; zero
    when gravity is off); ``delta`` is their sum. Gravity belongs in ``delta`` because the
    identified parameters keep the prior's gravity: leaving it out biases ``k_i/a_i`` by about
    ``G``'s share of the pressure balance (0.4 % at 1 g, 3.8 % at 10 g for the default cilium
    with a 2000 kg/m^3 body in glycerol)."""
    model = Cilium(prior)
    mass = model.mass_matrix(data.q)
    coriolis = model.coriolis(data.q, data.qd)
    inertia = np.einsum("nij,nj->ni", mass, data.qdd) + np.einsum("nij,nj->ni", coriolis, data.qd)
    return inertia, np.asarray(model.gravity_force(data.q), dtype=float).reshape(inertia.shape)


def _terms(data: IdentificationData, segment: int) -> Array:
    """Columns ``q_i, q_i', q_i^2 q_i', q_i^4 q_i'`` of segment ``i`` (the eq. (1)/(2) terms)."""
    q, qd = data.q[:, segment], data.qd[:, segment]
    return np.column_stack([q, qd, q**2 * qd, q**4 * qd])


def _weights(weights: ArrayLike | None, rows: int) -> Array:
    if weights is None:
        return np.ones((rows, 2))
    w = np.asarray(weights, dtype=float)
    if w.shape == (rows,):
        w = np.repeat(w[:, None], 2, axis=1)
    if w.shape != (rows, 2):
        raise ValueError(
            f"weights must have shape (N,) or (N, 2) with N = {rows} rows, got {w.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError("weights must be finite and >= 0")
    for i in range(2):
        if np.count_nonzero(w[:, i]) < _MIN_ROWS:
            raise ValueError(
                f"weights leave {np.count_nonzero(w[:, i])} rows for segment {i + 1}; "
                f"need at least {_MIN_ROWS}"
            )
    return w


def _fixed(fixed: Mapping[str, float] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in (fixed or {}).items():
        if name not in PARAMETER_NAMES:
            raise ValueError(
                f"fixed names unknown parameter {name!r}; allowed: {', '.join(PARAMETER_NAMES)}"
            )
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"fixed value of {name} must be finite, got {value!r}")
        if name.startswith("a") and v <= 0.0:
            raise ValueError(f"fixed value of {name} must be > 0 (m^4), got {v!r}")
        out[name] = v
    return out


@dataclass
class _Block:
    """One segment's part of the stacked problem."""

    lhs: Array
    columns: Array
    unknowns: list[str]
    kind: list[str]  # which parameter (k, d0, d2, d4, a, s=1/a) each column estimates
    scale: float | None = None  # known a_i in the ratio formulation


def _blocks(
    data: IdentificationData,
    prior: CiliumParams,
    delta: Array,
    formulation: str,
    fixed: dict[str, float],
    estimate_scale: bool,
) -> tuple[list[_Block], list[str]]:
    blocks: list[_Block] = []
    sources: list[str] = []
    for i in range(2):
        names = _SEGMENT_PARAMETERS[i]
        terms = _terms(data, i)
        pressure = data.pressure[:, i]
        if formulation == "paper":
            # delta_i = -k q - d0 q' - d2 q^2 q' - d4 q^4 q' + a P  (Sec. II-C)
            columns = np.column_stack([-terms, pressure])
            lhs = delta[:, i].copy()
            free = []
            for j, name in enumerate(names):
                if name in fixed:
                    lhs -= columns[:, j] * fixed[name]
                else:
                    free.append(j)
            blocks.append(
                _Block(lhs, columns[:, free], [names[j] for j in free], [names[j] for j in free])
            )
            sources.append("fixed" if names[4] in fixed else "fit")
            continue
        # Ratio formulation: P = sum (p_j / a) x_j + (1/a) delta. A fixed absolute p_j joins
        # the 1/a column, (p_j / a) x_j = (1/a)(p_j x_j), so it keeps the problem linear.
        scale_column = delta[:, i].copy()
        free = []
        for j, name in enumerate(names[:4]):
            if name in fixed:
                scale_column += fixed[name] * terms[:, j]
            else:
                free.append(j)
        # A term fixed at zero carries no scale (the usual case: d4 = 0 for a quadratic d).
        any_absolute = any(fixed.get(name, 0.0) != 0.0 for name in names[:4])
        unknowns = [f"{names[j]}/a{i + 1}" for j in free]
        kind = [names[j] for j in free]
        lhs = pressure.copy()
        if names[4] in fixed or not (estimate_scale or any_absolute):
            area = fixed.get(names[4], prior.area[i])
            lhs -= scale_column / area
            blocks.append(_Block(lhs, terms[:, free], unknowns, kind, scale=area))
            sources.append("fixed" if names[4] in fixed else "prior")
        else:
            blocks.append(
                _Block(
                    lhs,
                    np.column_stack([terms[:, free], scale_column]),
                    [*unknowns, f"1/a{i + 1}"],
                    [*kind, "s"],
                )
            )
            sources.append("fit")
    return blocks, sources


def _check_block(block: _Block, segment: int, formulation: str) -> None:
    if block.columns.shape[1] == 0:
        return
    scales = np.sqrt(np.mean(block.columns**2, axis=0))
    for name, s in zip(block.unknowns, scales, strict=True):
        if not s > 0.0:
            raise ValueError(
                f"segment {segment + 1}: the column of {name} is zero (the curvature or its rate "
                "never moves): the data cannot determine it; vary the pressure or fix it"
            )
    if formulation == "ratio" and not np.sqrt(np.mean(block.lhs**2)) > 0.0:
        raise ValueError(f"segment {segment + 1}: the pressure is zero at every row")


def _solve(
    blocks: list[_Block],
    weights: Array,
    formulation: str,
    rows: int,
    effective: tuple[float, float] | None = None,
) -> LinearFit:
    """Stacked, column-scaled least squares (eq. 3) with per-segment statistics."""
    total = sum(b.columns.shape[1] for b in blocks)
    design = np.zeros((2 * rows, total))
    lhs = np.zeros(2 * rows)
    scales = np.ones(total)
    lhs_scales = np.ones(2)
    segment_of: list[int] = []
    spans: list[slice] = []
    start = 0
    for i, block in enumerate(blocks):
        p = block.columns.shape[1]
        root = np.sqrt(weights[:, i])
        if p:
            scales[start : start + p] = np.sqrt(np.mean(block.columns**2, axis=0))
        lhs_scales[i] = float(np.sqrt(np.mean(block.lhs**2))) or 1.0
        # Rows alternate segment 1, segment 2 per sample time, as in eq. (3). Each segment's
        # left-hand side is scaled to unit RMS too (delta ~ 1e-12 N m^2, P ~ 1e5 Pa): its
        # unknowns share no row with the other segment's, so the solution is unchanged.
        design[i::2, start : start + p] = block.columns * root[:, None] / scales[start : start + p]
        lhs[i::2] = block.lhs * root / lhs_scales[i]
        segment_of += [i] * p
        spans.append(slice(start, start + p))
        start += p
    beta, *_ = np.linalg.lstsq(design, lhs, rcond=None)
    coefficients = np.zeros(total)
    covariance = np.zeros((total, total))
    fitted = np.zeros((rows, 2))
    residuals = np.zeros((rows, 2))
    lhs_rows = np.zeros((rows, 2))
    r2 = np.zeros(2)
    residual_rms = np.zeros(2)
    conditions = [1.0, 1.0]
    singular: list[Array] = []
    for i, block in enumerate(blocks):
        sl = spans[i]
        p = sl.stop - sl.start
        lhs_rows[:, i] = block.lhs
        if p:
            x = design[i::2, sl]
            sv = np.linalg.svd(x, compute_uv=False)
            singular.append(sv)
            conditions[i] = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
            weighted_residual = lhs[i::2] - x @ beta[sl]
            # Residual variance over the effective degrees of freedom: rows from a smooth fit
            # are not independent (IdentificationData.effective_rows).
            used = int(np.count_nonzero(weights[:, i]))
            if effective is not None:
                used = min(used, effective[i] * used / rows)
            dof = used - p
            dof = dof if dof > 0 else math.nan
            sigma2 = float(weighted_residual @ weighted_residual) / dof
            unscale = lhs_scales[i] / scales[sl]
            coefficients[sl] = beta[sl] * unscale
            covariance[sl, sl] = sigma2 * np.linalg.pinv(x.T @ x) * np.outer(unscale, unscale)
            fitted[:, i] = block.columns @ coefficients[sl]
        residuals[:, i] = block.lhs - fitted[:, i]
        w = weights[:, i]
        mean = np.sum(w * block.lhs) / np.sum(w)
        ss_tot = float(np.sum(w * (block.lhs - mean) ** 2))
        ss_res = float(np.sum(w * residuals[:, i] ** 2))
        r2[i] = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
        residual_rms[i] = math.sqrt(ss_res / np.sum(w))
    all_sv = np.concatenate(singular) if singular else np.ones(1)
    condition = float(all_sv.max() / all_sv.min()) if all_sv.min() > 0 else math.inf
    return LinearFit(
        formulation=formulation,
        unknowns=tuple(n for b in blocks for n in b.unknowns),
        coefficients=coefficients,
        standard_errors=np.sqrt(np.maximum(np.diag(covariance), 0.0)),
        covariance=covariance,
        segment_of=tuple(segment_of),
        lhs=lhs_rows,
        fitted=fitted,
        residuals=residuals,
        r2=r2,
        residual_rms=residual_rms,
        condition_number=condition,
        segment_condition_numbers=(conditions[0], conditions[1]),
        column_scales=scales,
        rows=rows,
    )


def _segment_outputs(
    fit: LinearFit,
    block: _Block,
    segment: int,
    fixed: dict[str, float],
    formulation: str,
    source: str,
) -> tuple[Array, Array, Array, Array, Array]:
    """Absolute ``(k, d0, d2, d4, a)`` and ratios ``(k, d0, d2, d4)/a`` of one segment, with
    standard errors and the ratios' covariance (delta method on the fit's covariance)."""
    names = _SEGMENT_PARAMETERS[segment]
    index = [j for j, s in enumerate(fit.segment_of) if s == segment]
    c0 = fit.coefficients[index]
    cov = fit.covariance[np.ix_(index, index)]
    scale = fit.column_scales[index] if index else np.ones(0)

    def outputs(c: Array) -> Array:
        value = dict(zip(block.kind, c, strict=True))
        absolute = np.zeros(5)
        if formulation == "paper":
            for j, name in enumerate(names):
                absolute[j] = fixed[name] if name in fixed else value[name]
        else:
            if block.scale is not None:
                area = block.scale
            else:
                area = 1.0 / value["s"] if value["s"] != 0 else math.nan
            for j, name in enumerate(names[:4]):
                absolute[j] = fixed[name] if name in fixed else value[name] * area
            absolute[4] = area
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = absolute[:4] / absolute[4]
        return np.concatenate([absolute, ratios])

    center = outputs(c0)
    # Central differences in the scaled coordinates, where every coefficient is O(1).
    beta = c0 * scale
    h = 1e-6 * (float(np.max(np.abs(beta))) if index else 1.0) or 1e-6
    jac = np.zeros((9, len(index)))
    for j in range(len(index)):
        step = np.zeros(len(index))
        step[j] = h / scale[j]
        jac[:, j] = (outputs(c0 + step) - outputs(c0 - step)) / (2.0 * step[j])
    out_cov = jac @ cov @ jac.T if index else np.zeros((9, 9))
    se = np.sqrt(np.maximum(np.diag(out_cov), 0.0))
    for j, name in enumerate(names):
        if name in fixed:
            se[j] = 0.0
    if source == "prior":
        se[4] = math.nan
    return center[:5], se[:5], center[5:], se[5:], out_cov[5:, 5:]


def _operating_curvature(prior: CiliumParams, stiffness_ratio: float, segment: int) -> float:
    """The core's check range ``1.5 a P_max / k`` (``rust/params.rs``) for a ratio ``k/a``."""
    p = max(abs(prior.pressure_max[segment]), abs(prior.pressure_min[segment]))
    return 1.5 * p / stiffness_ratio


def _positive_damping(
    fit: LinearFit,
    blocks: list[_Block],
    weights: Array,
    segment: int,
    fixed: dict[str, float],
    formulation: str,
    low: float,
    high: float,
    q_operating: float,
) -> tuple[LinearFit, str | None]:
    """Refits one segment with ``d_i(q) >= eps`` imposed over the operating range, when the
    least-squares polynomial is positive where measured but turns negative beyond it.

    The simulator and the controller need ``d_i(q) > 0`` up to ``1.5 a P_max / k``
    (``CiliumParams`` validation); the data only see the measured range, where a free ``d4``
    often extrapolates badly. The constrained solution is the closest (in least squares) one
    that the simulator accepts; the covariance stays the unconstrained one.
    """
    block = blocks[segment]
    i = segment
    index = [j for j, s in enumerate(fit.segment_of) if s == i]
    coefficients = fit.coefficients[index]
    names = [_name(t, i) for t in _TERMS[1:]]
    free: list[int | None] = []
    constant = np.zeros(3)
    for k, name in enumerate(names):
        if name in block.kind:
            free.append(block.kind.index(name))
        elif name in fixed:
            if formulation == "ratio" and block.scale is None:
                return fit, None  # a fixed absolute d with a fitted scale: not linear
            free.append(None)
            constant[k] = fixed[name] / (block.scale if formulation == "ratio" else 1.0)
        else:  # pragma: no cover - every term is either free or fixed
            return fit, None
    d = constant.copy()
    for k, j in enumerate(free):
        if j is not None:
            d[k] = coefficients[j]
    measured, _ = _min_damping(d, low, high)
    operating, _ = _min_damping(d, -q_operating, q_operating)
    if operating > 0.0 or measured <= 0.0:
        return fit, None
    grid = np.linspace(0.0, q_operating, 201) ** 2
    largest = max(d[0] + d[1] * u + d[2] * u**2 for u in np.linspace(low**2, high**2, 51))
    eps = 0.01 * largest
    p = len(index)
    root = np.sqrt(weights[:, i])
    scales = fit.column_scales[index]
    lhs_scale = float(np.sqrt(np.mean(block.lhs**2))) or 1.0
    x = block.columns * root[:, None] / scales
    y = block.lhs * root / lhs_scale
    unscale = lhs_scale / scales
    # Constraint rows: d(u_k) = sum_j free coefficient_j u_k^(power j) + constant(u_k) >= eps.
    g = np.zeros((grid.size, p))
    for k, j in enumerate(free):
        if j is not None:
            g[:, j] = grid**k * unscale[j]
    offset = constant[0] + constant[1] * grid + constant[2] * grid**2
    result = optimize.minimize(
        lambda b: 0.5 * float(np.sum((x @ b - y) ** 2)),
        coefficients / unscale,
        jac=lambda b: x.T @ (x @ b - y),
        constraints=[
            {
                "type": "ineq",
                "fun": lambda b: (g @ b + offset - eps) / eps,
                "jac": lambda b: g / eps,
            }
        ],
        method="SLSQP",
        options={"maxiter": 200, "ftol": 1e-14},
    )
    beta = result.x
    if not np.all(g @ beta + offset > 0.0):
        return fit, None
    new = fit.coefficients.copy()
    new[index] = beta * unscale
    fitted = fit.fitted.copy()
    residuals = fit.residuals.copy()
    fitted[:, i] = block.columns @ new[index]
    residuals[:, i] = block.lhs - fitted[:, i]
    w = weights[:, i]
    mean = np.sum(w * block.lhs) / np.sum(w)
    ss_tot = float(np.sum(w * (block.lhs - mean) ** 2))
    ss_res = float(np.sum(w * residuals[:, i] ** 2))
    r2 = fit.r2.copy()
    rms = fit.residual_rms.copy()
    r2[i] = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    rms[i] = math.sqrt(ss_res / np.sum(w))
    updated = dataclasses.replace(
        fit, coefficients=new, fitted=fitted, residuals=residuals, r2=r2, residual_rms=rms
    )
    unit = "Pa s m (d/a)" if formulation == "ratio" else "N s m^3"
    note = (
        f"segment {i + 1}: the least-squares damping polynomial is positive over the measured "
        f"range but not up to the simulator's check range |q| <= {q_operating:.4g} 1/m "
        f"(minimum {operating:.3g} {unit}); refitted with d(q) >= {eps:.3g} there (residual "
        f"RMS {fit.residual_rms[i]:.4g} -> {rms[i]:.4g})"
    )
    return updated, note


def _coupling(data: IdentificationData, blocks: list[_Block], weights: Array) -> Coupling:
    """Residual reduction when the coupled-drag terms join the diagonal model (DESIGN.md §5)."""
    q1, q2 = data.q[:, 0], data.q[:, 1]
    rms = np.zeros(2)
    coupled = np.zeros(2)
    explained = np.zeros(2)
    for i, block in enumerate(blocks):
        j = 1 - i
        other = data.qd[:, j]
        own = data.qd[:, i]
        extra = np.column_stack(
            [
                other,
                other * q1**2,
                other * q1 * q2,
                other * q2**2,
                own * data.q[:, j] ** 2,
                own * q1 * q2,
            ]
        )
        root = np.sqrt(weights[:, i])
        results = []
        for columns in (block.columns, np.column_stack([block.columns, extra])):
            x = columns * root[:, None]
            y = block.lhs * root
            s = np.sqrt(np.mean(x**2, axis=0))
            s[s == 0] = 1.0
            beta, *_ = np.linalg.lstsq(x / s, y, rcond=None)
            r = y - (x / s) @ beta
            results.append(float(r @ r))
        total = float(np.sum(weights[:, i]))
        rms[i] = math.sqrt(results[0] / total)
        coupled[i] = math.sqrt(results[1] / total)
        explained[i] = 1.0 - results[1] / results[0] if results[0] > 0 else 0.0
    detected = (bool(explained[0] >= COUPLING_THRESHOLD), bool(explained[1] >= COUPLING_THRESHOLD))
    return Coupling(rms, coupled, explained, detected)


def _min_damping(coefficients: Array, low: float, high: float) -> tuple[float, float]:
    """Minimum of ``d0 + d2 q^2 + d4 q^4`` over ``q`` in ``[low, high]`` and where (exact: a
    quadratic in ``u = q^2``)."""
    d0, d2, d4 = coefficients
    candidates = [low, high]
    if low < 0.0 < high:
        candidates.append(0.0)
    if d4 != 0.0:
        u = -d2 / (2.0 * d4)
        if u > 0.0:
            for r in (math.sqrt(u), -math.sqrt(u)):
                if low < r < high:
                    candidates.append(r)
    values = [d0 + d2 * x**2 + d4 * x**4 for x in candidates]
    k = int(np.argmin(values))
    return float(values[k]), float(candidates[k])
