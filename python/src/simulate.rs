//! `Model.simulate`: the options of `feedlin simulate` as keyword arguments, turned into a `feedlin::sim::Config` by the same
//! library calls in the same order as the command line (src/cli/simulate.rs), run with the GIL released, and returned as numpy
//! arrays plus the summary dict (the CLI's one-line JSON summary, parsed).

use crate::errors::FeedlinError;
use feedlin::sim::{
    simulate, Case, Config, ControllerKind, Integrator, LimitsMethod, ReferenceKind,
};
use feedlin::Model;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The keyword arguments of `simulate`, one per flag of `feedlin simulate` (None: the model's default, as when the flag is left out).
pub struct Options {
    pub case: u8,
    pub reference: String,
    pub integral: bool,
    pub from_rest: bool,
    pub controller: String,
    pub wc: Option<Vec<f64>>,
    pub inner_gain: Option<f64>,
    pub filter_tau: Option<f64>,
    pub dt: Option<f64>,
    pub integrator: String,
    pub t_end: Option<f64>,
    pub initial: Vec<(String, f64)>,
    pub target: Vec<(String, f64)>,
    pub params: Vec<(String, f64)>,
    pub model_error: Option<f64>,
    pub sample_rate: Option<f64>,
    pub limits: bool,
    pub limits_method: String,
    pub filter_wn: Option<f64>,
    pub filter_zeta: Option<f64>,
    /// `--kernels`: "table" (the function table) or "fused" (the typed fused kernels where the model has them).
    pub kernels: String,
    /// `--estimator`: None or "ekf", with `--measurement-rate`, `--noise-seed` and `--initial-estimate`.
    pub estimator: Option<String>,
    pub measurement_rate: Option<f64>,
    pub noise_seed: Option<u64>,
    pub initial_estimate: Vec<(String, f64)>,
}

fn bad(msg: String) -> PyErr {
    PyValueError::new_err(msg)
}

// The ranges of `feedlin simulate`'s numeric flags: the command line's own (python/tests/test_simulate_ranges.py runs the binary on
// both sides of every bound).
use feedlin::cli::values as range;

/// A keyword argument of `--dt`, `--t-end`, `--c`, ...: finite, above zero and at most `hi`.
fn positive_up_to(what: &str, v: Option<f64>, hi: f64) -> PyResult<Option<f64>> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(bad(format!(
            "{what} must be a positive finite number, not {x:?}"
        ))),
        Some(x) if x > hi => Err(bad(format!(
            "{what} = {x:?} is above {hi:e}, the largest value accepted"
        ))),
        _ => Ok(v),
    }
}

fn positive(what: &str, v: Option<f64>) -> PyResult<Option<f64>> {
    positive_up_to(what, v, f64::INFINITY)
}

/// `filter_tau` (`--filter-tau`): a time constant in [1e-6, 1e3] s.
fn time_constant(what: &str, v: Option<f64>) -> PyResult<Option<f64>> {
    let (lo, hi) = range::FILTER_TAU_RANGE;
    match positive(what, v)? {
        Some(x) if !(lo..=hi).contains(&x) => Err(bad(format!(
            "{what} = {x:?} is outside the range of time constants, [{lo:e}, {hi:e}] s"
        ))),
        v => Ok(v),
    }
}

const STATE_LIMIT_WHY: &str = ", the absolute state limit at which a run counts as diverged";

/// `NAME: VALUE` pairs of `initial`, `target` or `params`: finite and of magnitude at most `max`.
fn bounded(what: &str, list: &[(String, f64)], max: f64, why: &str) -> PyResult<()> {
    for (n, v) in list {
        if !v.is_finite() {
            return Err(bad(format!("{what}: `{n}` = {v} is not finite")));
        }
        if v.abs() > max {
            return Err(bad(format!(
                "{what}: `{n}` = {v:?}: the magnitude must be at most {max:e}{why}"
            )));
        }
    }
    Ok(())
}

/// The run's configuration: what `feedlin simulate` builds from the same flags (src/cli/simulate.rs `config`), step for step.
pub fn config(model: &dyn Model, o: &Options) -> PyResult<Config> {
    let info = model.info();
    let case = Case::try_from(o.case).map_err(bad)?;
    if let Some(why) = case.unsupported(info) {
        return Err(bad(why));
    }
    let mut cfg = Config::new(model, case);
    cfg.from_rest = o.from_rest;
    cfg.controller = match o.controller.as_str() {
        "lsdp" => ControllerKind::Lsdp,
        "lqr" => ControllerKind::Lqr,
        "place" => ControllerKind::Place,
        other => {
            return Err(bad(format!(
                "controller must be \"lsdp\", \"lqr\" or \"place\", not {other:?}"
            )))
        }
    };
    cfg.integrator = match o.integrator.as_str() {
        "rk4" => Integrator::Rk4,
        // The tolerance of `--integrator dp45`.
        "dp45" => Integrator::Dp45 { rtol: 1e-8 },
        other => {
            return Err(bad(format!(
                "integrator must be \"rk4\" or \"dp45\", not {other:?}"
            )))
        }
    };
    if let Some(wc) = &o.wc {
        if wc.len() != info.output_names.len() {
            return Err(bad(format!(
                "wc needs one crossover per output: {} values for {} ({})",
                info.output_names.len(),
                info.name,
                info.output_names.join(", ")
            )));
        }
        for w in wc {
            positive_up_to("wc", Some(*w), range::MAX_CROSSOVER)?;
        }
        cfg.wc = Some(wc.clone());
    }
    cfg.inner_gain = positive_up_to("c", o.inner_gain, range::MAX_RATE)?.unwrap_or(cfg.inner_gain);
    cfg.filter_tau = time_constant("filter_tau", o.filter_tau)?.unwrap_or(cfg.filter_tau);
    cfg.dt = positive("dt", o.dt)?.unwrap_or(cfg.dt);
    cfg.t_end = positive("t_end", o.t_end)?.unwrap_or(cfg.t_end);
    bounded("params", &o.params, range::MAX_PARAM, "")?;
    for (n, v) in &o.params {
        cfg.set_param(model, n, *v).map_err(|_| {
            pyo3::exceptions::PyKeyError::new_err(format!(
                "params: model {} has no parameter `{n}` (parameters: {})",
                info.name,
                info.param_names.join(", ")
            ))
        })?;
    }
    if let Some(pct) = o.model_error {
        if !(pct.is_finite() && pct > -100.0 && pct <= range::MAX_MODEL_ERROR) {
            return Err(bad(format!(
                "model_error must be above -100 and at most {} (percent; the controller's parameters become the plant's times 1 + model_error/100), not {pct:?}",
                range::MAX_MODEL_ERROR
            )));
        }
        cfg.model_error(pct);
    }
    bounded("initial", &o.initial, range::STATE_LIMIT, STATE_LIMIT_WHY)?;
    for (n, v) in &o.initial {
        cfg.set_initial(model, n, *v)
            .map_err(|e| bad(format!("initial: {e}")))?;
    }
    bounded("target", &o.target, range::STATE_LIMIT, STATE_LIMIT_WHY)?;
    for (n, v) in &o.target {
        cfg.set_target(model, n, *v)
            .map_err(|e| bad(format!("target: {e}")))?;
    }
    cfg.reference = o.reference.parse::<ReferenceKind>().map_err(bad)?;
    cfg.integral = o.integral;
    cfg.sample_rate = positive("sample_rate", o.sample_rate)?;
    if o.limits {
        cfg.spec_limits(model);
    }
    // `--limits-method`, `--filter-wn` and `--filter-zeta` need `--limits` on the command line (clap's `requires`).
    if !o.limits
        && (o.limits_method != "filter" || o.filter_wn.is_some() || o.filter_zeta.is_some())
    {
        return Err(bad(
            "limits_method, filter_wn and filter_zeta need limits=True".into(),
        ));
    }
    cfg.limits_method = match o.limits_method.as_str() {
        "filter" => LimitsMethod::Filter,
        "saturate" => LimitsMethod::Saturate,
        other => {
            return Err(bad(format!(
                "limits_method must be \"filter\" or \"saturate\", not {other:?}"
            )))
        }
    };
    cfg.fused = match o.kernels.as_str() {
        "table" => false,
        "fused" => true,
        other => {
            return Err(bad(format!(
                "kernels must be \"table\" or \"fused\", not {other:?}"
            )))
        }
    };
    cfg.command_filter.wn =
        positive_up_to("filter_wn", o.filter_wn, range::MAX_RATE)?.unwrap_or(cfg.command_filter.wn);
    cfg.command_filter.zeta = positive_up_to("filter_zeta", o.filter_zeta, range::MAX_ZETA)?
        .unwrap_or(cfg.command_filter.zeta);
    if feedlin::sim::closed::Closed::filtered(&cfg) && cfg.sample_rate.is_some() {
        return Err(bad(
            "sample_rate: the command filter (Case 3 under limits) runs in continuous time only; drop sample_rate or use limits_method=\"saturate\"".into(),
        ));
    }
    match o.estimator.as_deref() {
        None => {
            if o.measurement_rate.is_some()
                || o.noise_seed.is_some()
                || !o.initial_estimate.is_empty()
            {
                return Err(bad(
                    "measurement_rate, noise_seed and initial_estimate need estimator=\"ekf\""
                        .into(),
                ));
            }
        }
        Some("ekf") => feedlin::sim::estimated::configure(
            model,
            &mut cfg,
            o.sample_rate,
            o.measurement_rate,
            o.noise_seed,
            &o.initial_estimate,
        )
        .map_err(|e| bad(format!("{}: {}", e.option.keyword(), e.message)))?,
        Some(other) => {
            return Err(bad(format!(
                "estimator must be \"ekf\" or None, not {other:?}"
            )))
        }
    }
    check_limits(&cfg)?;
    Ok(cfg)
}

/// The command line's limits on a run kept in memory, in its order (src/cli/simulate.rs `check_limits`, private to the CLI;
/// only MAX_STEPS and MAX_SAMPLES are exported).
fn check_limits(cfg: &Config) -> PyResult<()> {
    use feedlin::cli::{MAX_SAMPLES, MAX_STEPS};
    if cfg.integrator == Integrator::Rk4 && cfg.t_end / cfg.dt > MAX_STEPS {
        return Err(bad(format!(
            "t_end {:?} / dt {:?} is {:.3e} steps, more than the limit of {MAX_STEPS:e}: raise dt or lower t_end",
            cfg.t_end,
            cfg.dt,
            cfg.t_end / cfg.dt
        )));
    }
    if cfg.integrator == Integrator::Rk4 && cfg.dt > cfg.output_dt {
        return Err(bad(format!(
            "dt {:?} is longer than the {} s output grid: the step must be at most {} s",
            cfg.dt, cfg.output_dt, cfg.output_dt
        )));
    }
    if let Some(rate) = cfg.sample_rate {
        // The sampled loop takes at least one RK4 step per control period, so its count is bounded like the step count.
        let updates = cfg.t_end * rate;
        if updates > MAX_STEPS {
            return Err(bad(format!(
                "sample_rate {rate:?} Hz over t_end {:?} s is {updates:.3e} control updates, more than the limit of {MAX_STEPS:e}: at most {:?} Hz",
                cfg.t_end,
                MAX_STEPS / cfg.t_end
            )));
        }
        if 1.0 / rate > cfg.t_end {
            return Err(bad(format!(
                "sample_rate {rate:?} Hz: the sample period {:?} s is longer than the run (t_end {:?} s): at least {:?} Hz",
                1.0 / rate,
                cfg.t_end,
                1.0 / cfg.t_end
            )));
        }
    }
    if cfg.t_end / cfg.output_dt > MAX_SAMPLES {
        return Err(bad(format!(
            "t_end {:?} s gives {:.3e} output samples (every {} s), more than the limit of {MAX_SAMPLES:e}: lower t_end to at most {} s",
            cfg.t_end,
            cfg.t_end / cfg.output_dt,
            cfg.output_dt,
            MAX_SAMPLES * cfg.output_dt
        )));
    }
    Ok(())
}

/// JSON text as Python objects (the json module parses exactly what serde_json printed, so the numbers are the CLI's).
pub fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// Samples as a (T, width) array; `width` is used when there are no samples.
fn matrix<'py>(
    py: Python<'py>,
    rows: &[Vec<f64>],
    width: usize,
    what: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let w = rows.first().map_or(width, Vec::len);
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    let a = Array2::from_shape_vec((rows.len(), w), flat)
        .map_err(|e| FeedlinError::new_err(format!("{what}: rows of unequal length ({e})")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// Runs the case and returns `{"t", "y", "x", "xa", "u", "ua", "yd", "y_des", "y_ref", "x0", "xa0", "warnings", "summary"}`.
pub fn run<'py>(
    py: Python<'py>,
    model: &'static dyn Model,
    o: &Options,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = config(model, o)?;
    let mut r = py
        .detach(|| simulate(model, &cfg))
        .map_err(FeedlinError::new_err)?;
    if r.summary.diverged && r.t.is_empty() {
        // As `feedlin simulate` does (src/cli/simulate.rs `run_case`): stopped before the first sample, the summary's final error
        // is the start's, no measurement of the run (and 0 when the start is non-finite); None says there is none.
        r.summary.final_error = f64::NAN;
    }
    let info = model.info();
    let act = cfg.case.uses_actuators();
    let (na, nua) = if act {
        (
            info.actuator_state_names.len(),
            info.actuator_input_names.len(),
        )
    } else {
        (0, 0)
    };
    let nyd = if cfg.case == Case::TwoStage {
        info.actuator_output_names.len()
    } else {
        0
    };
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &r.t))?;
    d.set_item("y", matrix(py, &r.y, info.output_names.len(), "y")?)?;
    d.set_item("x", matrix(py, &r.x, info.state_names.len(), "x")?)?;
    d.set_item("xa", matrix(py, &r.xa, na, "xa")?)?;
    d.set_item("u", matrix(py, &r.u, info.input_names.len(), "u")?)?;
    d.set_item("ua", matrix(py, &r.ua, nua, "ua")?)?;
    d.set_item("yd", matrix(py, &r.yd, nyd, "yd")?)?;
    d.set_item(
        "y_des",
        matrix(py, &r.y_des, info.output_names.len(), "y_des")?,
    )?;
    d.set_item("y_ref", PyArray1::from_slice(py, &r.y_ref))?;
    d.set_item("x0", PyArray1::from_slice(py, &r.scenario.x0))?;
    d.set_item("xa0", PyArray1::from_slice(py, &r.scenario.xa0))?;
    d.set_item("warnings", r.scenario.warnings.clone())?;
    d.set_item("summary", json_to_py(py, &r.summary.json().to_string())?)?;
    // Runs on the estimate: the filter's estimate and its standard deviations on the output grid ("x_hat", "x_sd").
    if let Some(tr) = &r.estimate {
        d.set_item(
            "x_hat",
            matrix(py, &tr.x_hat, info.state_names.len(), "x_hat")?,
        )?;
        d.set_item("x_sd", matrix(py, &tr.sd, info.state_names.len(), "x_sd")?)?;
    }
    Ok(d)
}
