"""The entry point :func:`identify`: data -> regression -> checks -> refinement -> validation."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from cilia.identify.data import Array, IdentificationData, _enough, _require_excitation
from cilia.identify.refinement import _refine
from cilia.identify.regression import (
    _SEGMENT_PARAMETERS,
    _TERMS,
    COUPLING_THRESHOLD,
    PARAMETER_NAMES,
    RATIO_NAMES,
    _blocks,
    _check_block,
    _coupling,
    _dynamic_forces,
    _fixed,
    _min_damping,
    _name,
    _operating_curvature,
    _positive_damping,
    _segment_outputs,
    _solve,
    _weights,
)
from cilia.identify.report import IdentificationReport, IdentificationWarning
from cilia.identify.validation import _plan, _run, _validation
from cilia.params import CiliumParams
from cilia.simulation import SimulationError


def identify(
    data: IdentificationData,
    prior: CiliumParams | None = None,
    *,
    formulation: str = "ratio",
    fixed: Mapping[str, float] | None = None,
    weights: ArrayLike | None = None,
    estimate_scale: bool = False,
    validate: bool = True,
    refine: bool = False,
    max_evaluations: int = 12,
    name: str = "identified cilium",
) -> IdentificationReport:
    """Fits ``k_i, d·_i, a_i`` (or their ratios) of eq. (1)-(2) to measured data (eq. 3).

    Parameters
    ----------
    data : IdentificationData
        Rows from :func:`identification_data` (or ``IdentificationData.from_derivatives``).
    prior : CiliumParams, optional
        The known parameters: lengths, masses, inertias (for ``M q'' + C q'``), densities and
        gravity (for the buoyant gravity ``G(q)``; both in ``delta``), pressure limits, and the
        ``a_i`` used when only ratios are identified. The identified parameters keep its
        gravity and densities. Default: the shipped default cilium.
    formulation : {'ratio', 'paper'}, optional
        See the module notes; ``'ratio'`` (default) is well conditioned, ``'paper'`` is eq. (3).
    fixed : mapping of str to float, optional [N m^3, N m^3 s, N m^5 s, N m^7 s, m^4]
        Parameters held at known values, by the paper's names (``'k1'``, ``'d4_2'``, ``'a1'``,
        ...; ``k``, ``d0``, ``d2``, ``d4``, ``a`` in these units), e.g.
        ``{'a1': 2.98e-13, 'a2': 5.81e-14}`` from the cavity geometry, or
        ``{'d4_1': 0, 'd4_2': 0}`` for a quadratic damping.
    weights : array_like, shape (N,) or (N, 2), optional [-]
        Non-negative row weights (per sample time, or per sample time and segment); rows of
        weight 0 are left out, e.g. frames next to a valve switch. Default: all 1.
    estimate_scale : bool, optional
        Ratio formulation: make ``1/a_i`` a regression coefficient (the ``delta_i`` column).
        Default False.
    validate : bool, optional
        Simulate the identified model with the measured pressures (:func:`validate`). Default
        True.
    refine : bool, optional
        Refine the ratios by output error (simulation error least squares; the areas held),
        starting from the linear fit. Costs ``~(free ratios + 1)`` simulations per iteration.
        Default False.
    max_evaluations : int, optional
        Most optimiser iterations of the refinement, >= 1. Default 12.
    name : str, optional
        Label of the identified :class:`~cilia.CiliumParams`. Default ``'identified cilium'``.

    Returns
    -------
    IdentificationReport
        The estimates and ratios with their standard errors, the regression, the damping and
        coupling checks, the refinement and validation when asked for, the identified
        parameters (None when unphysical) and the findings in words.

    Raises
    ------
    ValueError
        Bad arguments, or data that cannot determine the unknowns (a constant pressure, a
        segment that never moves, too few rows).

    Warns
    -----
    IdentificationWarning
        When an identified ``d_i(q)`` is not positive over the measured range, or the
        identified parameters are not a valid cilium.

    Notes
    -----
    The residual variance behind the standard errors is taken over the rows' effective degrees
    of freedom (``data.effective_rows``): six cycles folded into one give the same fitted row at
    each phase six times, which counts once. On the default cilium with 1 % curvature noise the
    errors of ``k_i/a_i`` and ``d_i(q)/a_i`` then scatter with about one standard error (0.8-1.2
    over 16 noise draws). Noise-free, the error is the derivatives' bias at the valve switches,
    which the residual only roughly measures.
    """
    if not isinstance(data, IdentificationData):
        raise ValueError("data must be an IdentificationData (see identification_data)")
    prior = prior if prior is not None else CiliumParams.default()
    if not isinstance(prior, CiliumParams):
        raise ValueError("prior must be a cilia.CiliumParams")
    if formulation not in ("ratio", "paper"):
        raise ValueError(f"formulation must be 'ratio' or 'paper', got {formulation!r}")
    if int(max_evaluations) != max_evaluations or max_evaluations < 1:
        raise ValueError(f"max_evaluations must be an integer >= 1, got {max_evaluations!r}")
    fixed_values = _fixed(fixed)
    rows = data.rows
    _enough(rows)
    w = _weights(weights, rows)
    _require_excitation(data)
    inertia, gravity = _dynamic_forces(prior, data)
    delta = inertia + gravity
    blocks, sources = _blocks(data, prior, delta, formulation, fixed_values, estimate_scale)
    for i, block in enumerate(blocks):
        _check_block(block, i, formulation)
        needed = block.columns.shape[1] + 2
        if np.count_nonzero(w[:, i]) < needed:
            raise ValueError(f"segment {i + 1}: {rows} rows cannot determine its unknowns")
    fit = _solve(blocks, w, formulation, rows, data.effective_rows)
    if not math.isfinite(fit.condition_number) or fit.condition_number > 1e12:
        raise ValueError(
            f"the regressor is rank deficient (condition number {fit.condition_number:.3g}): "
            "the data cannot separate the unknowns; fix some or excite the cilium more"
        )

    notes: list[str] = []
    problems: list[str] = []
    for i in range(2):
        stiffness_ratio = _segment_outputs(
            fit, blocks[i], i, fixed_values, formulation, sources[i]
        )[2][0]
        if stiffness_ratio > 0.0:
            fit, note = _positive_damping(
                fit,
                blocks,
                w,
                i,
                fixed_values,
                formulation,
                float(np.min(data.q[:, i])),
                float(np.max(data.q[:, i])),
                _operating_curvature(prior, stiffness_ratio, i),
            )
            if note is not None:
                notes.append(note)

    estimates: dict[str, float] = {}
    errors: dict[str, float] = {}
    ratios: dict[str, float] = {}
    ratio_errors: dict[str, float] = {}
    ratio_cov: list[Array] = []
    absolute: list[Array] = []
    for i in range(2):
        values, se, r, r_se, r_cov = _segment_outputs(
            fit, blocks[i], i, fixed_values, formulation, sources[i]
        )
        absolute.append(values)
        ratio_cov.append(r_cov)
        for name_j, v, e in zip(_SEGMENT_PARAMETERS[i], values, se, strict=True):
            estimates[name_j] = float(v)
            errors[name_j] = float(e)
        for j, term in enumerate(_TERMS):
            label = f"{_name(term, i)}/a{i + 1}"
            ratios[label] = float(r[j])
            ratio_errors[label] = float(r_se[j])
    estimates = {n: estimates[n] for n in PARAMETER_NAMES}
    errors = {n: errors[n] for n in PARAMETER_NAMES}
    ratios = {n: ratios[n] for n in RATIO_NAMES}
    ratio_errors = {n: ratio_errors[n] for n in RATIO_NAMES}

    unit = "N m^2" if formulation == "paper" else "Pa"
    for i in range(2):
        spread = float(np.ptp(fit.lhs[:, i]))
        share = fit.residual_rms[i] / spread if spread > 0 else math.nan
        notes.append(
            f"segment {i + 1}: R^2 = {fit.r2[i]:.4f}, residual RMS {fit.residual_rms[i]:.3g} "
            f"{unit} ({100 * share:.2f}% of the left-hand side's range)"
        )
    # Inertia's and gravity's shares of the pressure balance, with the known (fixed or prior)
    # area factors.
    known_area = np.array([fixed_values.get(f"a{i + 1}", prior.area[i]) for i in range(2)])
    balance = np.linalg.norm(data.pressure * known_area, axis=0)
    inertia_share = np.linalg.norm(inertia, axis=0) / balance
    gravity_share = np.linalg.norm(gravity, axis=0) / balance
    with_gravity = any(g != 0.0 for g in prior.gravity)
    if with_gravity:
        notes.append(
            f"gravity included: delta = M q'' + C q' + G(q) with the prior's gravity "
            f"({prior.gravity[0]:g}, {prior.gravity[1]:g}) m/s^2 and buoyancy (body "
            f"{prior.body_density:g}, fluid {prior.fluid_density:g} kg/m^3); G is "
            + " and ".join(f"{100 * s:.2g}%" for s in gravity_share)
            + " of A P"
        )
    if formulation == "paper" and np.nanmin(fit.r2) < 0.5:
        delta_share = np.linalg.norm(delta, axis=0) / balance
        notes.append(
            "the paper's regression is degenerate here: delta = M q'' + C q'"
            + (" + G(q)" if with_gravity else "")
            + " is "
            + " and ".join(f"{100 * s:.2g}%" for s in delta_share)
            + " of A P, below what the fit can resolve (R^2 "
            + ", ".join(f"{r:.3f}" for r in fit.r2)
            + "), so pi is determined only up to scale and pi = 0 explains the data about as "
            "well (DESIGN.md §7); use formulation='ratio' or fix a_i"
        )
    if formulation == "ratio":
        for i, source in enumerate(sources):
            if source == "prior":
                notes.append(
                    f"segment {i + 1}: only ratios identified; a{i + 1} = {prior.area[i]:.4g} m^4 "
                    "is the prior's and sets the absolute k and d"
                )
            elif source == "fit":
                label = f"a{i + 1}"
                rel = errors[label] / abs(estimates[label]) if estimates[label] else math.inf
                notes.append(
                    f"segment {i + 1}: scale identified from delta, {label} = "
                    f"{estimates[label]:.4g} m^4 ± {100 * rel:.2g}%"
                )

    params, reason = _build_params(prior, absolute, name)
    if reason is not None:
        problems.append(reason)
        warnings.warn(reason, IdentificationWarning, stacklevel=2)

    refinement = None
    if refine and params is not None:
        try:
            params, refinement = _refine(params, data, fixed_values, int(max_evaluations))
        except (SimulationError, ValueError) as error:
            problems.append(f"refinement failed: {error}")
        else:
            ratios = dict(refinement.ratios)
            ratio_errors = dict(refinement.standard_errors)
            ratio_cov = list(refinement.covariance)
            for i in range(2):
                area = params.area[i]
                absolute[i] = np.array([*np.array(_ratios_of(ratios, i)) * area, area])
                for term in _TERMS:
                    label = _name(term, i)
                    if label not in fixed_values:
                        estimates[label] = ratios[f"{label}/a{i + 1}"] * area
                        errors[label] = ratio_errors[f"{label}/a{i + 1}"] * area
            notes.append(
                "refined by output error: simulation RMS "
                + ", ".join(f"{v:.3g}" for v in refinement.initial_rms)
                + " -> "
                + ", ".join(f"{v:.3g}" for v in refinement.final_rms)
                + f" 1/m in {refinement.evaluations} simulations"
                + ("" if refinement.converged else " (not converged)")
            )

    correlations = [_correlation(ratio_cov[i][1:, 1:]) for i in range(2)]
    for i in range(2):
        corr = correlations[i]
        off = [abs(corr[0, 1]), abs(corr[0, 2]), abs(corr[1, 2])]
        if np.all(np.isfinite(off)) and max(off) > 0.9:
            notes.append(
                f"segment {i + 1}: the damping coefficients are collinear (|correlation| up to "
                f"{max(off):.3f}); relative errors d0 {_percent(ratio_errors, ratios, 1, i)}, "
                f"d2 {_percent(ratio_errors, ratios, 2, i)}, d4 "
                f"{_percent(ratio_errors, ratios, 3, i)}: only the function d(q) is well "
                "determined"
            )

    coupling = _coupling(data, blocks, w) if all(b.columns.shape[1] for b in blocks) else None
    if coupling is not None:
        for i in range(2):
            verdict = (
                "the diagonal model cannot represent it (DESIGN.md §5: D_full)"
                if coupling.detected[i]
                else f"below the {100 * COUPLING_THRESHOLD:.0f}% that would show coupling"
            )
            notes.append(
                f"segment {i + 1}: coupled drag terms (the other segment's rate q{2 - i}') "
                f"explain {100 * coupling.explained[i]:.0f}% of the diagonal model's residual "
                f"variance (RMS {coupling.residual_rms[i]:.3g} -> "
                f"{coupling.coupled_residual_rms[i]:.3g} {unit}): {verdict}"
            )

    ranges = tuple((float(np.min(data.q[:, i])), float(np.max(data.q[:, i]))) for i in range(2))
    minimum = np.zeros(2)
    positive = [True, True]
    for i in range(2):
        low, high = ranges[i]
        value, where = _min_damping(np.array(_ratios_of(ratios, i)[1:]), low, high)
        abs_value, abs_where = _min_damping(np.asarray(absolute[i][1:4]), low, high)
        minimum[i] = value
        if not (value > 0.0 and abs_value > 0.0):
            positive[i] = False
            message = (
                f"segment {i + 1}: the identified damping d{i + 1}(q) is not positive over the "
                f"measured range [{low:.4g}, {high:.4g}] 1/m (minimum d/a = {value:.3g} Pa s m "
                f"at q = {where:.4g} 1/m, minimum d = {abs_value:.3g} N s m^3 at q = "
                f"{abs_where:.4g} 1/m): the model would inject energy there"
            )
            problems.append(message)
            warnings.warn(message, IdentificationWarning, stacklevel=2)

    validation = None
    if validate and params is not None:
        try:
            plan = _plan(params, data)
            validation = _validation(_run(params, plan), plan)
        except (SimulationError, ValueError) as error:
            problems.append(f"validation simulation failed: {error}")
        else:
            notes.append(
                "validation (simulated with the measured pressures): RMS "
                + ", ".join(f"{v:.3g}" for v in validation.rms)
                + " 1/m = "
                + ", ".join(f"{100 * v:.2f}%" for v in validation.relative_rms)
                + " of the range, R^2 "
                + ", ".join(f"{v:.4f}" for v in validation.r2)
            )

    return IdentificationReport(
        formulation=formulation,
        estimates=estimates,
        standard_errors=errors,
        ratios=ratios,
        ratio_standard_errors=ratio_errors,
        scale_source=(sources[0], sources[1]),
        fixed=fixed_values,
        fit=fit,
        damping_range=(ranges[0], ranges[1]),
        damping_minimum=minimum,
        damping_positive=(positive[0], positive[1]),
        damping_correlation=(correlations[0], correlations[1]),
        inertia_share=inertia_share,
        gravity_share=gravity_share,
        coupling=coupling,
        refinement=refinement,
        params=params,
        validation=validation,
        problems=tuple(problems),
        notes=tuple(notes),
        data=data,
        ratio_covariance=(ratio_cov[0], ratio_cov[1]),
    )


def _ratios_of(ratios: Mapping[str, float], segment: int) -> list[float]:
    """``(k, d0, d2, d4)/a`` of one segment (0-based) from a ratio dict."""
    return [ratios[f"{_name(t, segment)}/a{segment + 1}"] for t in _TERMS]


def _correlation(cov: Array) -> Array:
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return cov / np.outer(sd, sd)


def _percent(errors: dict[str, float], values: dict[str, float], term: int, segment: int) -> str:
    label = f"{_name(_TERMS[term], segment)}/a{segment + 1}"
    v = values[label]
    return f"{100 * errors[label] / abs(v):.2g}%" if v else "inf"


def _build_params(
    prior: CiliumParams, absolute: list[Array], name: str
) -> tuple[CiliumParams | None, str | None]:
    for i in range(2):
        for j, label in ((0, "stiffness k"), (4, "area factor a")):
            if not absolute[i][j] > 0.0:
                return None, (
                    f"segment {i + 1}: identified {label}{i + 1} = {absolute[i][j]:.3g} is not > 0"
                )
    try:
        params = prior.replace(
            stiffness=(float(absolute[0][0]), float(absolute[1][0])),
            area=(float(absolute[0][4]), float(absolute[1][4])),
            damping=(tuple(map(float, absolute[0][1:4])), tuple(map(float, absolute[1][1:4]))),
            damping_model="diagonal",
            name=name,
        )
    except ValueError as error:
        return None, f"the identified parameters are not a valid cilium: {error}"
    return params, None
