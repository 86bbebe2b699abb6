//! Runs closed on the estimate (`simulate --estimator ekf`): the spec's sensors sample the true plant at the measurement rate with
//! their noise, an extended Kalman filter ([`crate::estimate::Ekf`] over the generated `meas`, `meas_jacobian`, `xdot_jacobian`)
//! fuses them, and the whole controller (outer law, u', inner loop) runs at each measurement on the estimate, its commands held
//! until the next one, while the plant is integrated in continuous time with the spec's process noise on its rates.
//!
//! - Actuator states are the controller's own (commanded motor speeds and servo angles, ESC and servo telemetry) and are not estimated:
//!   the filter estimates the plant state x, with the plant input u = drive(x_a) (Case 1: the law's u) held over each integration step.
//! - Process noise: white noise of intensity q_i (the state's rate unit per sqrt(Hz)) on the rate of state i, applied to the plant as
//!   an increment q_i sqrt(h) N(0, 1) after each integration step h (Euler-Maruyama for the noise, RK4 for the drift); the filter's
//!   spectral density is Q = diag(q_i^2). Measurement noise: sd_m N(0, 1) per sample. Both are drawn from `--noise-seed`, from
//!   separate streams, so a run is reproduced exactly by its seed.
//! - The filter runs on the controller's parameters (what the controller believes), starts at the true initial state with
//!   `--initial-estimate` applied, and with P0 = diag(max(0.1, |x0_hat - x0|)^2) in the states' units; a campaign draws
//!   x0_hat - x0 ~ N(0, P0) per run ([`EstimatorConfig::draw_initial`]), so its NEES tests the filter and not the prior.
//! - Statistics are taken after each measurement update: the estimation error's RMS per state, NEES = e^T P^-1 e (chi-square with n
//!   degrees of freedom for a consistent filter) and NIS = nu^T S^-1 nu (chi-square with m).

use super::closed::{Closed, Stop};
use super::sampled::{Early, Recorder};
use crate::estimate::{Ekf, ModelEkf};
use feedlin_model::{Args, Function, Model, Rng};
use nalgebra::DMatrix;

/// Measurement rate of `--estimator ekf` without `--measurement-rate` [Hz]: an IMU-rate loop.
pub const DEFAULT_RATE: f64 = 200.0;
/// Prior standard deviation of a state whose initial estimate is exact, in its unit.
pub const PRIOR_SD: f64 = 0.1;

/// `--estimator ekf` and its options.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimatorConfig {
    /// Measurement (and controller) rate [Hz].
    pub rate: f64,
    /// Seed of the process and measurement noise (and of the drawn initial estimate).
    pub noise_seed: u64,
    /// `--initial-estimate STATE=VALUE`: (index in `[states]` order, value) over the true initial state.
    pub initial_estimate: Vec<(usize, f64)>,
    /// Draw the initial estimate error from N(0, P0) (campaigns).
    pub draw_initial: bool,
}

impl EstimatorConfig {
    pub fn new(rate: f64, noise_seed: u64) -> EstimatorConfig {
        EstimatorConfig {
            rate,
            noise_seed,
            initial_estimate: vec![],
            draw_initial: false,
        }
    }

    /// The record of the options (the run record's `"estimator"`).
    pub fn json(&self, model: &dyn Model) -> serde_json::Value {
        let names = model.info().state_names;
        serde_json::json!({
            "kind": "ekf",
            "measurement_rate_hz": self.rate,
            "noise_seed": self.noise_seed,
            "initial_estimate": self.initial_estimate.iter().map(|&(i, v)| (names[i].to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "draw_initial": self.draw_initial,
        })
    }
}

/// The option an estimator refusal is about, so the command line names its flag and Python its keyword.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refused {
    /// The model itself (no `[measurements]`).
    Model,
    SampleRate,
    MeasurementRate,
    InitialEstimate,
}

impl Refused {
    /// The command-line flag.
    pub fn flag(self) -> &'static str {
        match self {
            Refused::Model => "--estimator",
            Refused::SampleRate => "--sample-rate",
            Refused::MeasurementRate => "--measurement-rate",
            Refused::InitialEstimate => "--initial-estimate",
        }
    }

    /// The Python keyword.
    pub fn keyword(self) -> &'static str {
        match self {
            Refused::Model => "estimator",
            Refused::SampleRate => "sample_rate",
            Refused::MeasurementRate => "measurement_rate",
            Refused::InitialEstimate => "initial_estimate",
        }
    }
}

/// Why [`configure`] refused: the option and the message.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    pub option: Refused,
    pub message: String,
}

impl Refusal {
    fn of(option: Refused, message: String) -> Refusal {
        Refusal { option, message }
    }
}

/// Sets `cfg` to run on the estimate (`--estimator ekf`, Python's `estimator="ekf"`): the controller sampled at the measurement
/// rate (`rate`, default [`DEFAULT_RATE`]). Refuses a model without `[measurements]`, a controller `sample_rate` of its own (it runs
/// at each measurement), a rate above 1e5 Hz or faster than the integration step, and an initial estimate of an unknown state.
pub fn configure(
    model: &dyn Model,
    cfg: &mut super::Config,
    sample_rate: Option<f64>,
    rate: Option<f64>,
    noise_seed: Option<u64>,
    initial_estimate: &[(String, f64)],
) -> Result<(), Refusal> {
    let info = model.info();
    if model.estimation().is_none() {
        return Err(Refusal::of(Refused::Model, format!(
            "model {} declares no [measurements], so it has no estimator (add `[measurements]` NAME = {{ expr = \"EXPR\", sd = SD }} to its spec)",
            info.name
        )));
    }
    if sample_rate.is_some() {
        return Err(Refusal::of(
            Refused::SampleRate,
            "the controller runs at each measurement: set its rate with the measurement rate, not the sample rate".into(),
        ));
    }
    let rate = rate.unwrap_or(DEFAULT_RATE);
    if !(rate > 0.0 && rate <= 1e5) {
        return Err(Refusal::of(
            Refused::MeasurementRate,
            format!("measurement rate {rate} Hz must be in (0, 1e5]"),
        ));
    }
    if 1.0 / rate < cfg.dt * (1.0 - 1e-9) {
        return Err(Refusal::of(Refused::MeasurementRate, format!(
            "measurement rate {rate} Hz: the measurement period {} s is shorter than the integration step dt = {} s: at most {} Hz",
            1.0 / rate,
            cfg.dt,
            1.0 / cfg.dt
        )));
    }
    let mut est = EstimatorConfig::new(rate, noise_seed.unwrap_or(1));
    for (name, v) in initial_estimate {
        let i = info
            .state_names
            .iter()
            .position(|s| s == name)
            .ok_or_else(|| {
                Refusal::of(
                    Refused::InitialEstimate,
                    format!(
                        "initial estimate: model {} has no state `{name}` (states: {})",
                        info.name,
                        info.state_names.join(", ")
                    ),
                )
            })?;
        if !(v.is_finite() && v.abs() <= 1e4) {
            return Err(Refusal::of(
                Refused::InitialEstimate,
                format!("initial estimate {name} = {v}: must be finite, at most 1e4 in magnitude"),
            ));
        }
        est.initial_estimate.retain(|(j, _)| *j != i);
        est.initial_estimate.push((i, *v));
    }
    cfg.sample_rate = Some(rate);
    cfg.estimator = Some(est);
    Ok(())
}

/// What a run's filter did, on the output grid and in total.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// The output times, the estimate and sqrt(diag P) there (one row per output sample, as [`super::Run::t`]).
    pub x_hat: Vec<Vec<f64>>,
    pub sd: Vec<Vec<f64>>,
    /// NEES after each update, with its time (campaigns average these over runs).
    pub nees: Vec<f64>,
}

/// The summary's `"estimation"`.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimationSummary {
    /// Per state (by name), the RMS of x_hat - x after the updates.
    pub rms_error: Vec<(String, f64)>,
    pub nees_mean: f64,
    pub nis_mean: f64,
    pub states: usize,
    pub measurements: usize,
    pub updates: usize,
    pub measurement_rate_hz: f64,
    pub noise_seed: u64,
}

impl EstimationSummary {
    pub fn json(&self) -> serde_json::Value {
        let num = |v: f64| {
            if v.is_finite() {
                serde_json::json!(v)
            } else {
                serde_json::Value::Null
            }
        };
        serde_json::json!({
            "rms_error": self.rms_error.iter().map(|(n, v)| (n.clone(), num(*v))).collect::<serde_json::Map<_, _>>(),
            "nees_mean": num(self.nees_mean),
            "nis_mean": num(self.nis_mean),
            "states": self.states,
            "measurements": self.measurements,
            "updates": self.updates,
            "measurement_rate_hz": self.measurement_rate_hz,
            "noise_seed": self.noise_seed,
        })
    }
}

/// A standard normal draw (Box-Muller on the toolkit's generator).
fn normal(rng: &mut Rng) -> f64 {
    let u1 = rng.uniform().max(f64::MIN_POSITIVE);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Independent streams of one seed (splitmix-style offsets).
fn stream(seed: u64, k: u64) -> Rng {
    Rng(super::montecarlo::mix(
        seed ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15),
    ))
}

/// The filter's parts a run needs besides the [`Ekf`].
struct Sensors {
    meas: usize,
    sd: Vec<f64>,
    r: DMatrix<f64>,
    q: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    rng_meas: Rng,
    rng_proc: Rng,
}

/// Running sums of the statistics.
#[derive(Default)]
struct Sums {
    sq: Vec<f64>,
    nees: f64,
    nis: f64,
    updates: usize,
    series: Vec<f64>,
}

/// Runs `cl` from `s0` on the estimate; `record(t, s)` on the output grid (true state). Returns how the run ended, the filter's trace
/// and its summary (None when it stopped before the first update).
pub fn run(
    cl: &Closed<'_>,
    s0: &[f64],
    est: &EstimatorConfig,
    record: &mut Recorder<'_>,
) -> Result<(Early, Trace, Option<EstimationSummary>), String> {
    let (cfg, model) = (cl.cfg, cl.m);
    let info = model.info();
    let spec = model.estimation().ok_or_else(|| {
        format!(
            "model {} declares no [measurements]: it has no estimator",
            info.name
        )
    })?;
    if !(est.rate > 0.0 && est.rate.is_finite()) {
        return Err(format!("measurement rate {} must be positive", est.rate));
    }
    let n = cl.n;
    let ts = 1.0 / est.rate;
    let mut s = s0.to_vec();
    let len = n + if cl.uses_actuators() { cl.na } else { 0 };
    // The initial estimate and its prior.
    let mut x_hat = s0[..n].to_vec();
    for &(i, v) in &est.initial_estimate {
        x_hat[i] = v;
    }
    let sd0: Vec<f64> = (0..n)
        .map(|i| PRIOR_SD.max((x_hat[i] - s0[i]).abs()))
        .collect();
    if est.draw_initial {
        let mut r = stream(est.noise_seed, 3);
        for i in 0..n {
            x_hat[i] += sd0[i] * normal(&mut r);
        }
    }
    let p0 = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        n,
        sd0.iter().map(|s| s * s),
    ));
    let mut q = vec![0.0; n];
    for &(i, qi) in spec.process_noise {
        q[i] = qi;
    }
    let qm = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        n,
        q.iter().map(|v| v * v),
    ));
    let filter_model = ModelEkf::new(model, &cfg.ctrl_params)?;
    let mut ekf = Ekf::new(filter_model, &x_hat, &p0, &qm).map_err(|e| e.to_string())?;
    let m = spec.measurements.len();
    let sd: Vec<f64> = spec.measurements.iter().map(|s| s.sd).collect();
    let mut sen = Sensors {
        meas: info
            .index(Function::Meas)
            .ok_or("the model has no generated `meas`")?,
        r: DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            m,
            sd.iter().map(|s| s * s),
        )),
        sd,
        q,
        y: vec![0.0; m],
        u: vec![0.0; info.input_names.len()],
        rng_meas: stream(est.noise_seed, 1),
        rng_proc: stream(est.noise_seed, 2),
    };
    let mut sums = Sums {
        sq: vec![0.0; n],
        ..Default::default()
    };
    let mut trace = Trace::default();
    let mut s_hat = s.clone();
    let off_k = cl.off_k();
    let mut stepper = super::sampled::Stepper::new(s.len());
    let n_out = (cfg.t_end / cfg.output_dt + 1e-9).floor() as usize;
    let out_time = |j: usize| j as f64 * cfg.output_dt;
    let mut next_out = 0;
    let is_out = |j: usize, t: f64| j <= n_out && (out_time(j) - t).abs() < 1e-9;
    let early = 'run: {
        for k in 0.. {
            let tk = k as f64 * ts;
            if let Err(e) = update(cl, &mut ekf, &mut sen, &mut sums, &s[..n]) {
                break 'run Some((tk, e));
            }
            // The whole controller on the estimate: the plant part of its state is x_hat, the rest (actuators, controller, filters) its own.
            s_hat.copy_from_slice(&s);
            s_hat[..n].copy_from_slice(ekf.x().as_slice());
            {
                let mut b = cl.buf.borrow_mut();
                if let Err(e) = cl.control(tk, &s_hat, &mut b) {
                    break 'run Some((tk, e));
                }
                cl.discrete_update(&mut s_hat, ts, &mut b);
            }
            s[off_k..].copy_from_slice(&s_hat[off_k..]);
            if is_out(next_out, tk) {
                if let Err(e) = record(tk, &s) {
                    break 'run Some((tk, e));
                }
                push(&mut trace, &ekf);
                next_out += 1;
            }
            let t_next = ((k + 1) as f64 * ts).min(cfg.t_end);
            let mut ta = tk;
            while ta < t_next - 1e-12 {
                let stop_at = if next_out <= n_out && out_time(next_out) < t_next - 1e-9 {
                    out_time(next_out)
                } else {
                    t_next
                };
                let steps = (((stop_at - ta) / cfg.dt) - 1e-9).ceil().max(1.0) as usize;
                let h = (stop_at - ta) / steps as f64;
                for j in 0..steps {
                    let t = ta + j as f64 * h;
                    if let Err(e) = step(cl, &mut stepper, &mut ekf, &mut sen, &mut s[..len], t, h)
                    {
                        break 'run Some((t, e));
                    }
                }
                if is_out(next_out, stop_at) {
                    if let Err(e) = record(stop_at, &s) {
                        break 'run Some((stop_at, e));
                    }
                    push(&mut trace, &ekf);
                    next_out += 1;
                }
                ta = stop_at;
            }
            if t_next >= cfg.t_end - 1e-12 {
                break;
            }
        }
        None
    };
    let summary = (sums.updates > 0).then(|| {
        let k = sums.updates as f64;
        EstimationSummary {
            rms_error: info
                .state_names
                .iter()
                .zip(&sums.sq)
                .map(|(nm, s)| (nm.to_string(), (s / k).sqrt()))
                .collect(),
            nees_mean: sums.nees / k,
            nis_mean: sums.nis / k,
            states: n,
            measurements: m,
            updates: sums.updates,
            measurement_rate_hz: est.rate,
            noise_seed: est.noise_seed,
        }
    });
    trace.nees = std::mem::take(&mut sums.series);
    Ok((early, trace, summary))
}

fn push(trace: &mut Trace, ekf: &Ekf<ModelEkf<'_>>) {
    trace.x_hat.push(ekf.x().iter().copied().collect());
    let p = ekf.p();
    trace
        .sd
        .push((0..p.nrows()).map(|i| p[(i, i)].max(0.0).sqrt()).collect());
}

/// One measurement of the true state `x` fused into the filter, and the statistics after it.
fn update(
    cl: &Closed<'_>,
    ekf: &mut Ekf<ModelEkf<'_>>,
    sen: &mut Sensors,
    sums: &mut Sums,
    x: &[f64],
) -> Result<(), Stop> {
    let a = Args {
        x,
        p: &cl.cfg.plant_params,
        ..Default::default()
    };
    cl.m.call(sen.meas, &a, &mut sen.y)
        .map_err(|e| Stop::Singular(format!("meas: {e}")))?;
    for (y, sd) in sen.y.iter_mut().zip(&sen.sd) {
        *y += sd * normal(&mut sen.rng_meas);
    }
    let nis = ekf
        .update(&sen.y, &sen.r)
        .map_err(|e| Stop::Diverged(e.to_string()))?
        .nis;
    let nees = ekf.nees(x).map_err(|e| Stop::Diverged(e.to_string()))?;
    for (i, sq) in sums.sq.iter_mut().enumerate() {
        let e = ekf.x()[i] - x[i];
        *sq += e * e;
    }
    sums.nees += nees;
    sums.series.push(nees);
    sums.nis += nis;
    sums.updates += 1;
    Ok(())
}

/// One integration step h of the plant with the held commands and its process noise, and the filter's prediction over it with
/// the plant input at the step's start.
fn step(
    cl: &Closed<'_>,
    stepper: &mut super::sampled::Stepper,
    ekf: &mut Ekf<ModelEkf<'_>>,
    sen: &mut Sensors,
    s: &mut [f64],
    t: f64,
    h: f64,
) -> Result<(), Stop> {
    {
        let mut b = cl.buf.borrow_mut();
        cl.measure(t, s, &mut b)?;
        sen.u.copy_from_slice(&b.u);
    }
    stepper.advance(cl, s, t, t + h, h).map_err(|(_, e)| e)?;
    let sq = h.sqrt();
    for (x, q) in s.iter_mut().zip(&sen.q) {
        if *q > 0.0 {
            *x += q * sq * normal(&mut sen.rng_proc);
        }
    }
    ekf.predict(&sen.u, h)
        .map_err(|e| Stop::Diverged(e.to_string()))
}
