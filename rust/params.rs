//! The cilium's parameters: the immutable model description every algorithm takes by reference
//! (the "Model" of Pinocchio's Model/Data split). State lives elsewhere: the integrator state
//! is a plain `(q, q')` pair and the controller's memory is
//! [`TrackingState`](crate::control::TrackingState).
//!
//! Units are SI throughout (DESIGN.md §2). The generalized coordinates are the segment
//! curvatures `q_i` in 1/m, so the generalized forces of eq. (1) are in N·m²: stiffness `k_i` is
//! in N·m³, area factors `a_i` in m⁴ (N·m² per Pa), damping `d_i` in N·s·m³, inertia in kg·m⁴.

use core::fmt;

/// Which generalized damping matrix the dynamics use (DESIGN.md §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DampingModel {
    /// The paper's eq. (2): `D = diag(d_1(q_1), d_2(q_2))`, `d_i = d0 + d2 q² + d4 q⁴`.
    Diagonal,
    /// The resistive-force drag `D_full = d ∫ J_sᵀ J_s ds` over the whole backbone (full 2×2,
    /// coupled; the diagonal polynomial is ignored). A more faithful plant than the paper's
    /// diagonal model.
    FullDrag,
}

/// Parameters of a two-segment PCC cilium (eq. (1) of the paper). Segment 1 is at the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CiliumParams {
    /// Segment lengths `L_i` (m), > 0.
    pub length: [f64; 2],
    /// Segment body masses `m_i` (kg), lumped at each arc's centre of mass, > 0.
    pub mass: [f64; 2],
    /// Fluid added mass of each segment (kg), lumped with the body mass (inertia only: it has no
    /// weight), ≥ 0. For a cylinder moving normal to its axis, `ρ_fluid π r² L`.
    pub added_mass: [f64; 2],
    /// Rotational inertias `I_i` about each arc's centre of mass (kg·m²), including the fluid's
    /// share, ≥ 0.
    pub inertia: [f64; 2],
    /// Bending stiffness `k_i` (N·m³), > 0.
    pub stiffness: [f64; 2],
    /// Area factors `a_i` (m⁴): generalized force per unit pressure, > 0.
    pub area: [f64; 2],
    /// Diagonal damping polynomials `[d0, d2, d4]` per segment: `d_i(q) = d0 + d2 q² + d4 q⁴`
    /// (units N·s·m³, N·s·m⁵, N·s·m⁷). Must be > 0 over the operating range.
    pub damping: [[f64; 3]; 2],
    /// Which damping the dynamics use.
    pub damping_model: DampingModel,
    /// Drag coefficient `d` per unit length (N·s/m²) of the resistive-force model, ≥ 0.
    pub drag_coefficient: f64,
    /// Lowest pressure each valve can apply (Pa, gauge).
    pub pressure_min: [f64; 2],
    /// Highest pressure each valve can apply (Pa, gauge), > `pressure_min`.
    pub pressure_max: [f64; 2],
    /// Gravitational acceleration in the cilium's plane, in the base frame (m/s²). Zero (the
    /// paper's model) disables gravity.
    pub gravity: [f64; 2],
    /// Density of the cilium's body (kg/m³), > 0; used only with gravity (buoyancy).
    pub body_density: f64,
    /// Density of the surrounding fluid (kg/m³), ≥ 0; used only with gravity (buoyancy).
    pub fluid_density: f64,
}

/// A parameter outside its allowed range: names the field, the segment and the rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamError {
    /// Field name as in [`CiliumParams`].
    pub field: &'static str,
    /// Segment index (0 = base) for per-segment fields.
    pub index: Option<usize>,
    /// The offending value.
    pub value: f64,
    /// The allowed range, in words.
    pub requirement: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.index {
            Some(i) => write!(
                f,
                "{}[{}] = {}: must be {}",
                self.field, i, self.value, self.requirement
            ),
            None => write!(
                f,
                "{} = {}: must be {}",
                self.field, self.value, self.requirement
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ParamError {}

fn check(
    ok: bool,
    field: &'static str,
    index: Option<usize>,
    value: f64,
    requirement: &'static str,
) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError {
            field,
            index,
            value,
            requirement,
        })
    }
}

impl CiliumParams {
    /// The nominal default cilium shipped with cilia (an assumption: the paper does not give its
    /// cilium's dimensions; see DESIGN.md §9 and the `default_cilium.toml` of the Python package,
    /// which holds the same numbers and states how they were chosen).
    ///
    /// Short base segment 3 mm, long tip segment 5 mm, diameter 1 mm, PDMS (1030 kg/m³) in
    /// glycerol (1261 kg/m³, μ = 1.412 Pa·s). Masses from the volume, plus the fluid's added mass
    /// `ρ_f π r² L`; inertias `(m + m_a) L²/12 + m r²/4`. Drag coefficient from slender-body
    /// theory. Stiffness chosen for viscous time constants `D_full,ii(0)/k_i` of 80 ms (base) and
    /// 40 ms (tip), i.e. effective moduli of 0.38 and 0.09 MPa for a solid 1 mm section; area
    /// factors so that 120 kPa (base) and 140 kPa (tip) bend each segment by 110°
    /// quasi-statically; diagonal damping = the diagonal of the full drag matrix fitted by eq. (2)
    /// over the operating range ([`crate::drag::fit_diagonal_damping`]).
    pub const fn nominal() -> Self {
        Self {
            length: [3.0e-3, 5.0e-3],
            mass: [2.426_880_324_898_115_6e-6, 4.044_800_541_496_859e-6],
            added_mass: [2.971_161_252_132_547e-6, 4.951_935_420_220_911e-6],
            inertia: [4.200_211_203_079_129_6e-12, 1.899_599_995_408_890_7e-11],
            stiffness: [5.597_454_995_205_625_4e-11, 2.117_937_626_833_464_4e-11],
            area: [2.985_095_037_177_659_6e-13, 5.808_783_347_732_979e-14],
            damping: [
                [
                    4.477_147_254_683_636e-12,
                    -1.643_352_998_716_912e-18,
                    3.883_643_012_504_274_3e-25,
                ],
                [
                    8.471_113_003_037_917e-13,
                    -8.346_099_238_585_78e-19,
                    3.556_225_140_536_091_6e-25,
                ],
            ],
            damping_model: DampingModel::Diagonal,
            drag_coefficient: 5.421_920_324_693_668,
            pressure_min: [0.0, 0.0],
            pressure_max: [120.0e3, 140.0e3],
            gravity: [0.0, 0.0],
            body_density: 1030.0,
            fluid_density: 1261.0,
        }
    }

    /// Total length `L1 + L2`.
    #[inline]
    pub fn total_length(&self) -> f64 {
        self.length[0] + self.length[1]
    }

    /// The paper's diagonal damping `d_i(q_i) = d0 + d2 q² + d4 q⁴` (eq. 2).
    #[inline]
    pub fn diagonal_damping(&self, i: usize, q: f64) -> f64 {
        let [d0, d2, d4] = self.damping[i];
        let u = q * q;
        d0 + u * (d2 + u * d4)
    }

    /// Half-width of the curvature range over which the parameters must make sense: 1.5 times
    /// the quasi-static curvature that the largest valve pressure reaches, `a_i P / k_i`.
    pub fn operating_curvature(&self, i: usize) -> f64 {
        let p = self.pressure_max[i].abs().max(self.pressure_min[i].abs());
        1.5 * self.area[i] * p / self.stiffness[i]
    }

    /// Smallest value of `d_i(q)` over `|q| ≤ q_max` (exact: a quadratic in `q²`).
    pub fn min_diagonal_damping(&self, i: usize, q_max: f64) -> f64 {
        let [d0, d2, d4] = self.damping[i];
        let u_max = q_max * q_max;
        let mut best = d0.min(d0 + u_max * (d2 + u_max * d4));
        if d4 > 0.0 {
            let u = -d2 / (2.0 * d4);
            if u > 0.0 && u < u_max {
                best = best.min(d0 + u * (d2 + u * d4));
            }
        }
        best
    }

    /// Checks every field against its allowed range; the error names the first offender.
    ///
    /// # Example
    /// ```
    /// let mut p = cilia::CiliumParams::nominal();
    /// assert!(p.validate().is_ok());
    /// p.stiffness[1] = -1.0;
    /// let e = p.validate().unwrap_err();
    /// assert_eq!((e.field, e.index), ("stiffness", Some(1)));
    /// ```
    pub fn validate(&self) -> Result<(), ParamError> {
        const POS: &str = "finite and > 0";
        const NONNEG: &str = "finite and >= 0";
        for i in 0..2 {
            let s = Some(i);
            check(pos(self.length[i]), "length", s, self.length[i], POS)?;
            check(pos(self.mass[i]), "mass", s, self.mass[i], POS)?;
            check(
                nonneg(self.added_mass[i]),
                "added_mass",
                s,
                self.added_mass[i],
                NONNEG,
            )?;
            check(
                nonneg(self.inertia[i]),
                "inertia",
                s,
                self.inertia[i],
                NONNEG,
            )?;
            check(
                pos(self.stiffness[i]),
                "stiffness",
                s,
                self.stiffness[i],
                POS,
            )?;
            check(pos(self.area[i]), "area", s, self.area[i], POS)?;
            for (j, &d) in self.damping[i].iter().enumerate() {
                let name = ["damping.d0", "damping.d2", "damping.d4"][j];
                check(d.is_finite(), name, s, d, "finite")?;
            }
            check(
                self.pressure_min[i].is_finite(),
                "pressure_min",
                s,
                self.pressure_min[i],
                "finite",
            )?;
            check(
                self.pressure_max[i].is_finite() && self.pressure_max[i] > self.pressure_min[i],
                "pressure_max",
                s,
                self.pressure_max[i],
                "finite and > pressure_min",
            )?;
            check(
                self.gravity[i].is_finite(),
                "gravity",
                s,
                self.gravity[i],
                "finite",
            )?;
        }
        check(
            nonneg(self.drag_coefficient),
            "drag_coefficient",
            None,
            self.drag_coefficient,
            NONNEG,
        )?;
        check(
            pos(self.body_density),
            "body_density",
            None,
            self.body_density,
            POS,
        )?;
        check(
            nonneg(self.fluid_density),
            "fluid_density",
            None,
            self.fluid_density,
            NONNEG,
        )?;
        for i in 0..2 {
            let q_max = self.operating_curvature(i);
            let d_min = self.min_diagonal_damping(i, q_max);
            if self.damping_model == DampingModel::Diagonal {
                check(
                    d_min > 0.0,
                    "damping",
                    Some(i),
                    d_min,
                    "a polynomial d0 + d2 q^2 + d4 q^4 > 0 for |q| <= 1.5 a P_max / k (value is its minimum there)",
                )?;
            }
        }
        if self.damping_model == DampingModel::FullDrag {
            check(
                pos(self.drag_coefficient),
                "drag_coefficient",
                None,
                self.drag_coefficient,
                "finite and > 0 with the full drag model",
            )?;
        }
        Ok(())
    }

    /// Buoyancy-corrected weight factor `m_i (1 − ρ_fluid/ρ_body)` (kg) of each segment.
    #[inline]
    pub fn buoyant_mass(&self, i: usize) -> f64 {
        self.mass[i] * (1.0 - self.fluid_density / self.body_density)
    }

    /// Mass that moves with segment `i`'s centre of mass: body plus added mass (kg).
    #[inline]
    pub fn inertial_mass(&self, i: usize) -> f64 {
        self.mass[i] + self.added_mass[i]
    }

    /// True when gravity is switched on (any non-zero component).
    #[inline]
    pub fn has_gravity(&self) -> bool {
        self.gravity[0] != 0.0 || self.gravity[1] != 0.0
    }
}

#[inline]
fn pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

#[inline]
fn nonneg(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}
