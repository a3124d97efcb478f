"""The Rust model through the bindings against the independent pure-NumPy reference
(tangent-angle quadrature, complex-step Jacobians, M from kinetic energy, C from finite
differences of M): 1e-8 relative at random configurations including near q = 0."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
import numpy_reference as ref
from conftest import configurations, to_reference

RTOL = 1e-8


def close(got, want, scale=None, rtol=RTOL):
    """Relative agreement on the scale of the quantity (entries that vanish by symmetry are
    compared on the norm of the whole array)."""
    got, want = np.asarray(got), np.asarray(want)
    s = np.max(np.abs(want)) if scale is None else scale
    err = np.max(np.abs(got - want)) / s
    assert err < rtol, f"relative error {err:.3e}"


@pytest.fixture(scope="module")
def setup(params):
    return cilia.Cilium(params), to_reference(params), configurations(params.length, 25, 7)


def test_tip_and_points(setup):
    c, r, qs = setup
    close(c.tip(qs), ref.tip(r, qs))
    s = np.array([0.0, 1e-3, 3e-3, 4.5e-3, 8e-3])
    close(c.point(qs, s), ref.point(r, qs, s))
    close(c.centers_of_mass(qs), ref.centres_of_mass(r, qs))


def test_jacobians(setup):
    c, r, qs = setup
    close(c.jacobian(qs), ref.tip_jacobian(r, qs))
    close(c.point_jacobian(qs, 2e-3), ref.point_jacobian(r, qs, 2e-3))
    qd = np.random.default_rng(1).normal(size=qs.shape) * 300.0
    for q, v in zip(qs, qd, strict=True):
        close(c.jacobian_derivative(q, v), ref.tip_jacobian_derivative(r, q, v), rtol=1e-7)


def test_mass_and_coriolis(setup):
    c, r, qs = setup
    rng = np.random.default_rng(2)
    for q in qs:
        m = c.mass_matrix(q)
        close(m, ref.mass_matrix(r, q))
        qd = rng.normal(size=2) * 400.0
        # C vanishes linearly at q = 0 (M is even in q): compare on the scale |M| |q̇| / L.
        scale = np.max(np.abs(m)) * np.linalg.norm(qd) * 2.0 / sum(r.length)
        close(c.coriolis(q, qd), ref.coriolis(r, q, qd), scale=scale)


def test_damping_and_drag(setup, params):
    c, r, qs = setup
    for q in qs[:12]:
        close(c.damping_matrix(q), ref.damping_matrix(r, q))
        close(c.drag_matrix(q), ref.full_drag_matrix(r, q))
    full = cilia.Cilium(params.replace(damping_model="full_drag"))
    rf = to_reference(full.params)
    close(full.damping_matrix(qs[7]), ref.damping_matrix(rf, qs[7]))


def test_dynamics_and_energy(setup, params):
    c, r, qs = setup
    rng = np.random.default_rng(3)
    grav = cilia.Cilium(params.replace(gravity=(0.0, -9.81)))
    rg = to_reference(grav.params)
    for q in qs[:15]:
        qd = rng.normal(size=2) * 200.0
        p = rng.uniform(0.0, 1.2e5, size=2)
        qdd = c.forward_dynamics(q, qd, p)
        close(qdd, ref.forward_dynamics(r, q, qd, p), rtol=1e-7)
        close(c.inverse_dynamics(q, qd, qdd), r.area * p, rtol=1e-8)
        close(grav.forward_dynamics(q, qd, p), ref.forward_dynamics(rg, q, qd, p), rtol=1e-7)
        close(c.kinetic_energy(q, qd), ref.kinetic_energy(r, q, qd))
        close(grav.potential_energy(q), ref.potential_energy(rg, q))
    close(grav.gravity_force(qs[6]), ref.gravity_force(rg, qs[6]))


def test_batch_and_single_shapes(setup):
    c, _, qs = setup
    assert c.tip(qs[0]).shape == (2,)
    assert c.tip(qs).shape == (len(qs), 2)
    assert c.mass_matrix(qs[0]).shape == (2, 2)
    assert c.mass_matrix(qs).shape == (len(qs), 2, 2)
    assert c.point(qs[0], 1e-3).shape == (2,)
    assert c.point(qs, [1e-3, 2e-3]).shape == (len(qs), 2, 2)
    np.testing.assert_array_equal(c.tip(qs)[3], c.tip(qs[3]))
