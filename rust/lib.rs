//! # cilia — a robotic brain for soft pneumatic artificial cilia
//!
//! The real-time core of cilia: the two-segment piecewise-constant-curvature (PCC) model of a
//! soft pneumatic cilium, its lumped-mass dynamics and fluid drag, a fixed-step RK4 simulator,
//! and the two-stage model-based controller of Milana et al., "Model-Based Control Can Improve
//! the Performance of Artificial Cilia" — with the paper's sign and typo errors corrected (see
//! `DESIGN.md` §6 and the module docs).
//!
//! Without the default `std` feature the crate is `no_std` and every per-step function
//! (kinematics, dynamics, one RK4 step, one controller update) is allocation-free and
//! panic-free; fallible steps return typed errors.
//!
//! ## One control step at a time
//!
//! A 1 kHz sampled loop, as a valve controller runs it, with the robust pressure law
//! (feed-forward on the reference + PI in pressure units) on a cilium whose stiffness is 15%
//! off from the controller's model:
//!
//! ```
//! use cilia::{CiliumParams, Controller, PressureLaw, TipLoop, TipPath, TrackingController};
//! use cilia::integrate::{rk4_step, State};
//! use nalgebra::Vector2;
//!
//! let model = CiliumParams::nominal();
//! let mut plant = model;
//! plant.stiffness[0] *= 1.15;
//! let path = TipLoop::design(model.length, 0.5).unwrap();
//! let controller = TrackingController { law: PressureLaw::robust(&model), ..TrackingController::paper(path, model) };
//! let (dt, every) = (5e-5, 20); // plant step, and a controller update every 1 ms
//! let mut x = State::at_rest(Vector2::new(450.0, 160.0));
//! let mut memory = controller.start(0.0, &x.q, &x.qd).unwrap();
//! let mut pressure = Vector2::zeros();
//! for k in 0..60_000 {
//!     if k % every == 0 {
//!         pressure = controller.update(&mut memory, k as f64 * dt, &x.q, &x.qd).unwrap().pressure;
//!     }
//!     x = rk4_step(&plant, &x, &pressure, dt).unwrap();
//! }
//! // After 3 s the tip is on the desired loop (about 2.2 mm across) to within 2%: the
//! // feedback's loop gain is kept low (1.5) so that a real, continuum cilium cannot make it
//! // chatter (DESIGN.md §10); the integral action takes out the stiffness error over cycles.
//! let tip = cilia::kinematics::tip(&model.length, &x.q).position;
//! assert!((path.sample(3.0).position - tip).norm() < 0.02 * 2.2e-3);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod adaptation;
pub mod branch;
pub mod control;
pub mod drag;
pub mod dynamics;
pub mod estimator;
pub mod inertia;
pub mod integrate;
pub mod kernels;
pub mod kinematics;
pub mod math;
pub mod metrics;
pub mod params;
pub mod pressure;
pub mod quadrature;
pub mod reach;
pub mod reference;
pub mod rosenbrock;
#[cfg(feature = "std")]
pub mod schedule;
#[cfg(feature = "std")]
pub mod simulate;
pub mod tip_learning;
pub mod trajectory;
pub mod vision_kernels;

#[cfg(feature = "python")]
mod python;

pub use adaptation::{AdaptationConfig, AdaptationError, Multipliers};
pub use control::{
    ControlError, ControlOutput, Controller, PressureLaw, TrackingController, TrackingState,
};
pub use estimator::{Estimate, Estimator, EstimatorError, EstimatorState};
pub use params::{CiliumParams, DampingModel, ParamError};
pub use pressure::TrapezoidWave;
pub use trajectory::{TipLoop, TipPath};
