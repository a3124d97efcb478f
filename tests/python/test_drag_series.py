"""The drag matrix's small-curvature series derived symbolically (sympy), against the core.

This is also the derivation of the series hard-coded in the Rust test `tests/drag.rs`: expand
the PCC positions in q, differentiate, and integrate the polynomial products over each
segment. A second-order series leaves a fourth-order residual.
"""

from __future__ import annotations

import numpy as np
import pytest

import cilia

sp = pytest.importorskip("sympy")


def drag_series():
    q1, q2, l1, l2, s, sig, e = sp.symbols("q1 q2 L1 L2 s sigma e", real=True)

    def arc(q, t):
        # Position along an arc of curvature q at arclength t, as a series in q.
        return sp.Matrix(
            [
                sp.series((1 - sp.cos(q * t)) / q, q, 0, 5).removeO(),
                sp.series(sp.sin(q * t) / q, q, 0, 5).removeO(),
            ]
        )

    th = q1 * l1
    rot = sp.Matrix([[sp.cos(th), sp.sin(th)], [-sp.sin(th), sp.cos(th)]])
    p1 = arc(q1, s)
    p2 = arc(q1, l1) + rot * arc(q2, sig)

    def second_order(expr):
        expr = sp.expand(expr.subs({q1: e * q1, q2: e * q2}))
        return sp.expand(sp.series(expr, e, 0, 3).removeO().subs(e, 1))

    j1 = sp.Matrix.hstack(p1.diff(q1), sp.zeros(2, 1))
    j2 = sp.Matrix.hstack(p2.diff(q1), p2.diff(q2))
    d = sp.zeros(2, 2)
    for i in range(2):
        for k in range(2):
            a = second_order((j1[:, i].T * j1[:, k])[0])
            b = second_order((j2[:, i].T * j2[:, k])[0])
            d[i, k] = sp.expand(sp.integrate(a, (s, 0, l1)) + sp.integrate(b, (sig, 0, l2)))
    return sp.lambdify((q1, q2, l1, l2), d, "numpy")


def test_drag_matrix_follows_its_symbolic_series(params):
    series = drag_series()
    c = cilia.Cilium(params)
    l1, l2 = params.length
    for direction in ([1.0, 0.0], [0.0, 1.0], [0.6, -0.8], [0.3, 0.9]):
        q = np.array(direction) / np.array([l1, l2]) * 0.1
        errs = []
        for scale in (1.0, 0.5):
            want = np.array(series(*(q * scale), l1, l2), dtype=float) * params.drag_coefficient
            got = c.drag_matrix(q * scale)
            errs.append(np.max(np.abs(got - want)) / np.max(np.abs(want)))
        assert errs[0] < 1e-5
        assert np.log2(errs[0] / errs[1]) == pytest.approx(4.0, abs=0.2)
