//! The cilia control loop as a valve controller's firmware runs it.
//!
//! `#![no_std]`, no allocator, its own panic handler: everything the loop needs comes from
//! `cilia` built without `std`. At a fixed rate the firmware reads the measured curvatures,
//! estimates their rates, updates the controller and commands the two valves. The hardware is
//! behind two small traits; on a real board they wrap the ADC/camera link and the valve DAC.
//! Here, so that the example runs and checks itself on a desktop, they are a simulated cilium
//! (cilia's own RK4 plant, with its own parameters off from the controller's by 10–20%).
//!
//! Exit status 0 means the loop tracked the design loop to within 2% of its size.
#![no_std]
#![no_main]

use cilia::integrate::{rk4_step, State};
use cilia::{
    AdaptationConfig, CiliumParams, Controller, PressureLaw, TipLoop, TipPath, TrackingController,
};
use nalgebra::Vector2;

/// Where the curvatures come from (camera pipeline, strain sensors...).
trait CurvatureSensor {
    /// Latest measured curvatures (1/m).
    fn read(&mut self) -> [f64; 2];
}

/// Where the pressures go.
trait Valves {
    /// Commands the two proportional valves (Pa).
    fn command(&mut self, pressure: [f64; 2]);
}

/// The firmware: controller settings, its memory, and a rate estimator.
struct Firmware<P: TipPath> {
    controller: TrackingController<P>,
    memory: cilia::TrackingState,
    period: f64,
    q_last: Vector2<f64>,
    qd_filtered: Vector2<f64>,
    /// First-order filter on the finite-difference rate (s): sensors give q, not q̇.
    rate_filter: f64,
}

impl<P: TipPath> Firmware<P> {
    fn new(controller: TrackingController<P>, period: f64, q0: [f64; 2]) -> Option<Self> {
        let q0 = Vector2::new(q0[0], q0[1]);
        let memory = controller.start(0.0, &q0, &Vector2::zeros()).ok()?;
        Some(Self {
            controller,
            memory,
            period,
            q_last: q0,
            qd_filtered: Vector2::zeros(),
            rate_filter: 2e-3,
        })
    }

    /// One control period: measure, estimate, update, command. On a controller error the
    /// valves keep their last command (the safe choice for a pneumatic actuator).
    fn tick<H: CurvatureSensor + Valves>(&mut self, t: f64, hardware: &mut H) -> bool {
        let m = hardware.read();
        let q = Vector2::new(m[0], m[1]);
        let raw_rate = (q - self.q_last) / self.period;
        let a = self.period / (self.period + self.rate_filter);
        self.qd_filtered += (raw_rate - self.qd_filtered) * a;
        self.q_last = q;
        match self
            .controller
            .update(&mut self.memory, t, &q, &self.qd_filtered)
        {
            Ok(out) => {
                hardware.command([out.pressure[0], out.pressure[1]]);
                true
            }
            Err(_) => false,
        }
    }
}

/// A simulated cilium standing in for the hardware.
struct SimulatedCilium {
    params: CiliumParams,
    state: State,
    pressure: Vector2<f64>,
    dt: f64,
}

impl SimulatedCilium {
    fn advance(&mut self, duration: f64) -> bool {
        let steps = (duration / self.dt + 0.5) as usize;
        for _ in 0..steps {
            match rk4_step(&self.params, &self.state, &self.pressure, self.dt) {
                Ok(x) => self.state = x,
                Err(_) => return false,
            }
        }
        true
    }
}

impl CurvatureSensor for SimulatedCilium {
    fn read(&mut self) -> [f64; 2] {
        [self.state.q[0], self.state.q[1]]
    }
}

impl Valves for SimulatedCilium {
    fn command(&mut self, pressure: [f64; 2]) {
        self.pressure = Vector2::new(pressure[0], pressure[1]);
    }
}

fn run() -> Option<f64> {
    let model = CiliumParams::nominal();
    // The cilium on the bench differs from the controller's model (manufacturing spread).
    let mut plant = model;
    plant.stiffness = [model.stiffness[0] * 1.15, model.stiffness[1] * 0.9];
    plant.area = [model.area[0] * 0.9, model.area[1] * 1.1];
    plant.damping[0][0] *= 1.2;

    let path = TipLoop::design(model.length, 0.5).ok()?;
    // The robust law with gains safe on a continuum cilium leaves a few percent of tracking
    // error against 10–20% parameter errors; online adaptation of k/a and d/a removes it
    // (it learns from the commanded pressure and the measured curvatures, allocation-free).
    let controller = TrackingController {
        law: PressureLaw::robust(&model),
        adaptation: Some(AdaptationConfig::default()),
        ..TrackingController::paper(path, model)
    };
    let period = 1e-3; // 1 kHz control loop
    let q0 = [1.35 / model.length[0], 0.8 / model.length[1]];
    let mut firmware = Firmware::new(controller, period, q0)?;
    let mut cilium = SimulatedCilium {
        params: plant,
        state: State::at_rest(Vector2::new(q0[0], q0[1])),
        pressure: Vector2::zeros(),
        dt: 5e-5,
    };

    let ticks = 8000; // 8 s: four beats
    let mut worst = 0.0f64;
    for k in 0..ticks {
        let t = k as f64 * period;
        if !firmware.tick(t, &mut cilium) || !cilium.advance(period) {
            return None;
        }
        if t >= 6.0 {
            let x = cilium.state.q;
            let tip = cilia::kinematics::tip(&model.length, &x).position;
            worst = worst.max((path.sample(t + period).position - tip).norm());
        }
    }
    let size = 2.0 * libm::sqrt(path.area().abs() / core::f64::consts::PI);
    Some(worst / size)
}

#[no_mangle]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    match run() {
        Some(relative_error) if relative_error < 0.02 => 0,
        Some(_) => 1,
        None => 2,
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // A real board would drive the valves to a safe state and reset.
    loop {}
}

// Desktop-only glue for running this `no_std` binary under Linux: the C runtime provides the
// entry point that calls `main` (a board's startup code would instead), and the precompiled
// `core` carries unwind tables that name a personality routine even with `panic = "abort"`;
// nothing ever unwinds, so an empty one satisfies the linker.
#[link(name = "c")]
extern "C" {}

#[no_mangle]
extern "C" fn rust_eh_personality() {}
