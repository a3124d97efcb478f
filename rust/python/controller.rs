//! `cilia._cilia.Controller`: the tracking controller with its memory, steppable from Python
//! (hardware loops) and usable by the simulators.

use super::convert::{params_from_dict, params_to_dict, value_error};
use super::paths::PyTipLoop;
use crate::adaptation::{AdaptationConfig, AdaptationState};
use crate::control::{ControlOutput, Controller, PressureLaw, TrackingController, TrackingState};
use crate::reference::{ClikConfig, ReferenceMode};
use crate::tip_learning::TipLearning;
use crate::trajectory::TipLoop;
use nalgebra::Vector2;
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Two finite numbers from a float64 array (fast path) or any sequence.
pub fn pair_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector2<f64>> {
    let v = match obj.cast::<PyArray1<f64>>() {
        Ok(a) if a.len() == 2 => match (a.get_owned(0), a.get_owned(1)) {
            (Some(x), Some(y)) => Vector2::new(x, y),
            _ => return Err(value_error(format!("{name} must hold two numbers"))),
        },
        _ => {
            let [x, y]: [f64; 2] = obj.extract().map_err(|_| {
                value_error(format!("{name} must be two numbers (one per segment)"))
            })?;
            Vector2::new(x, y)
        }
    };
    if !(v[0].is_finite() && v[1].is_finite()) {
        return Err(value_error(format!(
            "{name} must be finite (no NaN or inf)"
        )));
    }
    Ok(v)
}

fn gains(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<[f64; 2]>> {
    let Some(o) = obj else { return Ok(None) };
    if let Ok(x) = o.extract::<f64>() {
        return Ok(Some([x, x]));
    }
    o.extract::<[f64; 2]>().map(Some).map_err(|_| {
        value_error(format!(
            "{name} must be a number or two numbers (one per segment)"
        ))
    })
}

fn check_gain(v: f64, name: &str) -> PyResult<f64> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(value_error(format!(
            "{name} must be finite and >= 0, got {v}"
        )))
    }
}

/// The keys of the `adapt` dict, as in [`AdaptationConfig`].
const ADAPT_KEYS: [&str; 6] = [
    "forgetting_time",
    "initial_covariance",
    "max_covariance",
    "bounds",
    "min_excitation",
    "filter_time",
];

/// `adapt`: `None`/`False` (off), `True` (defaults) or a dict overriding some defaults.
fn adaptation_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<AdaptationConfig>> {
    let Some(o) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let mut cfg = AdaptationConfig::default();
    if let Ok(on) = o.cast::<pyo3::types::PyBool>() {
        return Ok(on.is_true().then_some(cfg));
    }
    let d = o.cast::<PyDict>().map_err(|_| {
        value_error(format!(
            "adapt must be True, False or a dict with some of {}, got {o}",
            ADAPT_KEYS.join(", ")
        ))
    })?;
    for (key, value) in d.iter() {
        let k: String = key
            .extract()
            .map_err(|_| value_error("adapt keys must be strings"))?;
        let number = || {
            value
                .extract::<f64>()
                .map_err(|_| value_error(format!("adapt['{k}'] must be a number, got {value}")))
        };
        match k.as_str() {
            "forgetting_time" => cfg.forgetting_time = number()?,
            "initial_covariance" => cfg.initial_covariance = number()?,
            "max_covariance" => cfg.max_covariance = number()?,
            "min_excitation" => cfg.min_excitation = number()?,
            "filter_time" => cfg.filter_time = number()?,
            "bounds" => {
                cfg.bounds = value.extract::<[f64; 2]>().map_err(|_| {
                    value_error(format!(
                        "adapt['bounds'] must be two numbers (min, max), got {value}"
                    ))
                })?
            }
            other => {
                return Err(value_error(format!(
                    "unknown adapt setting '{other}' (known: {})",
                    ADAPT_KEYS.join(", ")
                )))
            }
        }
    }
    cfg.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(Some(cfg))
}

fn adaptation_to_dict<'py>(
    py: Python<'py>,
    cfg: &AdaptationConfig,
    s: &AdaptationState,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let m = s.multipliers();
    d.set_item("stiffness", m.stiffness)?;
    d.set_item("damping", m.damping)?;
    let cov: Vec<[[f64; 2]; 2]> = s
        .covariance
        .iter()
        .map(|c| [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]])
        .collect();
    d.set_item("covariance", cov)?;
    for (k, name) in ["updates", "frozen", "not_excited", "rejected"]
        .iter()
        .enumerate()
    {
        d.set_item(*name, [s.counts[0][k], s.counts[1][k]])?;
    }
    let settings = PyDict::new(py);
    settings.set_item("forgetting_time", cfg.forgetting_time)?;
    settings.set_item("initial_covariance", cfg.initial_covariance)?;
    settings.set_item("max_covariance", cfg.max_covariance)?;
    settings.set_item("bounds", cfg.bounds)?;
    settings.set_item("min_excitation", cfg.min_excitation)?;
    settings.set_item("filter_time", cfg.filter_time)?;
    d.set_item("settings", settings)?;
    Ok(d)
}

/// The path with its curvature branch for the model's segment lengths: the path's own when it
/// has one for them, else solved by continuation (from the existing branch, or from a few
/// curvatures bent the pneumatic way, `q > 0`, keeping the first whose branch has `q > 0` on
/// average).
fn branch_for(path: &TipLoop, length: [f64; 2]) -> PyResult<TipLoop> {
    if let Some(b) = path.branch() {
        let same = (0..2).all(|i| (b.length[i] - length[i]).abs() <= 1e-12 * length[i]);
        if same {
            return Ok(*path);
        }
        let seed = b.curve.eval(0.0).value;
        return path.with_branch(length, seed).map_err(|e| {
            value_error(format!(
                "the loop's curvature branch for the model's lengths: {e}"
            ))
        });
    }
    let mut last = None;
    for t1 in [0.8, 0.4, 1.3] {
        for t2 in [0.8, 0.4, 1.3] {
            let seed = Vector2::new(t1 / length[0], t2 / length[1]);
            match path.with_branch(length, seed) {
                Ok(p)
                    if p.branch()
                        .is_some_and(|b| b.curve.mean.iter().all(|m| *m > 0.0)) =>
                {
                    return Ok(p)
                }
                Ok(_) => {}
                Err(e) => last = Some(e),
            }
        }
    }
    Err(value_error(match last {
        Some(e) => {
            format!("no curvature branch with q > 0 traces this loop ({e}); use reference='tip'")
        }
        None => "no curvature branch with q > 0 traces this loop; use reference='tip'".into(),
    }))
}

/// The paper's two-stage controller (or its robust variant) with its memory.
#[pyclass(module = "cilia._cilia", name = "Controller")]
pub struct PyController {
    pub inner: TrackingController<TipLoop>,
    /// The cilium the path was designed for, if any (kept for `path`).
    cilium: Option<crate::params::CiliumParams>,
    state: Option<TrackingState>,
    last: Option<ControlOutput>,
    law_name: &'static str,
}

impl PyController {
    /// Replaces the memory (after a loop run elsewhere, e.g. on an external plant).
    pub fn set_state(&mut self, state: TrackingState) {
        self.state = Some(state);
    }

    /// Starts (on the first call) and updates the controller.
    fn advance(&mut self, t: f64, q: Vector2<f64>, qd: Vector2<f64>) -> PyResult<ControlOutput> {
        if !t.is_finite() {
            return Err(value_error("t must be finite (s)"));
        }
        let state = match &mut self.state {
            Some(s) => s,
            None => {
                let s = self
                    .inner
                    .start(t, &q, &qd)
                    .map_err(|e| value_error(e.to_string()))?;
                self.state.insert(s)
            }
        };
        let out = self.inner.update(state, t, &q, &qd).map_err(|e| {
            value_error(format!(
                "controller update at t = {t}: {e} (the previous command still applies)"
            ))
        })?;
        self.last = Some(out);
        Ok(out)
    }
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (model, path, law = "paper", *, kp = None, ki = None, kd = None, loop_gain = 1.5,
                        integral_rate = 15.0, derivative_time = 0.0, kappa = 10.0, singular_threshold = 0.02,
                        reference = None, tip_learning = None, adapt = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &Bound<'_, PyDict>,
        path: &PyTipLoop,
        law: &str,
        kp: Option<&Bound<'_, PyAny>>,
        ki: Option<&Bound<'_, PyAny>>,
        kd: Option<&Bound<'_, PyAny>>,
        loop_gain: f64,
        integral_rate: f64,
        derivative_time: f64,
        kappa: f64,
        singular_threshold: f64,
        reference: Option<&str>,
        tip_learning: Option<f64>,
        adapt: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let model = params_from_dict(model)?;
        let adaptation = adaptation_arg(adapt)?;
        if !(kappa.is_finite() && kappa > 0.0) {
            return Err(value_error(format!(
                "kappa must be finite and > 0 (1/s), got {kappa}"
            )));
        }
        if !(singular_threshold.is_finite() && (0.0..1.0).contains(&singular_threshold)) {
            return Err(value_error(format!(
                "singular_threshold must be in [0, 1), got {singular_threshold}"
            )));
        }
        let (law, law_name) = match law {
            "paper" | "computed_torque" => {
                if ki.is_some() {
                    return Err(value_error("ki applies only to law='robust'"));
                }
                let kp = gains(kp, "kp")?.map_or(100.0, |g| g[0]);
                let kd = gains(kd, "kd")?.map_or(100.0, |g| g[0]);
                (
                    PressureLaw::ComputedTorque {
                        kp: check_gain(kp, "kp")?,
                        kd: check_gain(kd, "kd")?,
                    },
                    "paper",
                )
            }
            "robust" | "feedforward_pid" => {
                for (v, n) in [
                    (loop_gain, "loop_gain"),
                    (integral_rate, "integral_rate"),
                    (derivative_time, "derivative_time"),
                ] {
                    check_gain(v, n)?;
                }
                // The defaults of PressureLaw::feedforward_pid: relative to the static gain k/a.
                let static_gain = [
                    model.stiffness[0] / model.area[0],
                    model.stiffness[1] / model.area[1],
                ];
                let kp0 = [loop_gain * static_gain[0], loop_gain * static_gain[1]];
                let ki0 = [kp0[0] * integral_rate, kp0[1] * integral_rate];
                let kp = gains(kp, "kp")?.unwrap_or(kp0);
                let ki = gains(ki, "ki")?.unwrap_or(ki0);
                // `kd = kp·derivative_time` with the kp in use (given or from the loop gain).
                let kd =
                    gains(kd, "kd")?.unwrap_or([kp[0] * derivative_time, kp[1] * derivative_time]);
                for i in 0..2 {
                    check_gain(kp[i], "kp")?;
                    check_gain(ki[i], "ki")?;
                    check_gain(kd[i], "kd")?;
                }
                (PressureLaw::FeedforwardPid { kp, ki, kd }, "robust")
            }
            other => {
                return Err(value_error(format!(
                    "law must be 'paper' or 'robust', not '{other}'"
                )));
            }
        };
        // The paper's law keeps the paper's tip-space reference (eq. 4); the robust law converges
        // in curvature space on the loop's reachable branch (DESIGN.md §10).
        let mode = match reference.unwrap_or(if law_name == "paper" {
            "tip"
        } else {
            "curvature"
        }) {
            "tip" => ReferenceMode::Tip,
            "curvature" => ReferenceMode::Curvature,
            other => {
                return Err(value_error(format!(
                    "reference must be 'tip' or 'curvature', not '{other}'"
                )));
            }
        };
        let clik = ClikConfig {
            mode,
            kappa,
            singular_threshold,
            ..ClikConfig::default()
        };
        let loop_path = if mode == ReferenceMode::Curvature {
            branch_for(&path.inner, model.length)?
        } else {
            path.inner
        };
        // Tip learning corrects the curvature branch: on by default where the reference lives
        // on one (the robust law), off for the paper's law.
        let rate = tip_learning.unwrap_or(if mode == ReferenceMode::Curvature {
            TipLearning::default().rate
        } else {
            0.0
        });
        if !(rate.is_finite() && (0.0..=10.0).contains(&rate)) {
            return Err(value_error(format!(
                "tip_learning must be a rate in [0, 10] (1/cycles; 0 turns it off), got {rate}"
            )));
        }
        if rate > 0.0 && mode != ReferenceMode::Curvature {
            return Err(value_error(
                "tip_learning corrects the curvature branch: it needs reference='curvature'",
            ));
        }
        let learning = (rate > 0.0).then(|| TipLearning {
            rate,
            ..TipLearning::default()
        });
        Ok(Self {
            inner: TrackingController {
                path: loop_path,
                clik,
                model,
                law,
                tip_learning: learning,
                adaptation,
            },
            state: None,
            last: None,
            law_name,
            cilium: path.cilium,
        })
    }

    /// Restarts the controller: the reference starts at `q` at time `t`.
    #[pyo3(signature = (t = 0.0, q = None, qd = None))]
    fn reset(
        &mut self,
        t: f64,
        q: Option<&Bound<'_, PyAny>>,
        qd: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let q = q
            .map(|o| pair_arg(o, "q"))
            .transpose()?
            .unwrap_or_else(Vector2::zeros);
        let qd = qd
            .map(|o| pair_arg(o, "qd"))
            .transpose()?
            .unwrap_or_else(Vector2::zeros);
        if !t.is_finite() {
            return Err(value_error("t must be finite (s)"));
        }
        self.state = Some(
            self.inner
                .start(t, &q, &qd)
                .map_err(|e| value_error(e.to_string()))?,
        );
        self.last = None;
        Ok(())
    }

    /// One update with measured `q`, `qd` at time `t`; returns the saturated pressures (Pa) as a
    /// `(2,)` array. The first call (or the first after `reset()`) starts the reference at `q`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let out = self.advance(t, pair_arg(q, "q")?, pair_arg(qd, "qd")?)?;
        Ok(PyArray1::from_slice(
            py,
            &[out.pressure[0], out.pressure[1]],
        ))
    }

    /// [`step`] with scalars in and a tuple out: the lowest-overhead call for tight loops.
    fn step_values(
        &mut self,
        t: f64,
        q1: f64,
        q2: f64,
        qd1: f64,
        qd2: f64,
    ) -> PyResult<(f64, f64)> {
        let (q, qd) = (Vector2::new(q1, q2), Vector2::new(qd1, qd2));
        if !(q.iter().chain(qd.iter()).all(|v| v.is_finite())) {
            return Err(value_error(
                "q1, q2, qd1, qd2 must be finite (no NaN or inf)",
            ));
        }
        let out = self.advance(t, q, qd)?;
        Ok((out.pressure[0], out.pressure[1]))
    }

    /// The last update's details as a dict (`pressure`, `unsaturated`, `saturated`, `q_ref`,
    /// `qd_ref`, `qdd_ref`, `tip_ref`, `condition`, `damping`, and with adaptation
    /// `stiffness_scale`, `damping_scale`), or `None` before the first.
    #[getter]
    fn last<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(o) = self.last else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("pressure", [o.pressure[0], o.pressure[1]])?;
        d.set_item("unsaturated", [o.unsaturated[0], o.unsaturated[1]])?;
        d.set_item("saturated", o.saturated)?;
        if let Some(r) = o.reference {
            d.set_item("q_ref", [r.q[0], r.q[1]])?;
            d.set_item("qd_ref", [r.qd[0], r.qd[1]])?;
            d.set_item("qdd_ref", [r.qdd[0], r.qdd[1]])?;
            if let Some(tip) = self
                .state
                .and_then(|s| self.inner.desired_tip(s.reference.t))
            {
                d.set_item("tip_ref", [tip[0], tip[1]])?;
            }
            d.set_item("condition", r.condition())?;
            d.set_item("damping", r.damping)?;
        }
        if let Some(m) = o.adaptation {
            d.set_item("stiffness_scale", m.stiffness)?;
            d.set_item("damping_scale", m.damping)?;
        }
        Ok(Some(d))
    }

    /// The adaptation's multipliers, covariances, update counts and settings (dict), or `None`
    /// for a controller that does not adapt. Before the first update: the initial values.
    #[getter]
    fn adaptation<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(cfg) = self.inner.adaptation else {
            return Ok(None);
        };
        let state = match self.state.and_then(|s| s.adaptation) {
            Some(s) => s,
            None => cfg.start().map_err(|e| value_error(e.to_string()))?,
        };
        adaptation_to_dict(py, &cfg, &state).map(Some)
    }

    /// The controller's model parameters (dict).
    #[getter]
    fn model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        params_to_dict(py, &self.inner.model)
    }

    /// The desired loop.
    #[getter]
    fn path(&self) -> PyTipLoop {
        PyTipLoop {
            inner: self.inner.path,
            cilium: self.cilium,
        }
    }

    /// Learns from a tip measured at time `t` (m): the branch correction of tip learning (no-op
    /// when it is off, before the first update, or while a valve is saturated).
    fn learn_tip(&mut self, t: f64, tip: &Bound<'_, PyAny>) -> PyResult<()> {
        let measured = pair_arg(tip, "tip")?;
        let inner = self.inner;
        if let Some(state) = self.state.as_mut() {
            inner
                .learn_tip(state, t, &measured)
                .map_err(|e| value_error(format!("learn_tip at t = {t}: {e}")))?;
        }
        Ok(())
    }

    /// The learned branch correction: `{'cos': [[dq1, dq2], ...], 'sin': [...]}` (1/m), or
    /// `None` without tip learning or before the first update.
    #[getter]
    fn tip_correction<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let (Some(learning), Some(state)) = (self.inner.tip_learning, self.state.as_ref()) else {
            return Ok(None);
        };
        let n = learning.harmonics + 1;
        let d = PyDict::new(py);
        let c = &state.correction;
        d.set_item(
            "cos",
            c.cos[..n].iter().map(|v| [v[0], v[1]]).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "sin",
            c.sin[..n].iter().map(|v| [v[0], v[1]]).collect::<Vec<_>>(),
        )?;
        Ok(Some(d))
    }

    /// The longest interval between two updates that the reference integrates (s).
    #[getter]
    fn max_interval(&self) -> f64 {
        self.inner.clik.max_interval()
    }

    /// `'paper'` or `'robust'`.
    #[getter]
    fn law(&self) -> &'static str {
        self.law_name
    }

    /// The pressure-law gains as a dict.
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        match self.inner.law {
            PressureLaw::ComputedTorque { kp, kd } => {
                d.set_item("kp", kp)?;
                d.set_item("kd", kd)?;
            }
            PressureLaw::FeedforwardPid { kp, ki, kd } => {
                d.set_item("kp", kp)?;
                d.set_item("ki", ki)?;
                d.set_item("kd", kd)?;
            }
        }
        d.set_item("kappa", self.inner.clik.kappa)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Controller(law='{}', kappa={}, adapt={}, path={})",
            self.law_name,
            self.inner.clik.kappa,
            if self.inner.adaptation.is_some() {
                "True"
            } else {
                "False"
            },
            PyTipLoop::new(self.inner.path).__repr__()
        )
    }
}
