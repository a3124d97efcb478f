"""The identification report: the identified model, its uncertainty and the findings in words.

:class:`IdentificationReport` collects the estimates and ratios with their standard errors, the
regression that was solved, the damping checks, the validation and refinement, and writes the
identified parameters as TOML (``save_toml``) or a plain-text ``summary``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from cilia.identify.data import Array, IdentificationData
from cilia.identify.refinement import Refinement
from cilia.identify.regression import (
    _TERMS,
    PARAMETER_NAMES,
    RATIO_NAMES,
    Coupling,
    LinearFit,
    _name,
)
from cilia.identify.validation import Validation
from cilia.params import CiliumParams


class IdentificationWarning(UserWarning):
    """The identified model is not physical where it was measured (e.g. ``d_i(q) <= 0``)."""


@dataclass(frozen=True)
class IdentificationReport:
    """The identified model and how well it explains the data.

    Made by :func:`~cilia.identify.identify`; the fields are the constructor's arguments.
    Absolute parameters are in SI units: ``k_i`` in N m^3, ``d0_i, d2_i, d4_i`` in N m^3 s,
    N m^5 s, N m^7 s, ``a_i`` in m^4; the ratios ``k_i/a_i`` in Pa m and ``d0_i/a_i,
    d2_i/a_i, d4_i/a_i`` in Pa m s, Pa m^3 s, Pa m^5 s.

    Parameters
    ----------
    formulation : str
        ``'paper'`` or ``'ratio'``.
    estimates : dict of str to float [N m^3, N m^3 s, N m^5 s, N m^7 s, m^4]
        Absolute parameters ``k1 ... a2`` (keyed by :data:`~cilia.identify.PARAMETER_NAMES`;
        ``k``, ``d0``, ``d2``, ``d4``, ``a`` in these units), fitted, fixed or (for ``a_i``
        when only ratios are identified) the prior's.
    standard_errors : dict of str to float [N m^3, N m^3 s, N m^5 s, N m^7 s, m^4]
        Their standard errors; 0 for fixed values, NaN where not identified (``a_i`` from the
        prior). Absolute ``k, d`` from ratios and a known ``a_i`` have the ratio's relative error.
    ratios, ratio_standard_errors : dict of str to float [Pa m, Pa m s, Pa m^3 s, Pa m^5 s]
        ``k_i/a_i``, ``d·_i/a_i`` (the controller's needs, keyed by
        :data:`~cilia.identify.RATIO_NAMES`) and their standard errors.
    scale_source : tuple of str
        Per segment where ``a_i`` comes from: ``'fit'``, ``'fixed'`` or ``'prior'``.
    fixed : dict of str to float [N m^3, N m^3 s, N m^5 s, N m^7 s, m^4]
        Parameters held at known values, by the paper's names.
    fit : LinearFit
        The regression (left-hand side, fitted values, residuals per row, condition numbers).
    damping_range : tuple of (float, float) [1/m]
        Measured curvature range per segment, over which ``d_i(q)`` is checked.
    damping_minimum : ndarray, shape (2,) [Pa m s]
        Smallest ``d_i(q)/a_i`` over that range.
    damping_positive : tuple of bool
        Whether ``d_i(q) > 0`` over that range.
    damping_correlation : tuple of ndarray [-]
        Per segment the 3x3 correlation matrix of the ``(d0, d2, d4)`` estimates: near ±1 means
        the data cannot tell the coefficients apart (only the function ``d_i(q)`` is known).
    inertia_share : ndarray, shape (2,) [-]
        ``||(M q'' + C q')_i|| / ||a_i P_i||``: how much of the pressure balance inertia takes.
    gravity_share : ndarray, shape (2,) [-]
        ``||G_i(q)|| / ||a_i P_i||``: how much of it the prior's buoyant gravity takes (included
        in ``delta``; 0 when the prior has gravity off).
    coupling : Coupling or None
        How much of the residual coupled drag terms explain (None when a segment has no free
        unknown).
    refinement : Refinement or None
        The output-error refinement, when ``refine=True`` and it succeeded.
    params : CiliumParams or None
        The identified model for the simulator and controller (None when unphysical).
    validation : Validation or None
        The identified model simulated with the measured pressures (None when not asked for
        or when it failed; ``problems`` says why).
    problems : tuple of str
        Why ``params`` or ``validation`` is missing, or what is unphysical.
    notes : tuple of str
        Findings in words, with numbers: fit quality, degeneracy, coupling, validation.
    data : IdentificationData
        The rows the model was fitted to.
    ratio_covariance : tuple of ndarray, optional [product of the two ratios' units]
        Per segment the 4x4 covariance of ``(k, d0, d2, d4)/a`` (from the linear fit, or the
        refinement's). Default: zeros.
    """

    formulation: str
    estimates: dict[str, float]
    standard_errors: dict[str, float]
    ratios: dict[str, float]
    ratio_standard_errors: dict[str, float]
    scale_source: tuple[str, str]
    fixed: dict[str, float]
    fit: LinearFit
    damping_range: tuple[tuple[float, float], tuple[float, float]]
    damping_minimum: Array
    damping_positive: tuple[bool, bool]
    damping_correlation: tuple[Array, Array]
    inertia_share: Array
    gravity_share: Array
    coupling: Coupling | None
    refinement: Refinement | None
    params: CiliumParams | None
    validation: Validation | None
    problems: tuple[str, ...]
    notes: tuple[str, ...]
    data: IdentificationData = field(repr=False)
    ratio_covariance: tuple[Array, Array] = field(
        repr=False, default=(np.zeros((4, 4)), np.zeros((4, 4)))
    )

    def damping(self, segment: int, q: ArrayLike) -> tuple[Array, Array]:
        """``d_i(q)/a_i`` and its standard error at curvatures ``q``.

        ``d_i(q) = d0_i + d2_i q^2 + d4_i q^4`` (eq. 2) over the area factor, from
        :attr:`ratios`; the standard error from :attr:`ratio_covariance`.

        Parameters
        ----------
        segment : {0, 1}
            0 for the base segment.
        q : array_like [1/m]
            Curvatures.

        Returns
        -------
        value : ndarray [Pa m s]
            ``d_i(q)/a_i``, the shape of ``q``.
        standard_error : ndarray [Pa m s]
            Its standard error (delta method on the ratios' covariance), NaN when the
            covariance is not a 4x4 matrix.

        Raises
        ------
        ValueError
            If ``segment`` is not 0 or 1.
        """
        if segment not in (0, 1):
            raise ValueError(f"segment must be 0 or 1, got {segment!r}")
        x = np.asarray(q, dtype=float)
        names = [f"{_name(t, segment)}/a{segment + 1}" for t in _TERMS[1:]]
        c = np.array([self.ratios[n] for n in names])
        basis = np.stack([np.ones_like(x), x**2, x**4], axis=-1)
        value = basis @ c
        cov = self.ratio_covariance[segment]
        if cov.shape != (4, 4):
            return value, np.full_like(value, np.nan)
        var = np.einsum("...i,ij,...j->...", basis, cov[1:, 1:], basis)
        return value, np.sqrt(np.maximum(var, 0.0))

    def save_toml(self, path: str | Path) -> Path:
        """Writes the identified parameters as a TOML file ``CiliumParams.load`` reads.

        Parameters
        ----------
        path : str or Path
            The TOML file to write (:meth:`cilia.CiliumParams.save`).

        Returns
        -------
        Path
            The written file.

        Raises
        ------
        ValueError
            If the identified model is not physical (see ``problems``).
        """
        if self.params is None:
            raise ValueError(
                "the identified parameters are not a valid cilium: " + "; ".join(self.problems)
            )
        return self.params.save(path)

    def summary(self) -> str:
        """A plain-text summary: estimates, ratios, fit quality, validation and notes.

        Returns
        -------
        str
            One line per parameter and ratio with its standard error (fixed ones marked), the
            condition number, then the notes and the problems.
        """
        lines = [f"identification ({self.formulation} formulation; {self.data.method})"]
        for name in PARAMETER_NAMES:
            lines.append(
                f"  {name:6s} = {self.estimates[name]: .6g}  ± {self.standard_errors[name]:.3g}"
                + ("  (fixed)" if name in self.fixed else "")
            )
        for name in RATIO_NAMES:
            lines.append(
                f"  {name:9s} = {self.ratios[name]: .6g}  ± {self.ratio_standard_errors[name]:.3g}"
            )
        lines.append(f"  condition number {self.fit.condition_number:.3g}")
        lines += [f"  - {n}" for n in self.notes]
        lines += [f"  ! {p}" for p in self.problems]
        return "\n".join(lines)
