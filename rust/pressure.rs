//! The paper's open-loop input (Sec. II-B): both segments driven synchronously by a trapezoidal
//! pressure wave, 120 kPa on the short base segment and 140 kPa on the long tip segment.

use core::fmt;
use nalgebra::Vector2;

/// A periodic trapezoidal pressure wave per segment: rise, hold at `baseline + amplitude`, fall,
/// rest at `baseline`. `rise`, `hold` and `fall` are fractions of the period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrapezoidWave {
    /// Peak minus baseline pressure per segment (Pa).
    pub amplitude: [f64; 2],
    /// Pressure at rest per segment (Pa).
    pub baseline: [f64; 2],
    /// Period (s), > 0.
    pub period: f64,
    /// Rise time as a fraction of the period.
    pub rise: f64,
    /// Time at the peak as a fraction of the period.
    pub hold: f64,
    /// Fall time as a fraction of the period.
    pub fall: f64,
    /// Time of the first rise's start (s).
    pub delay: f64,
}

/// An invalid trapezoid: names the field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveError {
    /// Field name.
    pub field: &'static str,
    /// The allowed range in words.
    pub requirement: &'static str,
}

impl fmt::Display for WaveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "trapezoid {} must be {}", self.field, self.requirement)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for WaveError {}

impl TrapezoidWave {
    /// The paper's experiment: 120 kPa (base) / 140 kPa (tip), 8-s period. The paper does not
    /// give the ramp times; rise and fall of 10% of the period with a 40% hold are assumed.
    pub const fn paper(period: f64) -> Self {
        Self {
            amplitude: [120e3, 140e3],
            baseline: [0.0, 0.0],
            period,
            rise: 0.1,
            hold: 0.4,
            fall: 0.1,
            delay: 0.0,
        }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<(), WaveError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(self.period.is_finite() && self.period > 0.0) {
            return Err(WaveError {
                field: "period",
                requirement: "finite and > 0",
            });
        }
        for (name, v) in [
            ("rise", self.rise),
            ("hold", self.hold),
            ("fall", self.fall),
        ] {
            if !ok(v) {
                return Err(WaveError {
                    field: name,
                    requirement: "a fraction >= 0",
                });
            }
        }
        if self.rise + self.hold + self.fall > 1.0 + 1e-12 {
            return Err(WaveError {
                field: "rise + hold + fall",
                requirement: "<= 1",
            });
        }
        if !self.delay.is_finite() {
            return Err(WaveError {
                field: "delay",
                requirement: "finite",
            });
        }
        if !self
            .amplitude
            .iter()
            .chain(self.baseline.iter())
            .all(|v| v.is_finite())
        {
            return Err(WaveError {
                field: "amplitude/baseline",
                requirement: "finite",
            });
        }
        Ok(())
    }

    /// Normalized shape in `[0, 1]` at phase `u ∈ [0, 1)`.
    #[inline]
    pub fn shape(&self, u: f64) -> f64 {
        let (r, h, f) = (self.rise, self.hold, self.fall);
        if u < r {
            u / r
        } else if u < r + h {
            1.0
        } else if u < r + h + f {
            1.0 - (u - r - h) / f
        } else {
            0.0
        }
    }

    /// Phase `u ∈ [0, 1)` of time `t`.
    #[inline]
    pub fn phase(&self, t: f64) -> f64 {
        let x = (t - self.delay) / self.period;
        let u = x - libm::floor(x);
        if u >= 1.0 {
            0.0
        } else {
            u
        }
    }

    /// Pressures at time `t` (Pa).
    ///
    /// # Example
    /// ```
    /// let w = cilia::TrapezoidWave::paper(8.0);
    /// assert_eq!(w.sample(0.4).x, 60e3); // half-way up the 0.8-s ramp
    /// assert_eq!(w.sample(2.0).y, 140e3); // holding
    /// assert_eq!(w.sample(7.0).x, 0.0);   // resting
    /// ```
    #[inline]
    pub fn sample(&self, t: f64) -> Vector2<f64> {
        let s = self.shape(self.phase(t));
        Vector2::new(
            self.baseline[0] + self.amplitude[0] * s,
            self.baseline[1] + self.amplitude[1] * s,
        )
    }

    /// Times within a period (s from the period's start) where the valves switch: start of the
    /// rise, start of the hold, start of the fall, start of the rest. Zero-length phases repeat
    /// a time.
    pub fn switch_offsets(&self) -> [f64; 4] {
        let p = self.period;
        [
            0.0,
            self.rise * p,
            (self.rise + self.hold) * p,
            (self.rise + self.hold + self.fall) * p,
        ]
    }
}
