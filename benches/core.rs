//! Per-step costs of the real-time core and whole closed-loop runs (criterion).
//! Targets (issue: controller update ≤ 150 ns, RK4 step ≤ 400 ns, 10-s closed loop ≤ 50 ms)
//! and the measured numbers are in `benches/README.md`.

use cilia::dynamics::{coriolis_from, forward_dynamics, mass_matrix};
use cilia::integrate::{rk4_step, State};
use cilia::kinematics::tip;
use cilia::rosenbrock::ros2_step;
use cilia::simulate::{simulate, ControlTiming, Integrator, SimulationConfig};
use cilia::{
    AdaptationConfig, CiliumParams, Controller, DampingModel, PressureLaw, TipLoop,
    TrackingController,
};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use std::hint::black_box;

fn per_step(c: &mut Criterion) {
    let p = CiliumParams::nominal();
    let mut full = p;
    full.damping_model = DampingModel::FullDrag;
    let q = Vector2::new(300.0, 160.0);
    let qd = Vector2::new(-120.0, 45.0);
    let pressure = Vector2::new(60e3, 70e3);
    c.bench_function("tip FK + Jacobian (+ dJ/dq)", |b| {
        b.iter(|| tip(black_box(&p.length), black_box(&q)))
    });
    c.bench_function("M + C", |b| {
        b.iter(|| {
            let m = mass_matrix(black_box(&p), black_box(&q));
            (m.m, coriolis_from(&m, black_box(&qd)))
        })
    });
    c.bench_function("forward dynamics (diagonal damping)", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(&p),
                black_box(&q),
                black_box(&qd),
                black_box(&pressure),
            )
        })
    });
    // Bends beyond 2 rad on both segments: the kernels' closed forms (two `sin_cos`) instead of
    // their series.
    let q_large = Vector2::new(800.0, 480.0);
    c.bench_function("forward dynamics (diagonal damping, bends > 2 rad)", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(&p),
                black_box(&q_large),
                black_box(&qd),
                black_box(&pressure),
            )
        })
    });
    c.bench_function("forward dynamics (full drag)", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(&full),
                black_box(&q),
                black_box(&qd),
                black_box(&pressure),
            )
        })
    });
    let x = State { q, qd };
    c.bench_function("RK4 step (diagonal damping)", |b| {
        b.iter(|| {
            rk4_step(
                black_box(&p),
                black_box(&x),
                black_box(&pressure),
                black_box(5e-5),
            )
        })
    });
    c.bench_function("RK4 step (full drag)", |b| {
        b.iter(|| {
            rk4_step(
                black_box(&full),
                black_box(&x),
                black_box(&pressure),
                black_box(5e-5),
            )
        })
    });
    for (name, params) in [("diagonal damping", &p), ("full drag", &full)] {
        c.bench_function(&format!("ROS2 step, 1 ms ({name})"), |b| {
            b.iter(|| {
                ros2_step(
                    black_box(params),
                    black_box(&x),
                    black_box(&pressure),
                    black_box(&pressure),
                    black_box(1e-3),
                )
            })
        });
    }
    let path = TipLoop::design(p.length, 0.5).unwrap();
    for (name, law, adaptation) in [
        ("computed torque", PressureLaw::paper(), None),
        ("feed-forward PID", PressureLaw::robust(&p), None),
        (
            "feed-forward PID, adaptive",
            PressureLaw::robust(&p),
            Some(AdaptationConfig::default()),
        ),
    ] {
        let controller = TrackingController {
            law,
            adaptation,
            ..TrackingController::paper(path, p)
        };
        let q0 = Vector2::new(450.0, 160.0);
        let mut memory = controller.start(0.0, &q0, &Vector2::zeros()).unwrap();
        let mut t = 0.0;
        c.bench_function(&format!("controller update ({name})"), |b| {
            b.iter(|| {
                t += 1e-4;
                controller.update(
                    &mut memory,
                    black_box(t),
                    black_box(&q0),
                    black_box(&Vector2::zeros()),
                )
            })
        });
    }
}

/// What a loop on a real cilium adds per update: the curvature-space reference on the loop's
/// branch (with tip learning), a tip to learn from at camera rate, and the state estimator.
fn real_loop(c: &mut Criterion) {
    use cilia::estimator::Estimator;
    use cilia::reach::design_loop;
    use cilia::reference::{ClikConfig, ReferenceMode};
    use cilia::tip_learning::TipLearning;
    use cilia::TipPath;
    let p = CiliumParams::nominal();
    let path = design_loop(&p, 0.5, 0.1).unwrap();
    let controller = TrackingController {
        law: PressureLaw::robust(&p),
        clik: ClikConfig {
            mode: ReferenceMode::Curvature,
            ..ClikConfig::default()
        },
        tip_learning: Some(TipLearning::default()),
        ..TrackingController::paper(path, p)
    };
    let q0 = path.curvature(0.0).unwrap().q;
    let mut memory = controller.start(0.0, &q0, &Vector2::zeros()).unwrap();
    let mut t = 0.0;
    c.bench_function(
        "controller update (robust, curvature reference, tip learning)",
        |b| {
            b.iter(|| {
                t += 1e-4;
                controller.update(
                    &mut memory,
                    black_box(t),
                    black_box(&q0),
                    black_box(&Vector2::zeros()),
                )
            })
        },
    );
    // One learning step itself (the controller skips it while saturated or converging).
    let learning = TipLearning::default();
    let mut correction = cilia::tip_learning::TipCorrection::default();
    let range = Vector2::new(640.0, 380.0);
    let mut tl = 0.0;
    c.bench_function("tip learning: one measured tip", |b| {
        b.iter(|| {
            tl += 1e-3;
            learning.learn(
                &mut correction,
                &path,
                &p.length,
                &range,
                black_box(tl),
                black_box(&Vector2::new(1e-3, 7e-3)),
            )
        })
    });
    let estimator = Estimator::new(p);
    // A command held on: the prediction settles at its static curvature (with no input it
    // would decay into subnormal numbers over the benchmark's millions of updates).
    let hold = Vector2::new(60e3, 70e3);
    let mut est = estimator.start(0.0, &q0, &hold).unwrap();
    // Times advance by 2^-10 s (~1 ms): exact in binary, so every interval is one prediction
    // step however far the benchmark runs.
    let h = 1.0 / 1024.0;
    let mut te = 0.0;
    c.bench_function("estimator update (prediction only)", |b| {
        b.iter(|| {
            te += h;
            estimator.update(&mut est, black_box(te), None).unwrap()
        })
    });
    let mut k = 0usize;
    c.bench_function("estimator update (a 10-ms-old frame every 10th)", |b| {
        b.iter(|| {
            te += h;
            k += 1;
            let m = (k % 10 == 0).then_some((te - 10.0 * h, q0));
            estimator.update(&mut est, black_box(te), m).unwrap()
        })
    });
}

fn closed_loop(c: &mut Criterion) {
    let p = CiliumParams::nominal();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let q0 = Vector2::new(450.0, 160.0);
    let mut group = c.benchmark_group("10 s closed loop");
    group.sample_size(10);
    // The paper's law in continuous time (evaluated at every RK4 stage) at dt = 1e-4 s:
    // 1e5 steps, the cancellation removes the stiffness.
    let paper = TrackingController::paper(path, p);
    let mut cfg = SimulationConfig::new(1e-4, 10.0);
    cfg.control = ControlTiming::Continuous;
    cfg.record_every = 100;
    group.bench_function("paper law, continuous, dt=1e-4 (1e5 steps)", |b| {
        b.iter(|| simulate(&p, &paper, black_box(State::at_rest(q0)), &cfg).unwrap())
    });
    // A sampled-data loop as hardware runs it: plant at dt = 5e-5 s (the default cilium's RK4
    // limit is 6.8e-5 s), controller at 1 kHz.
    let robust = TrackingController {
        law: PressureLaw::robust(&p),
        ..paper
    };
    let mut cfg = SimulationConfig::new(5e-5, 10.0);
    cfg.control = ControlTiming::Sampled(20);
    cfg.record_every = 200;
    group.bench_function("robust law, 1 kHz sampled, dt=5e-5 (2e5 steps)", |b| {
        b.iter(|| simulate(&p, &robust, black_box(State::at_rest(q0)), &cfg).unwrap())
    });
    // Controller at every plant step, dt = 5e-5 s.
    cfg.control = ControlTiming::Sampled(1);
    group.bench_function("robust law, every step, dt=5e-5 (2e5 steps)", |b| {
        b.iter(|| simulate(&p, &robust, black_box(State::at_rest(q0)), &cfg).unwrap())
    });
    // The same loop through `simulate` with ROS2 taking the control period as its step.
    let mut cfg = SimulationConfig::new(1e-3, 10.0);
    cfg.integrator = Integrator::Ros2;
    cfg.record_every = 10;
    group.bench_function("robust law, 1 kHz, ROS2 at dt=1e-3 (1e4 steps)", |b| {
        b.iter(|| simulate(&p, &robust, black_box(State::at_rest(q0)), &cfg).unwrap())
    });
    // What a user runs by default: the robust law on the curvature reference with tip
    // learning (no tips to learn from here), ROS2 at the control period.
    let default = {
        use cilia::reference::{ClikConfig, ReferenceMode};
        let branch = cilia::reach::design_loop(&p, 0.5, 0.1).unwrap();
        TrackingController {
            path: branch,
            clik: ClikConfig {
                mode: ReferenceMode::Curvature,
                ..ClikConfig::default()
            },
            tip_learning: Some(cilia::tip_learning::TipLearning::default()),
            ..robust
        }
    };
    group.bench_function(
        "robust law, curvature reference + tip learning, 1 kHz, ROS2 at dt=1e-3 (1e4 steps)",
        |b| b.iter(|| simulate(&p, &default, black_box(State::at_rest(q0)), &cfg).unwrap()),
    );
    // The same sampled loop by hand with ROS2 taking the control period as its step (not yet
    // in `simulate`): one controller update and one ROS2 step per millisecond.
    group.bench_function(
        "robust law, 1 kHz, ROS2 at dt=1e-3 (1e4 steps, by hand)",
        |b| {
            b.iter(|| {
                let mut x = State::at_rest(q0);
                let mut memory = robust.start(0.0, &x.q, &x.qd).unwrap();
                for k in 0..10_000 {
                    let t = k as f64 * 1e-3;
                    let out = robust.update(&mut memory, t, &x.q, &x.qd).unwrap();
                    x = ros2_step(&p, &x, &out.pressure, &out.pressure, 1e-3).unwrap();
                }
                black_box(x)
            })
        },
    );
    group.finish();
}

criterion_group!(benches, per_step, real_loop, closed_loop);
criterion_main!(benches);
