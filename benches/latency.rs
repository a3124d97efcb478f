//! Tail latency of one controller update (`cargo bench --bench latency`): each of 2·10⁶
//! updates of a 1-kHz loop timed on its own, the timer's own cost (the median of empty timings)
//! subtracted, and the median, p99, p99.9 and maximum printed per controller. Criterion reports
//! means of batches, which hide the tail a hard real-time loop has to budget for.
//!
//! The updates run on a plant (ROS2 at the 1-ms control period) so that the measured state and
//! the reference move as in a real loop; only the update is timed.

use cilia::integrate::State;
use cilia::reach::design_loop;
use cilia::reference::{ClikConfig, ReferenceMode};
use cilia::rosenbrock::ros2_step;
use cilia::tip_learning::TipLearning;
use cilia::{
    AdaptationConfig, CiliumParams, Controller, PressureLaw, TipLoop, TipPath, TrackingController,
};
use std::hint::black_box;
use std::time::Instant;

const UPDATES: usize = 2_000_000;

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn timer_cost() -> f64 {
    let mut t: Vec<f64> = (0..200_000)
        .map(|_| {
            let start = Instant::now();
            black_box(());
            start.elapsed().as_nanos() as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    quantile(&t, 0.5)
}

fn run<P: TipPath>(name: &str, controller: &TrackingController<P>, q0: nalgebra::Vector2<f64>) {
    let p = controller.model;
    let mut x = State::at_rest(q0);
    let mut memory = controller.start(0.0, &x.q, &x.qd).unwrap();
    let mut times = Vec::with_capacity(UPDATES);
    let overhead = timer_cost();
    for k in 1..=UPDATES {
        // A 10-s loop, restarted: the reference and the plant stay in their operating range.
        if k % 10_000 == 0 {
            x = State::at_rest(q0);
            memory = controller.start(0.0, &x.q, &x.qd).unwrap();
        }
        let t = (k % 10_000) as f64 * 1e-3;
        let start = Instant::now();
        let out = controller.update(&mut memory, black_box(t), &x.q, &x.qd);
        let elapsed = start.elapsed().as_nanos() as f64;
        let out = out.unwrap();
        times.push((elapsed - overhead).max(0.0));
        x = ros2_step(&p, &x, &out.pressure, &out.pressure, 1e-3).unwrap();
    }
    times.sort_by(f64::total_cmp);
    println!(
        "| {name} | {:.0} | {:.0} | {:.0} | {:.0} |",
        quantile(&times, 0.5),
        quantile(&times, 0.99),
        quantile(&times, 0.999),
        times[times.len() - 1]
    );
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run only for bench.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let p = CiliumParams::nominal();
    println!("timer cost subtracted: {:.0} ns", timer_cost());
    println!("| controller update ({UPDATES} updates) | median (ns) | p99 | p99.9 | max |");
    println!("| --- | --- | --- | --- | --- |");
    let branch = design_loop(&p, 0.5, 0.1).unwrap();
    let default = TrackingController {
        law: PressureLaw::robust(&p),
        clik: ClikConfig {
            mode: ReferenceMode::Curvature,
            ..ClikConfig::default()
        },
        tip_learning: Some(TipLearning::default()),
        ..TrackingController::paper(branch, p)
    };
    run(
        "robust, curvature reference, tip learning (the default)",
        &default,
        branch.curvature(0.0).unwrap().q,
    );
    // Started off its branch, the reference's offset decays as e^{−κt} and costs an `exp` per
    // update until it is negligible (about a minute; each run here restarts after 10 s).
    run(
        "the default, started off its branch (the offset decaying)",
        &default,
        branch.curvature(0.0).unwrap().q * 1.1,
    );
    let tip_loop = TipLoop::design(p.length, 0.5).unwrap();
    let q0 = nalgebra::Vector2::new(450.0, 160.0);
    let robust = TrackingController {
        law: PressureLaw::robust(&p),
        ..TrackingController::paper(tip_loop, p)
    };
    run("robust, tip-space CLIK", &robust, q0);
    run(
        "paper's computed torque, tip-space CLIK",
        &TrackingController::paper(tip_loop, p),
        q0,
    );
    let adaptive = TrackingController {
        adaptation: Some(AdaptationConfig::default()),
        ..default
    };
    run(
        "robust, curvature reference, tip learning, adaptation",
        &adaptive,
        branch.curvature(0.0).unwrap().q,
    );
}
