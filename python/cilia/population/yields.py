"""The yield study: what fraction of the cilia made meet the spec, with how much confidence,
and which parameter's spread costs the most of it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cilia.population.spec import PARAMETERS

Z95 = 1.959963984540054
"""The two-sided 95% normal quantile."""


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval for a binomial proportion (95% by default).

    Unlike the normal approximation it stays inside [0, 1] and is sensible at 0 and ``trials``
    successes, where its bounds are exactly 0 and 1.

    Parameters
    ----------
    successes : int
        Successes, ``0 <= successes <= trials``.
    trials : int
        Trials.
    z : float, optional [-]
        Two-sided normal quantile of the confidence level. Default 1.96 (95%).

    Returns
    -------
    tuple of (float, float) [-]
        Lower and upper bounds of the proportion; ``(nan, nan)`` for ``trials <= 0``.
    """
    if trials <= 0:
        return (math.nan, math.nan)
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    # At 0 and n successes the bounds are exactly 0 and 1 (rounding would miss them).
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return (lo, hi)


@dataclass(frozen=True)
class YieldPoint:
    """The yield of one law at one spread, frequency and loop size.

    Made by :func:`yield_curves`; the fields are the constructor's arguments.

    Parameters
    ----------
    law : str
        The law (from :data:`~cilia.population.LAWS`).
    frequency : float [Hz]
        Beat frequency.
    loop_size : float [-]
        Desired loop area relative to the design loop.
    spread : float [-]
        Relative spread of the parameters.
    plants : int
        Plants run.
    meeting : int
        Plants that meet the spec.
    failed : int
        Runs that ended in an error (``ok`` false).
    median_area_fraction : float [-]
        Median swept area over the design loop's (NaN when no run gave one).
    """

    law: str
    frequency: float
    loop_size: float
    spread: float
    plants: int
    meeting: int
    failed: int
    median_area_fraction: float

    @property
    def fraction(self) -> float:
        """Fraction of the plants that meet the spec.

        ``meeting / plants`` (a float, NaN without plants).
        """
        return self.meeting / self.plants if self.plants else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        """95% Wilson interval of :attr:`fraction`.

        ``(low, high)``, floats in [0, 1] (:func:`wilson_interval`).
        """
        return wilson_interval(self.meeting, self.plants)


def yield_curves(rows: dict[str, Any]) -> list[YieldPoint]:
    """One :class:`YieldPoint` per (law, frequency, loop size, spread) in ``rows``.

    Parameters
    ----------
    rows : dict of str to array_like
        The columns of :func:`cilia.population.load_results` (or
        :func:`~cilia.population.run_serial`).

    Returns
    -------
    list of YieldPoint
        Sorted by law, frequency, loop size and spread.
    """
    law = np.asarray(rows["law"]).astype(str)
    keys = sorted(
        set(zip(law, rows["frequency"], rows["loop_size"], rows["spread"], strict=True)),
        key=lambda k: (k[0], k[1], k[2], k[3]),
    )
    out = []
    for lw, f, a, s in keys:
        sel = (law == lw) & (rows["frequency"] == f) & (rows["loop_size"] == a)
        sel &= rows["spread"] == s
        fraction = np.asarray(rows["area_fraction"])[sel]
        out.append(
            YieldPoint(
                law=str(lw),
                frequency=float(f),
                loop_size=float(a),
                spread=float(s),
                plants=int(sel.sum()),
                meeting=int(np.asarray(rows["meets_spec"])[sel].sum()),
                failed=int((~np.asarray(rows["ok"], dtype=bool))[sel].sum()),
                median_area_fraction=float(np.nanmedian(fraction))
                if np.isfinite(fraction).any()
                else math.nan,
            )
        )
    return out


@dataclass(frozen=True)
class Sensitivity:
    """How one parameter of one segment moves one law's yield at one spread: the yield of the
    plants whose factor is above the median minus that of those below. Signed, since most
    effects have a direction (a stiffer plant needs more pressure than the valves give, a
    softer one less): a distance-from-nominal split would let them cancel."""

    law: str
    parameter: str
    segment: int
    spread: float
    yield_low: float
    yield_high: float

    @property
    def effect(self) -> float:
        """Yield of the upper half minus the lower half (fraction of plants)."""
        return self.yield_high - self.yield_low


def sensitivities(rows: dict[str, Any], spread: float | None = None) -> list[Sensitivity]:
    """How each spread parameter of each segment moves each law's yield at one spread.

    For each law and each parameter and segment the sweep spread, the yield of the plants
    whose factor is above the median minus that of those below (signed: most effects have a
    direction). Parameters the sweep did not spread are left out.

    Parameters
    ----------
    rows : dict of str to array_like
        The columns of :func:`cilia.population.load_results`.
    spread : float or None, optional [-]
        The relative spread to look at. Default None: the largest in ``rows``.

    Returns
    -------
    list of Sensitivity
        ``cilia.population.yields.Sensitivity`` records (law, parameter, segment, spread,
        ``yield_low``, ``yield_high`` and ``effect``), ordered by law, then by ``|effect|``,
        largest first.
    """
    spreads = np.asarray(rows["spread"])
    s = float(spreads.max()) if spread is None else float(spread)
    law = np.asarray(rows["law"]).astype(str)
    meets = np.asarray(rows["meets_spec"], dtype=bool)
    out = []
    for lw in sorted(set(law)):
        sel = (law == lw) & (spreads == s)
        m = meets[sel]
        group = []
        for p in PARAMETERS:
            for i in (1, 2):
                f = np.asarray(rows[f"{p}_{i}"])[sel]
                if np.all(f == f[0]):
                    continue
                high = f > np.median(f)
                if high.all() or not high.any():
                    continue
                group.append(
                    Sensitivity(lw, p, i, s, float(m[~high].mean()), float(m[high].mean()))
                )
        out.extend(sorted(group, key=lambda x: -abs(x.effect)))
    return out
