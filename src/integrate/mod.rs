//! ODE integration for simulations: fixed-step RK4 and adaptive Dormand-Prince 5(4), sampled on a regular output grid, stopping cleanly on divergence or a failing right-hand side.
//!
//! Both integrators take the right-hand side as `&mut dyn FnMut(t, x, dx) -> Result<(), String>`.
//! A control law that cannot be evaluated (a singular decoupling matrix, say) returns `Err`,
//! and the run ends with an [`Event`] instead of a panic or NaN output.
//!
//! Output grid: samples at `t0 + k * output_dt` for every such time up to `t_end`, plus `t_end`
//! itself when it is not on the grid.
//! - [`rk4`] steps to each sample: every output interval is split into the fewest equal steps no
//!   longer than `dt`, so samples are exact step ends and `dt` need not divide `output_dt`.
//! - [`dp45`] steps freely and fills in samples with the method's fourth-order dense output
//!   (Hairer, Norsett and Wanner, "Solving ODEs I", 2nd ed., section II.6), so a fine output grid
//!   does not force small steps.
//!
//! Every emitted sample is finite and within the divergence bound; the state that broke a rule
//! is never emitted. The per-sample callback sees each sample as it is stored, which lets a
//! caller record quantities that are not states (commands, errors) on the same time grid.

use std::fmt;

/// Right-hand side `x' = f(t, x)`, written into the third argument.
pub type RhsFn<'a> = dyn FnMut(f64, &[f64], &mut [f64]) -> Result<(), String> + 'a;

/// Called with each stored sample `(t, x)`; an `Err` ends the run with [`EventKind::SampleFailed`].
pub type SampleFn<'a> = dyn FnMut(f64, &[f64]) -> Result<(), String> + 'a;

/// Why a run ended before `t_end`.
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// Some state component exceeded [`Span::max_abs`] in magnitude.
    Diverged,
    /// A state component or a derivative became NaN or infinite.
    Nonfinite,
    /// The right-hand side returned this error.
    RhsFailed(String),
    /// The per-sample callback returned this error.
    SampleFailed(String),
    /// The adaptive integrator needed a step below `h_min` to meet its tolerance.
    StepTooSmall,
    /// The adaptive integrator used up `max_steps` step attempts.
    MaxSteps,
}

/// The end of a run before `t_end`, at time `t`.
///
/// `t` is the time of the first offending evaluation: the step end whose state broke a bound,
/// the stage time at which the right-hand side failed, or the sample time whose callback failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// What happened.
    pub kind: EventKind,
    /// When it happened.
    pub t: f64,
}

/// Time span, output grid and divergence bound of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    /// Start time.
    pub t0: f64,
    /// End time, at least `t0`.
    pub t_end: f64,
    /// Spacing of the output samples, positive.
    pub output_dt: f64,
    /// A state component above this in magnitude ends the run as [`EventKind::Diverged`];
    /// `f64::INFINITY` disables the check.
    pub max_abs: f64,
}

impl Span {
    /// From `t0` to `t_end`, sampled every `output_dt`, with no divergence bound.
    pub fn new(t0: f64, t_end: f64, output_dt: f64) -> Self {
        Span {
            t0,
            t_end,
            output_dt,
            max_abs: f64::INFINITY,
        }
    }
}

/// Error control of [`dp45`].
#[derive(Debug, Clone, PartialEq)]
pub struct Dp45Options {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// First step to try; 0 picks one from the local behaviour of the right-hand side.
    pub h_init: f64,
    /// Smallest step allowed before the run ends as [`EventKind::StepTooSmall`].
    pub h_min: f64,
    /// Largest step allowed.
    pub h_max: f64,
    /// Accepted plus rejected step attempts allowed before [`EventKind::MaxSteps`].
    pub max_steps: usize,
}

impl Default for Dp45Options {
    fn default() -> Self {
        Dp45Options {
            rtol: 1e-6,
            atol: 1e-9,
            h_init: 0.0,
            h_min: 1e-12,
            h_max: f64::INFINITY,
            max_steps: 1_000_000,
        }
    }
}

/// Work counters of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Right-hand side evaluations.
    pub rhs_evals: usize,
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps (always 0 for RK4).
    pub rejected: usize,
}

/// Samples of a run, and the event that ended it early, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Sample times.
    pub t: Vec<f64>,
    /// State at each sample time.
    pub x: Vec<Vec<f64>>,
    /// `None` when the run reached `t_end`.
    pub event: Option<Event>,
    /// Work done.
    pub stats: Stats,
}

impl Trajectory {
    /// The last stored sample.
    pub fn last(&self) -> Option<(f64, &[f64])> {
        match (self.t.last(), self.x.last()) {
            (Some(&t), Some(x)) => Some((t, x.as_slice())),
            _ => None,
        }
    }

    /// Component `i` over time, as plot points; `None` if `i` is out of range.
    pub fn component(&self, i: usize) -> Option<Vec<(f64, f64)>> {
        self.t
            .iter()
            .zip(&self.x)
            .map(|(&t, x)| x.get(i).map(|&v| (t, v)))
            .collect()
    }
}

/// A run that could not start: bad options or a bad initial state.
#[derive(Debug, Clone, PartialEq)]
pub enum IntegrateError {
    /// An option is out of range; the message says which.
    InvalidConfig(String),
    /// The initial state is not finite.
    InvalidInitialState(String),
}

impl fmt::Display for IntegrateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IntegrateError::InvalidConfig(m) => write!(f, "invalid integrator configuration: {m}"),
            IntegrateError::InvalidInitialState(m) => write!(f, "invalid initial state: {m}"),
        }
    }
}

impl std::error::Error for IntegrateError {}

/// More samples than this is almost certainly a unit mistake, and would exhaust memory.
const MAX_SAMPLES: f64 = 1e8;

fn output_times(span: &Span) -> Result<Vec<f64>, IntegrateError> {
    let bad = |m: &str| Err(IntegrateError::InvalidConfig(m.to_string()));
    if !(span.t0.is_finite() && span.t_end.is_finite()) {
        return bad("t0 and t_end must be finite");
    }
    if span.t_end < span.t0 {
        return bad("t_end must not be before t0");
    }
    if !(span.output_dt > 0.0 && span.output_dt.is_finite()) {
        return bad("output_dt must be positive and finite");
    }
    if span.max_abs.is_nan() || span.max_abs <= 0.0 {
        return bad("max_abs must be positive (use infinity to disable)");
    }
    // The small slack keeps a t_end that is a multiple of output_dt on the grid despite rounding.
    let intervals = ((span.t_end - span.t0) / span.output_dt + 1e-9).floor();
    if intervals > MAX_SAMPLES {
        return bad("output grid has more than 1e8 samples");
    }
    let n = intervals as usize;
    // Times are computed from the index, not accumulated, so they do not drift.
    let mut times: Vec<f64> = (0..=n)
        .map(|k| span.t0 + k as f64 * span.output_dt)
        .collect();
    if let Some(&last) = times.last() {
        if span.t_end - last > 1e-9 * span.output_dt {
            times.push(span.t_end);
        }
    }
    Ok(times)
}

fn check_initial(x0: &[f64]) -> Result<(), IntegrateError> {
    match x0.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(IntegrateError::InvalidInitialState(format!(
            "component {i} is {}",
            x0[i]
        ))),
        None => Ok(()),
    }
}

/// Classifies a state that must not be emitted.
fn state_violation(x: &[f64], max_abs: f64) -> Option<EventKind> {
    if x.iter().any(|v| !v.is_finite()) {
        Some(EventKind::Nonfinite)
    } else if x.iter().any(|v| v.abs() > max_abs) {
        Some(EventKind::Diverged)
    } else {
        None
    }
}

/// Stores samples and runs the callback, so both integrators record identically.
struct Recorder<'c, 'f> {
    traj: Trajectory,
    on_sample: Option<&'c mut SampleFn<'f>>,
}

impl Recorder<'_, '_> {
    /// Returns the event that ends the run, if the sample is rejected.
    fn push(&mut self, t: f64, x: &[f64], max_abs: f64) -> Option<Event> {
        if let Some(kind) = state_violation(x, max_abs) {
            return Some(Event { kind, t });
        }
        if let Some(cb) = self.on_sample.as_mut() {
            if let Err(msg) = cb(t, x) {
                return Some(Event {
                    kind: EventKind::SampleFailed(msg),
                    t,
                });
            }
        }
        self.traj.t.push(t);
        self.traj.x.push(x.to_vec());
        None
    }

    fn finish(mut self, event: Option<Event>) -> Trajectory {
        self.traj.event = event;
        self.traj
    }
}

fn new_recorder<'c, 'f>(
    on_sample: Option<&'c mut SampleFn<'f>>,
    capacity: usize,
) -> Recorder<'c, 'f> {
    Recorder {
        traj: Trajectory {
            t: Vec::with_capacity(capacity),
            x: Vec::with_capacity(capacity),
            event: None,
            stats: Stats::default(),
        },
        on_sample,
    }
}

/// Evaluates the right-hand side, turning its failure or a non-finite derivative into an event.
fn eval(
    rhs: &mut RhsFn,
    t: f64,
    x: &[f64],
    dx: &mut [f64],
    stats: &mut Stats,
) -> Result<(), Event> {
    stats.rhs_evals += 1;
    rhs(t, x, dx).map_err(|msg| Event {
        kind: EventKind::RhsFailed(msg),
        t,
    })
}

/// Classical fourth-order Runge-Kutta with step at most `dt`, stepping to each output sample.
///
/// Returns `Err` only when the run cannot start; a run that stops early returns `Ok` with
/// [`Trajectory::event`] set and the samples before it.
pub fn rk4(
    rhs: &mut RhsFn,
    x0: &[f64],
    span: &Span,
    dt: f64,
    on_sample: Option<&mut SampleFn>,
) -> Result<Trajectory, IntegrateError> {
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(IntegrateError::InvalidConfig(
            "dt must be positive and finite".into(),
        ));
    }
    let times = output_times(span)?;
    check_initial(x0)?;
    let n = x0.len();
    let mut rec = new_recorder(on_sample, times.len());
    let mut x = x0.to_vec();
    let (mut k1, mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut tmp = vec![0.0; n];

    if let Some(ev) = rec.push(span.t0, &x, span.max_abs) {
        return Ok(rec.finish(Some(ev)));
    }
    for pair in times.windows(2) {
        let (ta, tb) = (pair[0], pair[1]);
        let substeps = (((tb - ta) / dt) - 1e-9).ceil().max(1.0) as usize;
        let h = (tb - ta) / substeps as f64;
        for j in 0..substeps {
            let t = ta + j as f64 * h;
            let stats = &mut rec.traj.stats;
            let step = (|| {
                eval(rhs, t, &x, &mut k1, stats)?;
                for i in 0..n {
                    tmp[i] = x[i] + 0.5 * h * k1[i];
                }
                eval(rhs, t + 0.5 * h, &tmp, &mut k2, stats)?;
                for i in 0..n {
                    tmp[i] = x[i] + 0.5 * h * k2[i];
                }
                eval(rhs, t + 0.5 * h, &tmp, &mut k3, stats)?;
                for i in 0..n {
                    tmp[i] = x[i] + h * k3[i];
                }
                eval(rhs, t + h, &tmp, &mut k4, stats)?;
                Ok(())
            })();
            if let Err(ev) = step {
                return Ok(rec.finish(Some(ev)));
            }
            for i in 0..n {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            rec.traj.stats.steps += 1;
            let t_next = if j + 1 == substeps { tb } else { t + h };
            if let Some(kind) = state_violation(&x, span.max_abs) {
                return Ok(rec.finish(Some(Event { kind, t: t_next })));
            }
        }
        if let Some(ev) = rec.push(tb, &x, span.max_abs) {
            return Ok(rec.finish(Some(ev)));
        }
    }
    Ok(rec.finish(None))
}

// Dormand-Prince 5(4) tableau (Dormand and Prince 1980; Hairer, Norsett and Wanner, Table II.5.2).
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
// Fifth- minus fourth-order weights: the local error estimate.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;
// Dense output weights (Hairer's DOPRI5 code, CONTD5).
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

/// Scaled RMS norm used by the error control and the initial step guess.
fn scaled_norm(v: &[f64], x_a: &[f64], x_b: &[f64], o: &Dp45Options) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let s: f64 = v
        .iter()
        .zip(x_a.iter().zip(x_b))
        .map(|(e, (a, b))| {
            let sc = o.atol + o.rtol * a.abs().max(b.abs());
            (e / sc).powi(2)
        })
        .sum();
    (s / v.len() as f64).sqrt()
}

fn check_dp45_options(o: &Dp45Options) -> Result<(), IntegrateError> {
    let bad = |m: &str| Err(IntegrateError::InvalidConfig(m.to_string()));
    if !(o.rtol >= 0.0 && o.atol >= 0.0 && o.rtol.is_finite() && o.atol.is_finite()) {
        return bad("rtol and atol must be finite and non-negative");
    }
    if o.rtol == 0.0 && o.atol == 0.0 {
        return bad("rtol and atol must not both be zero");
    }
    if !(o.h_min >= 0.0 && o.h_min.is_finite()) {
        return bad("h_min must be finite and non-negative");
    }
    if o.h_max.is_nan() || o.h_max <= o.h_min || o.h_max <= 0.0 {
        return bad("h_max must be positive and above h_min");
    }
    if !(o.h_init >= 0.0 && o.h_init.is_finite()) {
        return bad("h_init must be finite and non-negative");
    }
    if o.max_steps == 0 {
        return bad("max_steps must be positive");
    }
    Ok(())
}

/// Initial step from the size of x, x' and an estimate of x'' (Hairer, Norsett and Wanner, II.4).
fn initial_step(
    rhs: &mut RhsFn,
    t0: f64,
    x0: &[f64],
    f0: &[f64],
    o: &Dp45Options,
    stats: &mut Stats,
) -> Result<f64, Event> {
    let d0 = scaled_norm(x0, x0, x0, o);
    let d1 = scaled_norm(f0, x0, x0, o);
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    let x1: Vec<f64> = x0.iter().zip(f0).map(|(x, f)| x + h0 * f).collect();
    let mut f1 = vec![0.0; x0.len()];
    eval(rhs, t0 + h0, &x1, &mut f1, stats)?;
    let diff: Vec<f64> = f1.iter().zip(f0).map(|(a, b)| a - b).collect();
    let d2 = scaled_norm(&diff, x0, x0, o) / h0;
    let dmax = d1.max(d2);
    let h1 = if dmax.is_finite() && dmax > 1e-15 {
        (0.01 / dmax).powf(0.2)
    } else {
        (h0 * 1e-3).max(1e-6)
    };
    Ok((100.0 * h0).min(h1))
}

/// Adaptive Dormand-Prince 5(4) with local extrapolation, dense output on the sample grid.
///
/// A step is accepted when the scaled RMS error estimate is at most 1, with scale
/// `atol + rtol * max(|x_old|, |x_new|)` per component. Returns `Err` only when the run cannot
/// start; a run that stops early returns `Ok` with [`Trajectory::event`] set.
pub fn dp45(
    rhs: &mut RhsFn,
    x0: &[f64],
    span: &Span,
    opts: &Dp45Options,
    on_sample: Option<&mut SampleFn>,
) -> Result<Trajectory, IntegrateError> {
    check_dp45_options(opts)?;
    let times = output_times(span)?;
    check_initial(x0)?;
    let n = x0.len();
    let mut rec = new_recorder(on_sample, times.len());

    if let Some(ev) = rec.push(span.t0, x0, span.max_abs) {
        return Ok(rec.finish(Some(ev)));
    }
    if times.len() == 1 {
        return Ok(rec.finish(None));
    }
    let mut next_sample = 1;

    let mut x = x0.to_vec();
    let mut t = span.t0;
    let mut k: Vec<Vec<f64>> = vec![vec![0.0; n]; 7];
    let mut xs = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    let mut err = vec![0.0; n];
    let mut sample = vec![0.0; n];

    if let Err(ev) = eval(rhs, t, &x, &mut k[0], &mut rec.traj.stats) {
        return Ok(rec.finish(Some(ev)));
    }
    if k[0].iter().any(|v| !v.is_finite()) {
        return Ok(rec.finish(Some(Event {
            kind: EventKind::Nonfinite,
            t,
        })));
    }
    let mut h = if opts.h_init > 0.0 {
        opts.h_init
    } else {
        match initial_step(rhs, t, &x, &k[0].clone(), opts, &mut rec.traj.stats) {
            Ok(h) => h,
            Err(ev) => return Ok(rec.finish(Some(ev))),
        }
    };
    h = h.clamp(opts.h_min, opts.h_max);
    let mut rejected_last = false;
    let mut attempts = 0usize;

    while t < span.t_end {
        attempts += 1;
        if attempts > opts.max_steps {
            return Ok(rec.finish(Some(Event {
                kind: EventKind::MaxSteps,
                t,
            })));
        }
        // Land exactly on t_end, and avoid leaving a sliver that would need a tiny last step.
        let remaining = span.t_end - t;
        if h >= remaining || remaining - h < 1e-3 * h {
            h = remaining;
        }
        // A step that does not advance t (h_min = 0 and repeated rejections) would loop forever.
        if t + h <= t {
            return Ok(rec.finish(Some(Event {
                kind: EventKind::StepTooSmall,
                t,
            })));
        }

        let stage = |xs: &mut [f64], k: &[Vec<f64>], coefs: &[f64]| {
            for i in 0..n {
                let mut acc = 0.0;
                for (kk, c) in k.iter().zip(coefs) {
                    acc += c * kk[i];
                }
                xs[i] = x[i] + h * acc;
            }
        };
        let stats = &mut rec.traj.stats;
        let stages = (|| {
            stage(&mut xs, &k, &[A21]);
            eval(rhs, t + C2 * h, &xs, &mut k[1], stats)?;
            stage(&mut xs, &k, &[A31, A32]);
            eval(rhs, t + C3 * h, &xs, &mut k[2], stats)?;
            stage(&mut xs, &k, &[A41, A42, A43]);
            eval(rhs, t + C4 * h, &xs, &mut k[3], stats)?;
            stage(&mut xs, &k, &[A51, A52, A53, A54]);
            eval(rhs, t + C5 * h, &xs, &mut k[4], stats)?;
            stage(&mut xs, &k, &[A61, A62, A63, A64, A65]);
            eval(rhs, t + h, &xs, &mut k[5], stats)?;
            stage(&mut x_new, &k, &[A71, 0.0, A73, A74, A75, A76]);
            eval(rhs, t + h, &x_new, &mut k[6], stats)?;
            Ok(())
        })();
        if let Err(ev) = stages {
            return Ok(rec.finish(Some(ev)));
        }
        for i in 0..n {
            err[i] = h
                * (E1 * k[0][i]
                    + E3 * k[2][i]
                    + E4 * k[3][i]
                    + E5 * k[4][i]
                    + E6 * k[5][i]
                    + E7 * k[6][i]);
        }
        let e = scaled_norm(&err, &x, &x_new, opts);

        if !e.is_finite() || x_new.iter().any(|v| !v.is_finite()) {
            // A trial step that overflowed says nothing about the solution; retry much smaller.
            rec.traj.stats.rejected += 1;
            rejected_last = true;
            h *= 0.2;
            if h < opts.h_min {
                return Ok(rec.finish(Some(Event {
                    kind: EventKind::Nonfinite,
                    t,
                })));
            }
            continue;
        }
        // Safety factor 0.9 and growth limits 0.2..10 as in Hairer's DOPRI5.
        let factor = if e == 0.0 {
            10.0
        } else {
            (0.9 * e.powf(-0.2)).clamp(0.2, 10.0)
        };
        if e > 1.0 {
            rec.traj.stats.rejected += 1;
            rejected_last = true;
            h *= factor.min(1.0);
            if h < opts.h_min {
                return Ok(rec.finish(Some(Event {
                    kind: EventKind::StepTooSmall,
                    t,
                })));
            }
            continue;
        }

        rec.traj.stats.steps += 1;
        let t_new = if h == remaining { span.t_end } else { t + h };
        if let Some(kind) = state_violation(&x_new, span.max_abs) {
            return Ok(rec.finish(Some(Event { kind, t: t_new })));
        }

        // Dense output coefficients for this step: x(t + s h) = r1 + s (r2 + (1-s)(r3 + s (r4 + (1-s) r5))).
        while next_sample < times.len() && times[next_sample] <= t_new {
            let ts = times[next_sample];
            if ts == t_new {
                sample.copy_from_slice(&x_new);
            } else {
                let s = (ts - t) / h;
                let s1 = 1.0 - s;
                for i in 0..n {
                    let ydiff = x_new[i] - x[i];
                    let bspl = h * k[0][i] - ydiff;
                    let r4 = ydiff - h * k[6][i] - bspl;
                    let r5 = h
                        * (D1 * k[0][i]
                            + D3 * k[2][i]
                            + D4 * k[3][i]
                            + D5 * k[4][i]
                            + D6 * k[5][i]
                            + D7 * k[6][i]);
                    sample[i] = x[i] + s * (ydiff + s1 * (bspl + s * (r4 + s1 * r5)));
                }
            }
            if let Some(ev) = rec.push(ts, &sample, span.max_abs) {
                return Ok(rec.finish(Some(ev)));
            }
            next_sample += 1;
        }

        x.copy_from_slice(&x_new);
        k.swap(0, 6);
        t = t_new;
        // No growth right after a rejection: the rejected size was just shown to be too big.
        let grow = if rejected_last {
            factor.min(1.0)
        } else {
            factor
        };
        rejected_last = false;
        h = (h * grow).clamp(opts.h_min, opts.h_max);
    }
    Ok(rec.finish(None))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn span(t_end: f64, output_dt: f64) -> Span {
        Span {
            t0: 0.0,
            t_end,
            output_dt,
            max_abs: f64::INFINITY,
        }
    }

    fn decay(_t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), String> {
        dx[0] = -x[0];
        Ok(())
    }

    fn oscillator(_t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), String> {
        dx[0] = x[1];
        dx[1] = -x[0];
        Ok(())
    }

    /// Largest error against x(t) = (cos t, -sin t), the solution from (1, 0).
    fn oscillator_error(tr: &Trajectory) -> f64 {
        tr.t.iter()
            .zip(&tr.x)
            .map(|(t, x)| (x[0] - t.cos()).abs().max((x[1] + t.sin()).abs()))
            .fold(0.0, f64::max)
    }

    #[test]
    fn rk4_exponential_decay_matches_closed_form() {
        let tr = rk4(&mut decay, &[1.0], &span(2.0, 0.1), 0.01, None).unwrap();
        assert!(tr.event.is_none());
        assert_eq!(tr.t.len(), 21);
        for (t, x) in tr.t.iter().zip(&tr.x) {
            assert!((x[0] - (-t).exp()).abs() < 1e-9, "t={t}");
        }
    }

    #[test]
    fn rk4_harmonic_oscillator_matches_closed_form() {
        let tr = rk4(&mut oscillator, &[1.0, 0.0], &span(10.0, 0.5), 0.01, None).unwrap();
        assert!(tr.event.is_none());
        assert!(oscillator_error(&tr) < 1e-8);
    }

    #[test]
    fn rk4_error_falls_sixteenfold_when_dt_halves() {
        let e1 = oscillator_error(
            &rk4(&mut oscillator, &[1.0, 0.0], &span(5.0, 0.5), 0.1, None).unwrap(),
        );
        let e2 = oscillator_error(
            &rk4(&mut oscillator, &[1.0, 0.0], &span(5.0, 0.5), 0.05, None).unwrap(),
        );
        let ratio = e1 / e2;
        assert!((14.0..18.0).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn rk4_hits_samples_when_dt_does_not_divide_the_output_interval() {
        let tr = rk4(&mut decay, &[1.0], &span(1.05, 0.1), 0.03, None).unwrap();
        let last = tr.last().unwrap();
        assert_eq!(last.0, 1.05);
        assert!((tr.t[3] - 0.3).abs() < 1e-15);
        assert!((last.1[0] - (-1.05f64).exp()).abs() < 1e-7);
    }

    #[test]
    fn dp45_global_error_tracks_tolerance() {
        let mut errs = Vec::new();
        for tol in [1e-5, 1e-9] {
            let o = Dp45Options {
                rtol: tol,
                atol: tol,
                ..Default::default()
            };
            let tr = dp45(&mut oscillator, &[1.0, 0.0], &span(10.0, 0.01), &o, None).unwrap();
            assert!(tr.event.is_none());
            assert_eq!(tr.t.len(), 1001);
            let e = oscillator_error(&tr);
            // Global error accumulates over about 1.6 periods; a small multiple of tol is the bound.
            assert!(e < 20.0 * tol, "tol {tol}: error {e}");
            errs.push(e);
        }
        assert!(errs[1] < errs[0] / 100.0, "{errs:?}");
    }

    #[test]
    fn dp45_dense_output_is_accurate_between_steps() {
        // A coarse tolerance gives long steps, so most samples come from the interpolant.
        let o = Dp45Options {
            rtol: 1e-7,
            atol: 1e-9,
            ..Default::default()
        };
        let tr = dp45(&mut decay, &[1.0], &span(5.0, 0.001), &o, None).unwrap();
        assert!(tr.stats.steps * 20 < tr.t.len(), "steps {}", tr.stats.steps);
        for (t, x) in tr.t.iter().zip(&tr.x) {
            assert!((x[0] - (-t).exp()).abs() < 1e-6, "t={t}");
        }
    }

    #[test]
    fn blow_up_of_x_squared_is_reported_near_one_over_x0() {
        // x' = x^2, x(0) = x0 has x(t) = x0 / (1 - x0 t), which leaves any bound just before 1/x0.
        let x0 = 2.0;
        let mut f = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[0] * x[0];
            Ok(())
        };
        let sp = Span {
            max_abs: 1e6,
            ..span(1.0, 0.01)
        };
        let dt = 1e-3;
        let tr = rk4(&mut f, &[x0], &sp, dt, None).unwrap();
        let ev = tr.event.clone().unwrap();
        assert_eq!(ev.kind, EventKind::Diverged);
        assert!((ev.t - 1.0 / x0).abs() < 5.0 * dt, "rk4 event at {}", ev.t);
        assert!(tr
            .x
            .iter()
            .flatten()
            .all(|v| v.is_finite() && v.abs() <= 1e6));

        let tr = dp45(&mut f, &[x0], &sp, &Dp45Options::default(), None).unwrap();
        let ev = tr.event.clone().unwrap();
        assert_eq!(ev.kind, EventKind::Diverged);
        assert!((ev.t - 1.0 / x0).abs() < 1e-4, "dp45 event at {}", ev.t);
        assert!(tr
            .x
            .iter()
            .flatten()
            .all(|v| v.is_finite() && v.abs() <= 1e6));
    }

    #[test]
    fn rhs_error_stops_the_run_and_reports_its_time() {
        let t_fail = 0.37;
        let mut f = |t: f64, x: &[f64], dx: &mut [f64]| {
            if t > t_fail {
                return Err("singular law".to_string());
            }
            dx[0] = -x[0];
            Ok(())
        };
        let dt = 0.01;
        let tr = rk4(&mut f, &[1.0], &span(1.0, 0.1), dt, None).unwrap();
        let ev = tr.event.clone().unwrap();
        assert_eq!(ev.kind, EventKind::RhsFailed("singular law".into()));
        assert!(ev.t > t_fail && ev.t <= t_fail + dt, "t {}", ev.t);
        assert!(*tr.t.last().unwrap() <= t_fail);

        let tr = dp45(
            &mut f,
            &[1.0],
            &span(1.0, 0.1),
            &Dp45Options::default(),
            None,
        )
        .unwrap();
        let ev = tr.event.unwrap();
        assert_eq!(ev.kind, EventKind::RhsFailed("singular law".into()));
        assert!(ev.t > t_fail && ev.t < t_fail + 0.5, "t {}", ev.t);
        assert!(tr.t.iter().all(|&t| t <= t_fail));
    }

    #[test]
    fn nan_derivative_ends_the_run_without_nan_samples() {
        let mut f = |t: f64, _x: &[f64], dx: &mut [f64]| {
            dx[0] = if t > 0.5 { f64::NAN } else { 1.0 };
            Ok(())
        };
        let tr = rk4(&mut f, &[0.0], &span(1.0, 0.1), 0.01, None).unwrap();
        assert_eq!(tr.event.unwrap().kind, EventKind::Nonfinite);
        assert!(tr.x.iter().flatten().all(|v| v.is_finite()));
        let tr = dp45(
            &mut f,
            &[0.0],
            &span(1.0, 0.1),
            &Dp45Options::default(),
            None,
        )
        .unwrap();
        assert_eq!(tr.event.unwrap().kind, EventKind::Nonfinite);
        assert!(tr.x.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn sample_callback_sees_every_stored_sample_and_can_stop_the_run() {
        let mut seen = Vec::new();
        let mut cb = |t: f64, x: &[f64]| {
            seen.push((t, -x[0]));
            Ok(())
        };
        let tr = dp45(
            &mut decay,
            &[1.0],
            &span(1.0, 0.25),
            &Dp45Options::default(),
            Some(&mut cb),
        )
        .unwrap();
        assert_eq!(seen.len(), tr.t.len());
        assert!(seen.iter().zip(&tr.x).all(|((_, u), x)| *u == -x[0]));

        let mut stop = |t: f64, _x: &[f64]| {
            if t > 0.3 {
                Err("enough".to_string())
            } else {
                Ok(())
            }
        };
        let tr = rk4(&mut decay, &[1.0], &span(1.0, 0.25), 0.05, Some(&mut stop)).unwrap();
        assert_eq!(
            tr.event,
            Some(Event {
                kind: EventKind::SampleFailed("enough".into()),
                t: 0.5
            })
        );
        assert_eq!(tr.t, vec![0.0, 0.25]);
    }

    #[test]
    fn invalid_configuration_is_an_error_not_a_panic() {
        assert!(rk4(&mut decay, &[1.0], &span(1.0, 0.1), 0.0, None).is_err());
        assert!(rk4(&mut decay, &[1.0], &span(-1.0, 0.1), 0.1, None).is_err());
        assert!(rk4(&mut decay, &[f64::NAN], &span(1.0, 0.1), 0.1, None).is_err());
        let o = Dp45Options {
            rtol: 0.0,
            atol: 0.0,
            ..Default::default()
        };
        assert!(dp45(&mut decay, &[1.0], &span(1.0, 0.1), &o, None).is_err());
    }
}
