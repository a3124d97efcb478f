"""Checks of the NumPy reference model itself: geometry, identities and convergence orders.

These need no Rust bindings. They pin the reference to facts that do not depend on how it is
computed (exact values at q = 0, circle geometry, DESIGN.md §3–§6 identities), so that the
binding tests that compare Rust against it compare against something known to be right.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import numpy_reference as nr

P = nr.nominal()
L1, L2 = P.length
# Bending angles (rad) spanning both signs, the design loop and large bends.
ANGLES = [
    (0.0, 0.0),
    (1e-9, -2e-9),
    (0.3, 0.5),
    (1.35, 0.8),
    (0.25, 1.35),
    (3.0, -2.0),
    (-1.0, 2.5),
]


def curvature(theta) -> np.ndarray:
    return np.asarray(theta, dtype=float) / P.length


def rel(a, b) -> float:
    b = np.asarray(b)
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------------------- kinematics


def test_straight_pose_is_the_y_axis():
    s = np.array([0.0, 1e-3, L1, L1 + 2e-3, L1 + L2])
    np.testing.assert_allclose(nr.point(P, np.zeros(2), s), np.c_[0 * s, s], atol=1e-18)
    np.testing.assert_allclose(nr.tip(P, np.zeros(2)), [0.0, L1 + L2], atol=1e-18)
    np.testing.assert_allclose(nr.tangent_angle(P, np.array([2.0, 3.0]), s)[-1], 2 * L1 + 3 * L2)


def test_quarter_and_full_circles():
    # Base segment a quarter circle of radius R bending toward +x: it ends at (R, R) heading +x,
    # and the straight tip segment continues along +x.
    r = L1 / (math.pi / 2)
    np.testing.assert_allclose(nr.point(P, [1 / r, 0.0], L1), [r, r], rtol=1e-15)
    np.testing.assert_allclose(nr.tip(P, [1 / r, 0.0]), [r + L2, r], rtol=1e-15)
    # Tip segment a quarter circle bending toward −x from (0, L1).
    r2 = L2 / (math.pi / 2)
    np.testing.assert_allclose(nr.tip(P, [0.0, -1 / r2]), [-r2, L1 + r2], rtol=1e-15)
    # A full circle on the base segment returns to the origin with the tangent along +y.
    full = [2 * math.pi / L1, 0.0]
    np.testing.assert_allclose(nr.point(P, full, L1), [0.0, 0.0], atol=1e-17)
    np.testing.assert_allclose(nr.tip(P, full), [0.0, L2], atol=1e-17)


def test_mirror_symmetry():
    for theta in ANGLES:
        q = curvature(theta)
        np.testing.assert_allclose(nr.tip(P, -q) * [-1, 1], nr.tip(P, q), rtol=1e-15, atol=1e-19)


def test_tip_jacobian_at_rest_is_rank_one():
    expected = [[L1**2 / 2 + L1 * L2, L2**2 / 2], [0.0, 0.0]]
    np.testing.assert_allclose(nr.tip_jacobian(P, np.zeros(2)), expected, rtol=1e-15, atol=1e-22)


@pytest.mark.parametrize("theta", ANGLES)
def test_jacobian_matches_central_differences(theta):
    q = curvature(theta)
    h = 1e-4 / P.length
    fd = np.stack(
        [
            (nr.tip(P, q + h[k] * e) - nr.tip(P, q - h[k] * e)) / (2 * h[k])
            for k, e in enumerate(np.eye(2))
        ],
        axis=-1,
    )
    # Central differences are good to ~1e-8 (ε² truncation); complex step is exact.
    assert np.max(np.abs(nr.tip_jacobian(P, q) - fd)) < 1e-8 * (L1 + L2) ** 2
    assert (
        np.max(np.abs(nr.point_jacobian(P, q, 0.7 * L1) - nr.point_jacobian(P, q, [0.7 * L1])[0]))
        == 0.0
    )


def test_complex_step_kernel_equals_complex_arithmetic():
    # The kernel writes sin/cos of complex angles out in real arithmetic; numpy's complex sin
    # applied to the same rule must give the same derivative.
    rule = nr._com_rule(L1, L2)
    q, v = curvature((1.1, -0.4)), np.array([0.3, -2.0]) / P.length
    eta = 1e-20 / (L1 + L2)
    phi = (q + 1j * eta * v) @ rule.angle
    direct = np.stack([np.sin(phi) @ rule.wt, np.cos(phi) @ rule.wt], axis=-1)
    value, deriv = nr._cs_directional(rule, q, v, L1 + L2)
    np.testing.assert_allclose(value, direct.real, rtol=1e-15)
    np.testing.assert_allclose(deriv, direct.imag / eta, rtol=1e-14)


def test_determinant_near_rest_follows_design_formula():
    # DESIGN.md §3: det J ≈ −(L1 L2²/12)(L1² q1 + L2 (2 L1 + L2) q2) near the origin.
    for theta in [(1e-4, 0.0), (0.0, 1e-4), (3e-5, -2e-5)]:
        q = curvature(theta)
        exact = -(L1 * L2**2 / 12) * (L1**2 * q[0] + L2 * (2 * L1 + L2) * q[1])
        assert np.linalg.det(nr.tip_jacobian(P, q)) == pytest.approx(exact, rel=1e-3)


@pytest.mark.parametrize("theta", ANGLES[2:])
def test_jacobian_derivative_matches_second_differences(theta):
    q = curvature(theta)
    qd = np.array([2.0, -1.5]) / P.length
    # Five-point difference of the exact J along q̇ (a different stencil from the module's).
    e = 1e-3
    j = [nr.tip_jacobian(P, q + k * e * qd / 2.0) for k in (-2, -1, 1, 2)]
    fd = (j[0] - 8 * j[1] + 8 * j[2] - j[3]) / (12 * e / 2.0)
    assert rel(nr.tip_jacobian_derivative(P, q, qd), fd) < 1e-9


def test_centres_of_mass_match_arc_geometry():
    # DESIGN.md §4: in its own frame an arc's centre is L [(θ − sin θ)/θ², (1 − cos θ)/θ²].
    for t1, t2 in [(0.7, 1.2), (-2.0, 0.4)]:
        c = nr.centres_of_mass(P, curvature((t1, t2)))
        local1 = L1 * np.array([(t1 - math.sin(t1)) / t1**2, (1 - math.cos(t1)) / t1**2])
        np.testing.assert_allclose(c[0], local1, rtol=1e-14)
        frame = np.array([[math.cos(t1), math.sin(t1)], [-math.sin(t1), math.cos(t1)]])
        local2 = L2 * np.array([(t2 - math.sin(t2)) / t2**2, (1 - math.cos(t2)) / t2**2])
        base2 = nr.point(P, curvature((t1, t2)), L1)
        np.testing.assert_allclose(c[1], base2 + frame @ local2, rtol=1e-14)
    np.testing.assert_allclose(
        nr.centres_of_mass(P, np.zeros(2)), [[0, L1 / 2], [0, L1 + L2 / 2]], atol=1e-18
    )


# --------------------------------------------------------------------------------- dynamics


def test_mass_matrix_at_rest_by_hand():
    # At q = 0: ∂c1x/∂q1 = L1²/6; ∂c2x/∂q = [L1²/2 + L1 L2/2, L2²/6]; y does not move.
    m1, m2 = P.inertial_mass
    i1, i2 = P.inertia
    a, b = L1**2 / 2 + L1 * L2 / 2, L2**2 / 6
    expected = (
        m1 * np.array([[L1**4 / 36, 0], [0, 0]])
        + m2 * np.array([[a * a, a * b], [a * b, b * b]])
        + i1 * np.array([[L1**2 / 4, 0], [0, 0]])
        + i2 * np.array([[L1**2, L1 * L2 / 2], [L1 * L2 / 2, L2**2 / 4]])
    )
    np.testing.assert_allclose(nr.mass_matrix(P, np.zeros(2)), expected, rtol=1e-14)


@pytest.mark.parametrize("theta", ANGLES)
def test_mass_matrix_is_spd_and_even(theta):
    q = curvature(theta)
    m = nr.mass_matrix(P, q)
    assert m[0, 1] == m[1, 0]
    assert np.all(np.linalg.eigvalsh(m) > 0)
    np.testing.assert_allclose(nr.mass_matrix(P, -q), m, rtol=1e-13)
    qd = np.array([0.7, -1.9]) / P.length
    assert nr.kinetic_energy(P, q, qd) == pytest.approx(0.5 * qd @ m @ qd, rel=1e-14)


@pytest.mark.parametrize("theta", ANGLES[2:])
def test_mdot_minus_two_c_is_skew(theta):
    q = curvature(theta)
    qd = np.array([1.3, 2.1]) / P.length
    e = 1e-3
    mm = [nr.mass_matrix(P, q + k * e * qd) for k in (-2, -1, 1, 2)]
    mdot = (mm[0] - 8 * mm[1] + 8 * mm[2] - mm[3]) / (12 * e)
    n = nr.coriolis(P, q, qd)
    s = mdot - 2 * n
    assert np.max(np.abs(s + s.T)) < 1e-9 * np.max(np.abs(mdot))


@pytest.mark.parametrize("theta", ANGLES[2:])
def test_coriolis_matches_lagrangian(theta):
    # Euler–Lagrange: C q̇ = Ṁ q̇ − ∂T/∂q, with ∂T/∂q from five-point differences of the kinetic
    # energy (which is computed from the centre velocities, not from M).
    q = curvature(theta)
    qd = np.array([-0.8, 1.7]) / P.length
    e = 1e-3 / P.length

    def dtdq(k):
        t = [nr.kinetic_energy(P, q + j * e[k] * np.eye(2)[k], qd) for j in (-2, -1, 1, 2)]
        return (t[0] - 8 * t[1] + 8 * t[2] - t[3]) / (12 * e[k])

    mdot = np.einsum("kij,k->ij", nr.mass_matrix_gradient(P, q), qd)
    lhs = nr.coriolis(P, q, qd) @ qd
    assert rel(lhs, mdot @ qd - [dtdq(0), dtdq(1)]) < 1e-9
    # Christoffel symbols of the first kind are symmetric in the two velocity indices.
    g = nr.christoffel(P, q)
    np.testing.assert_allclose(g, np.swapaxes(g, 1, 2), rtol=0, atol=1e-12 * np.abs(g).max())


def test_forward_and_inverse_dynamics_agree():
    q, qd, pr = curvature((0.9, 0.4)), np.array([3.0, -2.0]) / P.length, np.array([50e3, 80e3])
    for params in (P, P.replace(damping_model="full_drag"), P.replace(gravity=[0.0, -9.81])):
        qdd = nr.forward_dynamics(params, q, qd, pr)
        assert rel(nr.inverse_dynamics(params, q, qd, qdd), params.area * pr) < 1e-12
    # Quasi-static equilibrium at rest: q = A P / K.
    q_eq = P.area * pr / P.stiffness
    assert np.max(np.abs(nr.forward_dynamics(P, q_eq, np.zeros(2), pr) * P.length)) < 1e-6


def test_gravity_force_is_gradient_of_potential():
    params = P.replace(gravity=[3.0, -9.81])
    q = curvature((1.1, -0.6))
    e = 1e-4 / P.length
    fd = [
        (nr.gravity_potential(params, q + e[k] * u) - nr.gravity_potential(params, q - e[k] * u))
        / (2 * e[k])
        for k, u in enumerate(np.eye(2))
    ]
    assert rel(nr.gravity_force(params, q), fd) < 1e-7
    # Body mass only, buoyancy-corrected (PDMS lighter than glycerol: it floats up).
    assert nr.gravity_potential(params, np.zeros(2)) == pytest.approx(
        -params.buoyant_mass @ (nr.centres_of_mass(params, np.zeros(2)) @ params.gravity)
    )
    assert np.all(nr.gravity_force(P, q) == 0.0)


def _energy_drift(params, x0, dt, duration):
    _, x = nr.simulate(params, x0, None, dt, duration)
    e = nr.total_energy(params, x[:, :2], x[:, 2:])
    return abs(e[-1] - e[0]) / e[0]


def test_undamped_energy_is_conserved_at_fourth_order():
    params = P.replace(damping=np.zeros((2, 3)), gravity=[0.0, -9.81])
    x0 = np.r_[curvature((1.2, -0.7)), np.array([5.0, 3.0]) / P.length]
    drifts = [_energy_drift(params, x0, dt, 4e-3) for dt in (2e-5, 1e-5)]
    assert drifts[1] < 1e-7
    assert 12 < drifts[0] / drifts[1] < 20


# ------------------------------------------------------------------------------------- drag


def test_full_drag_at_rest_unit_lengths():
    unit = P.replace(length=[1.0, 1.0], drag_coefficient=2.0)
    expected = 2.0 * np.array([[1 / 20 + 13 / 12, 5 / 24], [5 / 24, 1 / 20]])
    np.testing.assert_allclose(nr.full_drag_matrix(unit, np.zeros(2)), expected, rtol=1e-14)


@pytest.mark.parametrize("theta", ANGLES[2:])
def test_full_drag_is_even_and_spd(theta):
    q = curvature(theta)
    d = nr.full_drag_matrix(P, q)
    np.testing.assert_allclose(nr.full_drag_matrix(P, -q), d, rtol=1e-13)
    np.testing.assert_allclose(d, d.T, rtol=1e-15)
    assert np.all(np.linalg.eigvalsh(d) > 0)


def test_drag_coupling_and_diagonal_fit():
    d = nr.full_drag_matrix(P, np.zeros(2))
    # DESIGN.md §5: strong coupling at rest; the nominal d0 are the fitted diagonal of D_full.
    assert d[0, 1] / math.sqrt(d[0, 0] * d[1, 1]) == pytest.approx(0.91, abs=0.01)
    np.testing.assert_allclose(P.damping[:, 0], np.diag(d), rtol=1e-3)
    q = curvature((1.0, 0.5))
    np.testing.assert_allclose(
        nr.damping_matrix(P, q),
        np.diag(P.damping[:, 0] + P.damping[:, 1] * q**2 + P.damping[:, 2] * q**4),
    )


# ------------------------------------------------------------------------------- controller


def test_damped_pinv_switches_smoothly():
    total = 1.0
    thr = (0.02 * total**2 / 2) ** 2

    def lam2(mu):
        return nr.damped_pinv(np.diag([1.0, math.sqrt(mu)]), total)[1]

    assert lam2(thr * 1.0001) == 0.0
    assert lam2(0.0) == pytest.approx(thr)
    # C¹: value and slope vanish at the threshold.
    assert lam2(thr * (1 - 1e-4)) == pytest.approx(thr * 1e-8, rel=1e-6)
    pinv, l2, _ = nr.damped_pinv(np.array([[2.0, 1.0], [1.0, 3.0]]), total)
    assert l2 == 0.0
    np.testing.assert_allclose(pinv, np.linalg.inv([[2.0, 1.0], [1.0, 3.0]]), rtol=1e-14)


def test_design_loop_derivatives():
    path = nr.DesignLoop(P, 0.5)
    q, _, _ = path.curvature(np.linspace(0, 2, 101))
    assert np.all((q * P.length >= 0.25 - 1e-12) & (q * P.length <= 1.35 + 1e-12))
    t, h = 0.3, 1e-3
    x, xd, xdd = path.sample(t)
    s = [path.sample(t + k * h) for k in (-2, -1, 1, 2)]
    five = lambda i: (s[0][i] - 8 * s[1][i] + 8 * s[2][i] - s[3][i]) / (12 * h)  # noqa: E731
    assert rel(xd, five(0)) < 1e-9
    assert rel(xdd, five(1)) < 1e-9
    xx, xxd = path.position_velocity(t)
    np.testing.assert_allclose(xx, x, rtol=1e-15)
    np.testing.assert_allclose(xxd, xd, rtol=1e-13)


def test_clik_rates_regular_pose():
    path = nr.DesignLoop(P, 0.5)
    t = 0.37
    q = path.curvature(t)[0] * 0.97
    r = nr.clik_rates(P, path, t, q)
    assert r["damping"] == 0.0
    x, xd, xdd = path.sample(t)
    jac = nr.tip_jacobian(P, q)
    h = nr.tip(P, q)
    np.testing.assert_allclose(jac @ r["qd"], xd + 10.0 * (x - h), rtol=1e-12)
    # DESIGN.md §6 corrected: q̄'' = J⁻¹[x̄'' − κ²(x̄ − h)] − J⁻¹ J̇ q̄' where λ = 0.
    jdot = nr.tip_jacobian_derivative(P, q, r["qd"])
    expected = np.linalg.solve(jac, xdd - 100.0 * (x - h) - jdot @ r["qd"])
    assert rel(r["qdd"], expected) < 1e-9


@pytest.mark.parametrize("theta", [(0.0, 0.0), (0.3, -0.08), (0.05, -0.013)])
def test_clik_acceleration_near_singularities(theta):
    # Where λ > 0 the rate is checked against a five-point difference of q̄' along the flow.
    path = nr.DesignLoop(P, 0.5)
    t, q = 0.2, curvature(theta)
    r = nr.clik_rates(P, path, t, q)
    assert r["damping"] > 0.0
    h = 2e-4
    qd = [nr.clik_rates(P, path, t + k * h, q + k * h * r["qd"])["qd"] for k in (-2, -1, 1, 2)]
    fd = (qd[0] - 8 * qd[1] + 8 * qd[2] - qd[3]) / (12 * h)
    assert rel(r["qdd"], fd) < 1e-6


def test_computed_torque_realizes_the_commanded_acceleration():
    q, qd = curvature((1.0, 0.6)), np.array([1.0, -0.5]) / P.length
    qbar, qbar_dot, qbar_ddot = (
        curvature((1.02, 0.61)),
        np.array([1.2, -0.4]) / P.length,
        np.array([5.0, 3.0]) / P.length,
    )
    for params in (P, P.replace(damping_model="full_drag", gravity=[0.0, -9.81])):
        pr, unsat = nr.computed_torque(params, q, qd, qbar, qbar_dot, qbar_ddot)
        np.testing.assert_array_equal(pr, unsat)
        v = qbar_ddot + 100.0 * (qbar_dot - qd) + 100.0 * (qbar - q)
        assert rel(nr.forward_dynamics(params, q, qd, pr), v) < 1e-8
    # Bent beyond what 120 kPa holds on the base, and backwards on the tip: both saturate.
    q = curvature((2.5, -0.3))
    pr, unsat = nr.computed_torque(P, q, np.zeros(2), q, np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(unsat, P.stiffness * q / P.area, rtol=1e-12)
    np.testing.assert_array_equal(pr, [P.pressure_max[0], P.pressure_min[1]])


def test_closed_loop_error_dynamics():
    # Start at rest slightly inside the loop. Unsaturated and with the model equal to the plant,
    # the tip reference error decays as e^{−κt} (eq. (4)) and e = q̄ − q obeys
    # ë + κ_D ė + κ_P e = 0 from e(0) = 0, ė(0) = q̄'(0) (eq. (5), poles −1.01 and −98.99).
    path = nr.DesignLoop(P, 0.5)
    dt, duration = 1e-4, 0.03
    r = nr.closed_loop(P, path.curvature(0.0)[0] * 0.97, None, path=path, dt=dt, duration=duration)
    np.testing.assert_array_equal(r.pressure, r.unsaturated)
    tip_err = np.linalg.norm(r.tip_desired - nr.tip(P, r.qbar), axis=1)
    np.testing.assert_allclose(tip_err[-1] / tip_err[0], math.exp(-10 * duration), rtol=1e-6)
    r1, r2 = -50 + math.sqrt(2400), -50 - math.sqrt(2400)
    t = r.time[:, None]
    e = r.qbar_dot[0] * (np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)
    assert rel(r.qbar - r.q, e) < 2e-6
