"""Identification with the coupled drag matrix: the model a continuum cilium needs.

The paper's diagonal damping ``d_i(q_i)`` (eq. 2) drops the off-diagonal coupling of the
resistive drag (DESIGN.md §5); on a Cosserat-rod cilium that coupling dominates the tip
segment's residual as soon as the drive is faster than a few seconds per cycle (held-out R² of
the diagonal model 0.95 at a 2-s trapezoid, 0.999 at 8 s). This formulation keeps the physics
of eq. (1) with ``D(q) = d ∫ J_sᵀ J_s ds`` (the core's ``full_drag`` damping model), divided by
``a_i`` and regressed on the pressure, per segment::

    P_i = (k_i/a_i) q_i + (d/a_i) [U(q) q']_i + delta_i / a_i,    U = ∫ J_sᵀ J_s ds,

two unknowns per segment, well conditioned, linear. ``delta = M q'' + C q' + G(q)`` comes from
the prior as in the other formulations. The drag coefficient ``d`` is one number shared by both
rows, so the two estimates ``d/a_1`` and ``d/a_2`` also fix the ratio ``a_1/a_2``: the model
keeps the prior's ``a_1``, sets ``d = (d/a_1) a_1`` and ``a_2 = d / (d/a_2)``, and then
``k_i = (k_i/a_i) a_i``. The controller needs only the ratios, which are exactly those fitted.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from cilia import _cilia
from cilia.identify.data import Array, IdentificationData, _enough, _require_excitation
from cilia.identify.regression import _dynamic_forces
from cilia.identify.report import IdentificationWarning
from cilia.identify.validation import Validation, validate
from cilia.model import Cilium
from cilia.params import CiliumParams

__all__ = ["CoupledFit", "identify_coupled"]


@dataclass(frozen=True)
class CoupledFit:
    """The coupled-drag model fitted to data.

    Made by :func:`identify_coupled`; the fields are the constructor's arguments.

    Parameters
    ----------
    params : CiliumParams
        The identified model (``damping_model='full_drag'``; its diagonal ``damping`` is the
        eq. (2) fit to the identified drag matrix's diagonal, for tools that need one).
    ratios : dict of str to float [Pa m (k/a), Pa s/m^4 (d/a)]
        ``k1/a1, d/a1, k2/a2, d/a2``: pressure per unit curvature, and the drag coefficient
        ``d`` (N s/m^2) over the area factor.
    standard_errors : dict of str to float [Pa m (k/a), Pa s/m^4 (d/a)]
        Their standard errors (over the rows' effective degrees of freedom).
    r2 : ndarray, shape (2,) [-]
        Coefficient of determination of the regression per segment.
    residual_rms : ndarray, shape (2,) [Pa]
        RMS residual of the regression per segment.
    condition_numbers : (float, float) [-]
        Of each segment's column-scaled regressor.
    validation : Validation or None
        The model simulated with the measured pressures (None when not asked for, or when
        the model could not be simulated).
    """

    params: CiliumParams
    ratios: dict[str, float]
    standard_errors: dict[str, float]
    r2: Array
    residual_rms: Array
    condition_numbers: tuple[float, float]
    validation: Validation | None

    def summary(self) -> str:
        """A few lines of text: the ratios with errors, R², validation.

        Returns
        -------
        str
            The ratios with their standard errors, the drag coefficient (N s/m^2), each
            segment's R², residual RMS (Pa) and condition number, and the validation's error
            when there is one.
        """
        lines = ["identification (coupled-drag formulation)"]
        for name, value in self.ratios.items():
            lines.append(f"  {name:<6} = {value:.6g}  ± {self.standard_errors[name]:.3g}")
        lines.append(f"  drag coefficient d = {self.params.drag_coefficient:.4g} N s/m^2")
        for i in range(2):
            lines.append(
                f"  segment {i + 1}: R^2 = {self.r2[i]:.4f}, residual RMS "
                f"{self.residual_rms[i]:.3g} Pa, condition number {self.condition_numbers[i]:.3g}"
            )
        if self.validation is not None:
            v = self.validation
            lines.append(
                "  validation: RMS "
                + ", ".join(f"{100 * r:.2f}%" for r in v.relative_rms)
                + " of the range, R^2 "
                + ", ".join(f"{r:.4f}" for r in v.r2)
            )
        return "\n".join(lines)


def identify_coupled(
    data: IdentificationData,
    prior: CiliumParams | None = None,
    *,
    validate_model: bool = True,
    name: str = "identified cilium (coupled drag)",
) -> CoupledFit:
    """Fits ``k_i/a_i`` and the drag coefficient of the coupled drag matrix (module notes).

    Per segment the pressure less ``delta_i / a_i`` (``delta = M q'' + C q' + G(q)`` from the
    prior) is regressed on ``q_i`` and ``[U(q) q']_i``, ``U = ∫ J_sᵀ J_s ds``; the shared drag
    coefficient then fixes ``a_2`` from the prior's ``a_1``.

    Parameters
    ----------
    data : IdentificationData
        Rows from :func:`~cilia.identify.identification_data`.
    prior : CiliumParams, optional
        Lengths, masses, inertias, gravity, pressure limits and ``a_1``. Default: the shipped
        cilium.
    validate_model : bool, optional
        Simulate the identified model with the measured pressures (:func:`validate`). Default
        True; a model that cannot be simulated gives an :class:`IdentificationWarning` and
        ``validation=None`` instead of an error.
    name : str, optional
        Label of the identified parameters. Default ``'identified cilium (coupled drag)'``.

    Returns
    -------
    CoupledFit
        The identified parameters, the ratios with their standard errors, the regression's
        statistics and the validation.

    Raises
    ------
    ValueError
        Bad arguments, a constant pressure, or identified ratios that are not positive (the data
        do not show a cilium that bends under pressure and is damped by the fluid).

    Warns
    -----
    IdentificationWarning
        When ``validate_model`` is set and the identified model cannot be simulated.
    """
    if not isinstance(data, IdentificationData):
        raise ValueError("data must be an IdentificationData (see identification_data)")
    prior = prior if prior is not None else CiliumParams.default()
    if not isinstance(prior, CiliumParams):
        raise ValueError("prior must be a cilia.CiliumParams")
    _enough(data.rows)
    _require_excitation(data)
    inertia, gravity = _dynamic_forces(prior, data)
    delta = inertia + gravity
    unit = Cilium(prior.replace(damping_model="full_drag", drag_coefficient=1.0))
    drag_rate = np.einsum("nij,nj->ni", unit.damping_matrix(data.q), data.qd)
    dof = data.effective_rows or (float(data.rows), float(data.rows))
    ratios: dict[str, float] = {}
    errors: dict[str, float] = {}
    r2 = np.empty(2)
    rms = np.empty(2)
    conditions = []
    for i in range(2):
        lhs = data.pressure[:, i] - delta[:, i] / prior.area[i]
        columns = np.column_stack([data.q[:, i], drag_rate[:, i]])
        scale = np.sqrt(np.mean(columns**2, axis=0))
        if not np.all(scale > 0.0):
            raise ValueError(f"segment {i + 1}: the curvature or its rate never moves")
        scaled = columns / scale
        coef, *_ = np.linalg.lstsq(scaled, lhs, rcond=None)
        residual = lhs - scaled @ coef
        singular = np.linalg.svd(scaled, compute_uv=False)
        conditions.append(float(singular[0] / singular[-1]))
        freedom = max(dof[i] - 2.0, 1.0)
        variance = float(residual @ residual) / data.rows * dof[i] / freedom
        cov = np.linalg.inv(scaled.T @ scaled) * variance * data.rows / dof[i]
        values = coef / scale
        sd = np.sqrt(np.diag(cov)) / scale
        ratios[f"k{i + 1}/a{i + 1}"], ratios[f"d/a{i + 1}"] = (float(v) for v in values)
        errors[f"k{i + 1}/a{i + 1}"], errors[f"d/a{i + 1}"] = (float(v) for v in sd)
        centered = lhs - lhs.mean()
        r2[i] = 1.0 - float(residual @ residual) / float(centered @ centered)
        rms[i] = float(np.sqrt(np.mean(residual**2)))
    if not all(v > 0.0 for v in ratios.values()):
        raise ValueError(
            "identified ratios are not all positive "
            + ", ".join(f"{k} = {v:.4g}" for k, v in ratios.items())
            + ": the data do not show a cilium bent by pressure and damped by the fluid"
        )
    a1 = prior.area[0]
    drag = ratios["d/a1"] * a1
    area = (a1, drag / ratios["d/a2"])
    stiffness = (ratios["k1/a1"] * area[0], ratios["k2/a2"] * area[1])
    reach = [
        1.5 * area[i] * max(abs(prior.pressure_max[i]), abs(prior.pressure_min[i])) / stiffness[i]
        for i in range(2)
    ]
    diagonal = _cilia.fit_diagonal_damping(list(prior.length), drag, reach)
    params = prior.replace(
        stiffness=stiffness,
        area=area,
        drag_coefficient=drag,
        damping=diagonal,
        damping_model="full_drag",
        name=name,
    )
    validation = None
    if validate_model:
        try:
            validation = validate(params, data)
        except Exception as e:  # a model that cannot be simulated is reported, not fatal
            warnings.warn(
                f"the coupled-drag model could not be validated: {e}",
                IdentificationWarning,
                stacklevel=2,
            )
    return CoupledFit(
        params=params,
        ratios=ratios,
        standard_errors=errors,
        r2=r2,
        residual_rms=rms,
        condition_numbers=(conditions[0], conditions[1]),
        validation=validation,
    )
