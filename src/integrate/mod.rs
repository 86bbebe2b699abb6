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

mod dp45;
mod rk4;
mod rk4_pair;
mod tableau;
#[cfg(test)]
mod test_odes;

pub use dp45::{dp45, Dp45Options};
pub use rk4::rk4;
pub use rk4_pair::{rk4_pair, PairRhsFn};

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

#[cfg(test)]
mod tests {
    use super::*;
    use test_odes::{decay, span};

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
