//! Proof that the per-step path allocates nothing: a counting global allocator wraps the system
//! one, and many controller updates, RK4 steps and model evaluations run between two reads of
//! the counter. (`harness = false`: the test harness itself allocates on other threads.)

use cilia::dynamics::{coriolis, damping_matrix, forward_dynamics, inverse_dynamics, mass_matrix};
use cilia::integrate::{rk4_step, State};
use cilia::kinematics::{centers_of_mass, point, tip};
use cilia::reference::{clik_advance, clik_start, ClikConfig};
use cilia::rosenbrock::ros2_step;
use cilia::{
    CiliumParams, Controller, DampingModel, PressureLaw, TipLoop, TrackingController, TrapezoidWave,
};
use nalgebra::Vector2;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<F: FnMut()>(name: &str, mut f: F) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    f();
    let n = ALLOCATIONS.load(Ordering::SeqCst) - before;
    assert_eq!(n, 0, "{name} allocated {n} times");
    println!("{name}: 0 allocations");
}

fn main() {
    let plant = CiliumParams::nominal();
    let mut full = plant;
    full.damping_model = DampingModel::FullDrag;
    let path = TipLoop::design(plant.length, 1.0).unwrap();
    let dt = 5e-5;
    let mut sink = 0.0;

    let mut stiffer = plant;
    stiffer.stiffness = plant.stiffness.map(|k| k * 1.3);
    let raw = cilia::AdaptationConfig {
        filter_time: 0.0,
        ..cilia::AdaptationConfig::default()
    };
    for (name, law, adaptation) in [
        ("computed torque", PressureLaw::paper(), None),
        (
            "feed-forward PID",
            PressureLaw::feedforward_pid(&plant, 2.0, 5.0, 0.0),
            None,
        ),
        (
            "feed-forward PID, adaptive",
            PressureLaw::robust(&plant),
            Some(cilia::AdaptationConfig::default()),
        ),
        (
            "computed torque, adaptive, raw samples",
            PressureLaw::paper(),
            Some(raw),
        ),
    ] {
        let controller = TrackingController {
            law,
            adaptation,
            ..TrackingController::paper(path, plant)
        };
        // The adaptive runs drive a plant 30% stiffer than the model, so that they learn.
        let plant = if adaptation.is_some() { stiffer } else { plant };
        let mut x = State::at_rest(Vector2::new(450.0, 160.0));
        let mut memory = controller.start(0.0, &x.q, &x.qd).unwrap();
        count(
            &format!("20000 control updates + RK4 steps ({name})"),
            || {
                for k in 0..20_000 {
                    let out = controller
                        .update(&mut memory, k as f64 * dt, &x.q, &x.qd)
                        .unwrap();
                    x = rk4_step(&plant, &x, &out.pressure, dt).unwrap();
                }
            },
        );
        sink += x.q[0];
        if let Some(a) = memory.adaptation {
            assert!(
                a.counts.iter().all(|c| c[0] > 10_000),
                "{name}: {:?}",
                a.counts
            );
        }
    }

    let wave = TrapezoidWave::paper(8.0);
    count("open-loop trapezoid + RK4 on the full-drag plant", || {
        let mut x = State::default();
        for k in 0..5_000 {
            let out = wave.update(&mut (), k as f64 * dt, &x.q, &x.qd).unwrap();
            x = rk4_step(&full, &x, &out.pressure, dt).unwrap();
        }
        sink += x.q[1];
    });

    count(
        "open-loop trapezoid + ROS2 at 1 ms, both damping models",
        || {
            for params in [plant, full] {
                let mut x = State::default();
                for k in 0..2_000 {
                    let t = k as f64 * 1e-3;
                    x = ros2_step(&params, &x, &wave.sample(t), &wave.sample(t + 1e-3), 1e-3)
                        .unwrap();
                }
                sink += x.q[1];
            }
        },
    );

    let finite = TrapezoidWave {
        delay: 1.0,
        cycles: Some(3),
        ..TrapezoidWave::paper(8.0)
    };
    count("finite trapezoid: levels and switch times", || {
        for k in 0..1000 {
            sink += finite.level(k as f64 * 0.03);
        }
        sink += finite.switch_times(-10.0, 40.0).sum::<f64>();
    });

    let q = Vector2::new(300.0, -120.0);
    let qd = Vector2::new(40.0, 10.0);
    count("kinematics, dynamics and drag", || {
        for k in 0..1000 {
            let s = k as f64 * 8e-6;
            sink += point(&plant.length, &q, s).position.x
                + tip(&plant.length, &q).jacobian_derivative(&qd)[(0, 0)];
            sink += centers_of_mass(&plant.length, &q)[1].jacobian[(1, 1)];
            sink += mass_matrix(&plant, &q).m[(0, 1)] + coriolis(&plant, &q, &qd)[(1, 0)];
            sink += damping_matrix(&full, &q)[(0, 1)] + inverse_dynamics(&plant, &q, &qd, &qd)[0];
            sink += forward_dynamics(&plant, &q, &qd, &Vector2::new(1e4, 2e4)).unwrap()[0];
        }
    });

    count("reference generator alone, including error paths", || {
        let cfg = ClikConfig::default();
        let (mut st, _) = clik_start(&plant.length, &cfg, &path, 0.0, &Vector2::zeros());
        for k in 1..1000 {
            sink += clik_advance(&plant.length, &cfg, &path, &mut st, k as f64 * 1e-3)
                .unwrap()
                .qdd[0];
        }
        assert!(clik_advance(&plant.length, &cfg, &path, &mut st, 0.0).is_err());
        assert!(forward_dynamics(&plant, &Vector2::new(f64::NAN, 0.0), &qd, &qd).is_err());
    });
    let estimator = cilia::Estimator {
        valve_time_constant: 0.01,
        ..cilia::Estimator::new(full)
    };
    let mut est = estimator
        .start(0.0, &Vector2::new(300.0, 100.0), &Vector2::zeros())
        .unwrap();
    count(
        "estimator: predictions, delayed corrections, error paths",
        || {
            for k in 1..2000 {
                let t = k as f64 * 1e-3;
                // A 25-fps camera, one frame late: every 40th update fuses a 40-ms-old frame.
                let m = (k % 40 == 0).then(|| (t - 0.04, Vector2::new(300.0, 100.0)));
                sink += estimator.update(&mut est, t, m).unwrap().qd[0];
                estimator.command(&mut est, &Vector2::new(5e4, 6e4));
            }
            assert!(estimator.update(&mut est, 0.0, None).is_err());
            assert!(estimator
                .update(&mut est, 2.0, Some((0.0, Vector2::zeros())))
                .is_err());
        },
    );
    let learning = TrackingController {
        law: PressureLaw::robust(&plant),
        clik: cilia::reference::ClikConfig {
            mode: cilia::reference::ReferenceMode::Curvature,
            ..cilia::reference::ClikConfig::default()
        },
        tip_learning: Some(cilia::tip_learning::TipLearning::default()),
        ..TrackingController::paper(path, plant)
    };
    let mut memory = learning
        .start(0.0, &Vector2::new(400.0, 150.0), &Vector2::zeros())
        .unwrap();
    count("curvature reference with tip learning", || {
        for k in 1..2000 {
            let t = k as f64 * 1e-3;
            let out = learning
                .update(
                    &mut memory,
                    t,
                    &Vector2::new(400.0, 150.0),
                    &Vector2::zeros(),
                )
                .unwrap();
            sink += out.pressure[0];
            if k % 10 == 0 {
                learning
                    .learn_tip(&mut memory, t, &Vector2::new(1e-3, 7e-3))
                    .unwrap();
            }
        }
    });
    assert!(sink.is_finite());
    println!("no allocation on the per-step path");
}
