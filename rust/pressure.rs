//! The paper's open-loop input (Sec. II-B): both segments driven synchronously by a trapezoidal
//! pressure wave, 120 kPa on the short base segment and 140 kPa on the long tip segment.

use core::fmt;
use nalgebra::Vector2;

/// A periodic trapezoidal pressure wave per segment: rise, hold at `baseline + amplitude`, fall,
/// rest at `baseline`. `rise`, `hold` and `fall` are fractions of the period. The wave runs
/// forever, or for `cycles` periods from `delay` on (an experiment's valves rest before and
/// after).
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
    /// Number of cycles driven from `delay` on, >= 1; `None` for an endless wave. With
    /// `Some(n)` the pressure is at `baseline` before `delay` and from `delay + n·period` on.
    pub cycles: Option<u32>,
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
            cycles: None,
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
        if self.cycles == Some(0) {
            return Err(WaveError {
                field: "cycles",
                requirement: "at least 1 (None for an endless wave)",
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

    /// Phase `u ∈ [0, 1)` of time `t`, 0 at the start of a rise. Defined for all `t`, also
    /// outside a finite wave's cycles.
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

    /// Whether time `t` lies within the driven cycles: always for an endless wave, else in
    /// `[delay, delay + cycles·period)`.
    #[inline]
    pub fn is_driving(&self, t: f64) -> bool {
        match self.cycles {
            None => true,
            Some(n) => t >= self.delay && t < self.delay + f64::from(n) * self.period,
        }
    }

    /// Normalized wave in `[0, 1]` at time `t`: the shape at `t`'s phase within the driven
    /// cycles, 0 outside them.
    ///
    /// # Example
    /// ```
    /// let w = cilia::TrapezoidWave { delay: 1.0, cycles: Some(2), ..cilia::TrapezoidWave::paper(8.0) };
    /// assert_eq!(w.level(0.5), 0.0); // before the first cycle
    /// assert_eq!(w.level(3.0), 1.0); // holding in the first
    /// assert_eq!(w.level(11.0), 1.0); // holding in the second
    /// assert_eq!(w.level(19.0), 0.0); // a third cycle would hold here
    /// ```
    #[inline]
    pub fn level(&self, t: f64) -> f64 {
        if self.is_driving(t) {
            self.shape(self.phase(t))
        } else {
            0.0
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
        let s = self.level(t);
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

    /// All times in `[start, stop)` where the valves switch (the [`switch_offsets`] of every
    /// driven cycle), strictly increasing: a zero-length phase, or a rest of zero length before
    /// the next rise, gives one time. The last cycle of a finite wave ends with a switch at
    /// `delay + cycles·period` only when its fall ends there. A non-finite `start` or `stop`,
    /// or `stop < start`, gives no times.
    ///
    /// # Example
    /// ```
    /// let w = cilia::TrapezoidWave { delay: 1.0, cycles: Some(2), ..cilia::TrapezoidWave::paper(8.0) };
    /// let times: Vec<f64> = w.switch_times(0.0, 100.0).collect();
    /// assert_eq!(times, [1.0, 1.8, 5.0, 5.8, 9.0, 9.8, 13.0, 13.8]);
    /// ```
    ///
    /// [`switch_offsets`]: Self::switch_offsets
    pub fn switch_times(&self, start: f64, stop: f64) -> SwitchTimes {
        let p = self.period;
        let mut first = libm::floor((start - self.delay) / p) - 1.0;
        let mut last = libm::ceil((stop - self.delay) / p) + 1.0;
        if let Some(n) = self.cycles {
            first = first.max(0.0);
            last = last.min(f64::from(n) - 1.0);
        }
        if !(start.is_finite() && stop.is_finite() && start <= stop) {
            // Empty: the cycle counter starts past the last cycle.
            (first, last) = (1.0, 0.0);
        }
        SwitchTimes {
            delay: self.delay,
            period: p,
            offsets: self.switch_offsets(),
            start,
            stop,
            cycle: first,
            last,
            index: 0,
            previous: f64::NEG_INFINITY,
        }
    }
}

/// The valve switching times of a [`TrapezoidWave`] in a window, from
/// [`TrapezoidWave::switch_times`]. Allocation-free.
#[derive(Clone, Debug)]
pub struct SwitchTimes {
    delay: f64,
    period: f64,
    offsets: [f64; 4],
    start: f64,
    stop: f64,
    // Cycle index (counted from the one starting at `delay`) and the last one to visit; floats
    // so that no window overflows an integer.
    cycle: f64,
    last: f64,
    index: usize,
    previous: f64,
}

impl Iterator for SwitchTimes {
    type Item = f64;

    fn next(&mut self) -> Option<f64> {
        while self.cycle <= self.last {
            let offset = self.offsets[self.index];
            // An offset of a whole period (no rest) is the next cycle's rise start: computed
            // the same way, so that the two coincide exactly and count once.
            let t = if offset >= self.period {
                self.delay + (self.cycle + 1.0) * self.period
            } else {
                self.delay + self.cycle * self.period + offset
            };
            if self.index == 3 {
                self.index = 0;
                self.cycle += 1.0;
            } else {
                self.index += 1;
            }
            if t >= self.start && t < self.stop && t > self.previous {
                self.previous = t;
                return Some(t);
            }
        }
        None
    }
}
