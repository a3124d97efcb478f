//! Dynamics identities (DESIGN.md §4): M symmetric positive definite, M from the kinetic
//! energy of independently computed body velocities, Ṁ − 2C skew-symmetric, energy balance,
//! and RK4's convergence order.

mod common;

use cilia::dynamics::{
    coriolis, damping_matrix, forward_dynamics, kinetic_energy, mass_matrix, potential_energy,
};
use cilia::integrate::{rk4_step, State};
use cilia::{CiliumParams, DampingModel};
use common::{configurations, fd_matrix, point_by_integration, rel, simpson2, tangent_angle};
use nalgebra::{Matrix2, Vector2};

fn params() -> CiliumParams {
    CiliumParams::nominal()
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let p = params();
    for q in configurations(&p.length, 50, 10) {
        let m = mass_matrix(&p, &q).m;
        assert_eq!(m, m.transpose());
        assert!(
            m[(0, 0)] > 0.0 && m.determinant() > 0.0,
            "M not PD at {q:?}"
        );
    }
}

/// Kinetic energy of the lumped bodies with centre-of-mass velocities from finite differences
/// of arc-averaged backbone points (the backbone itself by integrating the tangent angle).
fn kinetic_energy_independent(p: &CiliumParams, q: &Vector2<f64>, qd: &Vector2<f64>) -> f64 {
    let l = p.length;
    let com = |q: &Vector2<f64>, i: usize| {
        let (a, b) = if i == 0 {
            (0.0, l[0])
        } else {
            (l[0], l[0] + l[1])
        };
        simpson2(|s| point_by_integration(&l, q, s), a, b, 60) / l[i]
    };
    let h = 1e-3 / qd.norm();
    let mut t = 0.0;
    for i in 0..2 {
        let v = (com(&(q + qd * h), i) - com(&(q - qd * h), i)) / (2.0 * h);
        let mid = if i == 0 {
            0.5 * l[0]
        } else {
            l[0] + 0.5 * l[1]
        };
        let w = (tangent_angle(&l, &(q + qd * h), mid) - tangent_angle(&l, &(q - qd * h), mid))
            / (2.0 * h);
        t += 0.5 * p.inertial_mass(i) * v.norm_squared() + 0.5 * p.inertia[i] * w * w;
    }
    t
}

#[test]
fn mass_matrix_reproduces_the_kinetic_energy_of_the_bodies() {
    let p = params();
    for q in configurations(&p.length, 6, 11) {
        // Polarization of T = ½ q̇ᵀ M q̇: M_jk = (T(e_j + e_k) − T(e_j − e_k)) / 2, M_jj = T(2 e_j) / 2.
        let e = [Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0)];
        let mut m_indep = Matrix2::zeros();
        for j in 0..2 {
            for k in 0..2 {
                let plus = kinetic_energy_independent(&p, &q, &(e[j] + e[k]));
                let minus = if j == k {
                    0.0
                } else {
                    kinetic_energy_independent(&p, &q, &(e[j] - e[k]))
                };
                m_indep[(j, k)] = if j == k {
                    plus / 2.0
                } else {
                    (plus - minus) / 2.0
                };
            }
        }
        let m = mass_matrix(&p, &q).m;
        assert!(
            rel(&m, &m_indep, 0.0) < 1e-7,
            "M at {q:?}: {m} vs {m_indep}: {}",
            rel(&m, &m_indep, 0.0)
        );
        let qd = Vector2::new(3.0, -2.0);
        let t = kinetic_energy(&p, &q, &qd);
        assert!((t - kinetic_energy_independent(&p, &q, &qd)).abs() < 1e-7 * t);
    }
}

#[test]
fn mass_matrix_gradient_matches_finite_differences() {
    let p = params();
    for q in configurations(&p.length, 20, 12) {
        let mm = mass_matrix(&p, &q);
        // The gradient vanishes at q = 0 (M is even in q): compare on the scale |M|·L.
        let floor = mm.m.norm() * p.length[1];
        for k in 0..2 {
            let fd = fd_matrix(|x| mass_matrix(&p, x).m, &q, k, 1e-2);
            assert!(rel(&mm.gradient[k], &fd, floor) < 1e-8, "dM/dq{k} at {q:?}");
        }
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let p = params();
    for (n, q) in configurations(&p.length, 30, 13).into_iter().enumerate() {
        let qd = Vector2::new(
            500.0 * (n as f64 + 1.0).cos(),
            300.0 * (n as f64).sin() + 50.0,
        );
        let h = 1e-6;
        let mdot =
            (mass_matrix(&p, &(q + qd * h)).m - mass_matrix(&p, &(q - qd * h)).m) / (2.0 * h);
        let n_mat = mdot - coriolis(&p, &q, &qd) * 2.0;
        let sym = n_mat + n_mat.transpose();
        let scale = mass_matrix(&p, &q).m.norm() * p.length[1] * qd.norm();
        assert!(sym.norm() < 1e-8 * scale, "Ṁ − 2C not skew at {q:?}: {sym}");
    }
}

fn energy(p: &CiliumParams, x: &State) -> f64 {
    kinetic_energy(p, &x.q, &x.qd) + potential_energy(p, &x.q)
}

fn undamped() -> CiliumParams {
    let mut p = params();
    p.damping = [[0.0; 3]; 2];
    p
}

#[test]
fn undamped_unforced_rk4_conserves_energy_at_fourth_order() {
    let p = undamped();
    let x0 = State {
        q: Vector2::new(1.2 / p.length[0], -0.8 / p.length[1]),
        qd: Vector2::zeros(),
    };
    let t_end = 0.02;
    let run = |dt: f64| {
        let n = (t_end / dt).round() as usize;
        let mut x = x0;
        for _ in 0..n {
            x = rk4_step(&p, &x, &Vector2::zeros(), dt).unwrap();
        }
        x
    };
    let reference = run(5e-7);
    let e0 = energy(&p, &x0);
    let dts = [1.6e-5, 8e-6, 4e-6];
    let states: Vec<State> = dts.iter().map(|&dt| run(dt)).collect();
    let state_err: Vec<f64> = states.iter().map(|x| (x.q - reference.q).norm()).collect();
    let energy_err: Vec<f64> = states.iter().map(|x| (energy(&p, x) - e0).abs()).collect();
    for k in 0..2 {
        let order = (state_err[k] / state_err[k + 1]).log2();
        assert!(
            (3.7..4.3).contains(&order),
            "state convergence order {order} ({state_err:?})"
        );
    }
    // The energy error converges at least as fast (near-linear oscillations give ~5); at the
    // finest step it reaches rounding, so the order is read off the coarser pair.
    let e_order = (energy_err[0] / energy_err[1]).log2();
    assert!(
        e_order > 3.7,
        "energy convergence order {e_order} ({energy_err:?})"
    );
    assert!(
        energy_err.iter().all(|&e| e < 1e-9 * e0),
        "{energy_err:?} vs E = {e0}"
    );
}

#[test]
fn with_damping_energy_decays_at_the_dissipated_power() {
    for model in [DampingModel::Diagonal, DampingModel::FullDrag] {
        let mut p = params();
        p.damping_model = model;
        p.gravity = [0.0, -9.81];
        let pressure = Vector2::new(30e3, 50e3);
        let mut x = State {
            q: Vector2::new(0.9 / p.length[0], 0.4 / p.length[1]),
            qd: Vector2::new(-300.0, 200.0),
        };
        let dt = 5e-8;
        for _ in 0..800 {
            x = rk4_step(&p, &x, &pressure, dt).unwrap();
        }
        // rk4_step refuses a negative step; the generic stepper integrates backwards.
        let xm = cilia::integrate::rk4(&x, 0.0, -dt, |_, s| {
            cilia::integrate::state_derivative(&p, s, &pressure)
        })
        .unwrap();
        let xp = rk4_step(&p, &x, &pressure, dt).unwrap();
        let de_dt = (energy(&p, &xp) - energy(&p, &xm)) / (2.0 * dt);
        let dissipated = x.qd.dot(&(damping_matrix(&p, &x.q) * x.qd));
        let supplied = x.qd[0] * p.area[0] * pressure[0] + x.qd[1] * p.area[1] * pressure[1];
        let want = supplied - dissipated;
        assert!(
            (de_dt - want).abs() < 1e-6 * dissipated.abs(),
            "{model:?}: dE/dt {de_dt} vs {want}"
        );
    }
}

#[test]
fn forward_dynamics_rejects_non_finite_input_without_panicking() {
    let p = params();
    let ok = Vector2::new(1.0, 1.0);
    let bad = Vector2::new(f64::NAN, 0.0);
    assert!(forward_dynamics(&p, &bad, &ok, &ok).is_err());
    assert!(forward_dynamics(&p, &ok, &Vector2::new(0.0, f64::INFINITY), &ok).is_err());
    assert!(forward_dynamics(&p, &ok, &ok, &bad).is_err());
    let mut broken = p;
    broken.mass = [0.0, 0.0];
    broken.added_mass = [0.0, 0.0];
    broken.inertia = [0.0, 0.0];
    assert!(forward_dynamics(&broken, &ok, &ok, &ok).is_err());
}

#[test]
fn gravity_is_buoyancy_corrected_and_conservative() {
    let mut p = params();
    p.gravity = [0.0, -9.81];
    // Generalized gravity force is the gradient of the gravity potential.
    for q in configurations(&p.length, 10, 14) {
        let g = mass_matrix(&p, &q).gravity;
        let h = 1e-2;
        for k in 0..2 {
            let mut e = Vector2::zeros();
            e[k] = h;
            let v = |x: &Vector2<f64>| {
                potential_energy(&p, x)
                    - 0.5 * (p.stiffness[0] * x[0] * x[0] + p.stiffness[1] * x[1] * x[1])
            };
            let fd = (v(&(q + e)) - v(&(q - e))) / (2.0 * h);
            let scale = p.buoyant_mass(0).abs() * 9.81 * p.length[0] * p.length[0];
            assert!((g[k] - fd).abs() < 1e-8 * scale, "G at {q:?}");
        }
    }
    // PDMS (1030) is lighter than glycerol (1261): the buoyant cilium is pushed up, so bending
    // under "gravity" along −y raises potential energy less than it would in air.
    assert!(p.buoyant_mass(0) < 0.0);
}

#[test]
fn rk4_step_returns_typed_errors_instead_of_garbage() {
    use cilia::integrate::StepError;
    let p = params();
    let x = State::at_rest(Vector2::new(100.0, 50.0));
    let zero = Vector2::zeros();
    for dt in [0.0, -5e-5, f64::NAN, f64::INFINITY] {
        assert_eq!(
            rk4_step(&p, &x, &zero, dt),
            Err(StepError::InvalidStep),
            "dt = {dt}"
        );
    }
    // dt = 1e3 s: the step explodes (it returned NaN before).
    assert!(matches!(
        rk4_step(&p, &x, &zero, 1e3),
        Err(StepError::NonFinite | StepError::Exploded)
    ));
    // A step beyond the stability limit is refused within a few steps, never a wild state.
    let mut state = x;
    let outcome = (0..200).try_for_each(|_| {
        state = rk4_step(&p, &state, &zero, 2e-4)?;
        Ok::<(), StepError>(())
    });
    assert!(outcome.is_err(), "unstable step ran on: {state:?}");
    // Overflowing inputs are named as such, not as a singular mass matrix.
    let huge = State::at_rest(Vector2::new(1e300, 1e300));
    assert_eq!(
        rk4_step(&p, &huge, &zero, 5e-5),
        Err(StepError::Model(cilia::dynamics::ModelError::Overflow))
    );
}

/// `integrate::rk4` (its four stages in a loop, one call site for `f`) against the textbook
/// formula written out with four calls: the same bits over a 2000-step closed-form-forced run,
/// and `f` called at `t, t + h/2, t + h/2, t + h` in that order.
#[test]
fn rk4_is_the_textbook_formula_bit_for_bit() {
    use cilia::integrate::{rk4, state_derivative, Axpy};
    let p = CiliumParams::nominal();
    let pressure = |t: f64| Vector2::new(50e3 + 20e3 * (40.0 * t).sin(), 60e3 * (25.0 * t).cos());
    let f = |t: f64, x: &State| state_derivative(&p, x, &pressure(t));
    let dt = 5e-5;
    let mut x = State {
        q: Vector2::new(300.0, -160.0),
        qd: Vector2::new(-120.0, 45.0),
    };
    let mut textbook = x;
    for k in 0..2000 {
        let t = k as f64 * dt;
        let mut times = Vec::new();
        x = rk4(&x, t, dt, |ts, s: &State| {
            times.push(ts);
            f(ts, s)
        })
        .unwrap();
        assert_eq!(times, [t, t + 0.5 * dt, t + 0.5 * dt, t + dt]);
        let y = textbook;
        let k1 = f(t, &y).unwrap();
        let k2 = f(t + 0.5 * dt, &y.axpy(&k1, 0.5 * dt)).unwrap();
        let k3 = f(t + 0.5 * dt, &y.axpy(&k2, 0.5 * dt)).unwrap();
        let k4 = f(t + dt, &y.axpy(&k3, dt)).unwrap();
        let w = dt / 6.0;
        textbook = y
            .axpy(&k1, w)
            .axpy(&k2, 2.0 * w)
            .axpy(&k3, 2.0 * w)
            .axpy(&k4, w);
        assert_eq!(x, textbook, "step {k}");
    }
    // An error at any stage is returned as it is.
    let mut calls = 0;
    let failed: Result<State, u32> = rk4(&x, 0.0, dt, |_, s: &State| {
        calls += 1;
        if calls == 3 {
            Err(7)
        } else {
            Ok(*s)
        }
    });
    assert_eq!((failed, calls), (Err(7), 3));
}
