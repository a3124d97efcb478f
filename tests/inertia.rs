//! The one-pass inertial terms (`cilia::inertia`) against the Christoffel-symbol route of
//! `cilia::dynamics` (mass matrix, its gradient, `C` from the symbols): two algorithms for the
//! same `M`, `C q̇` and `G`, compared over random configurations and rates, through `q = 0`,
//! with and without gravity; and `C q̇` against finite differences of the kinetic energy.

mod common;

use cilia::dynamics::{coriolis_from, mass_matrix};
use cilia::inertia::inertial_terms;
use cilia::CiliumParams;
use common::{configurations, Rng};
use nalgebra::Vector2;

fn rates(l: &[f64; 2], rng: &mut Rng) -> Vector2<f64> {
    Vector2::new(rng.range(-50.0, 50.0) / l[0], rng.range(-50.0, 50.0) / l[1])
}

#[test]
fn mass_matrix_coriolis_force_and_gravity_match_the_christoffel_route() {
    let mut p = CiliumParams::nominal();
    let mut rng = Rng::new(7);
    for gravity in [[0.0, 0.0], [3.0, -9.81]] {
        p.gravity = gravity;
        for q in configurations(&p.length, 400, 21) {
            let qd = rates(&p.length, &mut rng);
            let t = inertial_terms(&p, &q, &qd);
            let mass = mass_matrix(&p, &q);
            let cq = coriolis_from(&mass, &qd) * qd;
            let m_scale = mass.m.norm();
            assert!((t.m - mass.m).norm() <= 1e-14 * m_scale, "M at {q:?}");
            assert_eq!(t.m[(0, 1)], t.m[(1, 0)]);
            // C q̇ is quadratic in q̇: compare on the scale of its terms, |∂M| |q̇|².
            let c_scale = (mass.gradient[0].norm() + mass.gradient[1].norm()) * qd.norm_squared();
            assert!(
                (t.coriolis_force - cq).norm() <= 1e-13 * c_scale,
                "C q̇ at {q:?}, {qd:?}: {} vs {}",
                t.coriolis_force,
                cq
            );
            let g_scale = p.mass[1].abs() * 10.0 * (p.length[0] + p.length[1]).powi(2);
            assert!(
                (t.gravity - mass.gravity).norm() <= 1e-13 * g_scale,
                "G at {q:?}"
            );
        }
    }
}

/// Lagrange: `C q̇ = Ṁ q̇ − ∂T/∂q` with `T = ½ q̇ᵀ M q̇` and `Ṁ = Σ ∂M/∂q_k q̇_k`, both by
/// central differences of `M` alone (no gradient from the crate).
#[test]
fn coriolis_force_matches_finite_differences_of_the_kinetic_energy() {
    let p = CiliumParams::nominal();
    let mut rng = Rng::new(3);
    for q in configurations(&p.length, 60, 5) {
        let qd = rates(&p.length, &mut rng);
        let m = |x: &Vector2<f64>| inertial_terms(&p, x, &Vector2::zeros()).m;
        let h = 1e-4 / p.length[1];
        let mut mdot_qd = Vector2::zeros();
        let mut grad_t = Vector2::zeros();
        for k in 0..2 {
            let mut e = Vector2::zeros();
            e[k] = h;
            let dm = (m(&(q + e)) - m(&(q - e))) / (2.0 * h);
            mdot_qd += dm * qd * qd[k];
            grad_t[k] = 0.5 * qd.dot(&(dm * qd));
        }
        let fd = mdot_qd - grad_t;
        let t = inertial_terms(&p, &q, &qd).coriolis_force;
        let scale = m(&q).norm() * qd.norm_squared() * p.length[1];
        assert!((t - fd).norm() <= 1e-7 * scale, "C q̇ at {q:?}: {t} vs {fd}");
    }
}
