//! Closed-loop simulation of the paper's four cases (section V) for any compiled-in model; `feedlin simulate` drives it.
//! The run ([`simulate`]: set-up, integration, recording) lives here; its configuration in [`config`], where it starts in [`mod@scenario`], the right-hand side in [`closed`], the summary in [`metrics`].
//!
//! The cases, all with the same outer linear controller per output channel ([`outer`]):
//! 1. plant alone, u = law(x, v);
//! 2. actuators simulated but ignored: the Case-1 u is turned into the actuator command that holds
//!    the actuator outputs at reference(u) in steady state, u_a = alpha_a(x_a*) with T_a(x_a*) =
//!    (reference(u), 0, ...); for unit-gain actuators (the tri-rotor's) that is reference(u) itself;
//! 3. two-stage: u = law(x, v), y_d = reference(u), inner backstepping ([`inner`]) on each
//!    actuator channel of the actuator's own linearisation, u_a = act_beta^-1 (v_a - act_b);
//! 4. classical FL of plant plus actuators, u_a = full_law(x, xa, v_f), with controllers for
//!    chains of the full relative degree.
//!
//! Reference derivatives in Case 3. y_d' = J_ref(u) u' is exact: u' = beta^-1 (v' - b' - beta' u)
//! with b' = b_dot(x, x'), beta' = beta_dot(x, x') along the true plant velocity
//! x' = xdot(x, drive(xa)), and v' from the controller's state-space form. For actuator channels
//! of relative degree 2 (arm_servo) y_d'' would need u'', i.e. second derivatives of b and beta,
//! which the generated code does not provide. So only the last derivative is filtered, in the
//! spirit of command-filtered backstepping (Farrell, Polycarpou, Sharma and Dong, IEEE TAC 54(6),
//! 2009): a first-order filter p' = (y_d' - p) / tau_f, started at p = y_d'(0), gives
//! y_d'' ~ (y_d' - p) / tau_f, the exact y_d'' seen through 1/(tau_f s + 1). Its lag enters the
//! error system (29) as a bounded disturbance that shrinks with tau_f. Relative degree above 2 is
//! refused.
//!
//! Scenario: the spec's `[scenario]` or the generic rule ([`scenario()`]).
//!
//! Divergence: any plant state above `state_bound` (1e4) or any output error above `error_bound` (100, or ten times the largest
//! |reference| where that is larger) at a sample ends the run; any plant or actuator state outside its own bound
//! ([`internal`]) makes it diverged too (without ending it, so the figure shows where it went), and `internal_stable` also watches the states the outputs do not show
//! (zero dynamics). A law that cannot be evaluated ends the run as singular. Every reference is
//! checked for an equilibrium of the plant that holds it ([`equilibrium`]).
//!
//! Beyond the paper (all off by default, so the paper's runs are unchanged): references with
//! derivatives ([`mod@reference`], v = y_d^(r) + feedback on the error), integral action in every
//! outer design ([`Config::integral`], [`outer`]), the spec's actuator limits ([`Config::limits`],
//! [`closed`]) and a sampled-data controller with zero-order hold ([`Config::sample_rate`],
//! [`sampled`]). [`closed`] holds the right-hand side, which neither allocates nor looks names up.
//!
//! Campaigns ([`montecarlo`]) step two runs together where they can ([`simulate_pair`]: the model's two-lane kernels and
//! [`closed::Closed2`]), with the results of two [`simulate`] calls bit for bit.

pub mod closed;
pub mod command_filter;
pub mod config;
pub mod equilibrium;
pub mod estimated;
pub mod flight;
pub mod inner;
pub mod internal;
pub mod metrics;
pub mod montecarlo;
pub mod outer;
mod pair;
pub mod reference;
pub mod report;
pub mod sampled;
pub mod scenario;
pub mod sweep;
pub mod timescale;

use crate::eval::call;
use crate::integrate::{dp45, rk4, Dp45Options, EventKind, Span};
pub use closed::Limits;
use closed::{Closed, Stop};
pub use command_filter::FilterSettings;
pub use config::{default_wc, Case, Config, Integrator, LimitsMethod};
use feedlin_model::{Args, Function, Model, TwoStageKernels};
pub use metrics::{settling_time, settling_time_tracking, Summary, INNER_SKIP, SETTLING_BAND};
pub use outer::ControllerKind;
use outer::Outer;
pub use pair::simulate_pair;
use reference::Trajectory;
pub use reference::{ReferenceKind, Shape};
pub use scenario::{scenario, Scenario};
use std::cell::RefCell;

/// A finished run: samples on the output grid and the summary.
#[derive(Clone, Debug)]
pub struct Run {
    pub t: Vec<f64>,
    pub y: Vec<Vec<f64>>,
    pub x: Vec<Vec<f64>>,
    pub xa: Vec<Vec<f64>>,
    /// Plant input actually applied (law output in Case 1, drive(xa) otherwise).
    pub u: Vec<Vec<f64>>,
    /// Actuator commands after saturation (empty rows in Case 1).
    pub ua: Vec<Vec<f64>>,
    /// Case 3: inner reference y_d per sample.
    pub yd: Vec<Vec<f64>>,
    /// The outer reference y_d(t) per sample (the constant `y_ref` for a step).
    pub y_des: Vec<Vec<f64>>,
    /// The scenario's final reference.
    pub y_ref: Vec<f64>,
    /// Where the run started, what it tracked and the equilibrium that holds it.
    pub scenario: Scenario,
    pub summary: Summary,
    /// Runs on the estimate: the filter's estimate and 3-sigma data on the output grid ([`estimated`]).
    pub estimate: Option<estimated::Trace>,
}

/// Checks a case against the model before a run.
fn check_case(info: &feedlin_model::ModelInfo, cfg: &Config) -> Result<(), String> {
    cfg.case.unsupported(info).map_or(Ok(()), Err)
}

/// Builds the closed loop of a run: outer design (discretised for a sampled controller), reference, buffers.
fn setup<'a>(
    model: &'a dyn Model,
    cfg: &'a Config,
    sc: &Scenario,
    kernels: Option<&'a mut dyn TwoStageKernels>,
) -> Result<Closed<'a>, String> {
    let info = model.info();
    let degrees = if cfg.case == Case::Classical {
        info.full_relative_degrees
    } else {
        info.relative_degrees
    };
    let wc = cfg.wc.clone().unwrap_or_else(|| default_wc(model));
    let mut outer = Outer::design(cfg.controller, degrees, &wc, cfg.integral)?;
    let filtered = Closed::filtered(cfg);
    if filtered && cfg.sample_rate.is_some() {
        return Err(
            "the command filter (Case 3 under --limits) runs in continuous time only: drop --sample-rate or use --limits-method saturate".into(),
        );
    }
    if let Some(rate) = cfg.sample_rate {
        if !(rate > 0.0 && rate.is_finite()) {
            return Err(format!("sample rate {rate} must be positive"));
        }
        outer.discretise(1.0 / rate);
    }
    let y0 = call(
        model,
        Function::H,
        &Args {
            x: &sc.x0,
            p: &cfg.plant_params,
            ..Default::default()
        },
    )?;
    let order = Trajectory::order_for(info.relative_degrees, info.full_relative_degrees);
    let traj = Trajectory::build(
        &cfg.reference,
        &cfg.reference_shape,
        info.output_names,
        &y0,
        &sc.y_ref,
        order,
    )?;
    // The limits-aware law's second-order filters give y_c'' themselves.
    let nf = if cfg.case == Case::TwoStage && !filtered {
        info.actuator_relative_degrees
            .iter()
            .filter(|&&r| r == 2)
            .count()
    } else {
        0
    };
    Ok(Closed::new(model, cfg, outer, traj, nf, kernels))
}

/// The closed loop of a run and its initial state (plant, actuators, controller, filters), for benchmarks and tests of the right-hand side
/// (with the function table: the typed two-stage kernels live only inside [`simulate`]'s call).
pub fn closed_loop<'a>(
    model: &'a dyn Model,
    cfg: &'a Config,
) -> Result<(Closed<'a>, Vec<f64>), String> {
    check_case(model.info(), cfg)?;
    let sc = scenario(model, cfg)?;
    let cl = setup(model, cfg, &sc, None)?;
    let s0 = initial_state(&cl, &sc)?;
    Ok((cl, s0))
}

/// The state vector at t = 0: plant, then the actuators (cases 2-4), then the controller and command-filter states at zero, then the limits-aware law's filters at the actuators' outputs and its compensator at zero.
fn initial_state(cl: &Closed<'_>, sc: &Scenario) -> Result<Vec<f64>, String> {
    let mut s0 = sc.x0.clone();
    if cl.uses_actuators() {
        s0.extend(&sc.xa0);
    }
    s0.extend(std::iter::repeat_n(0.0, cl.nk + cl.nf + cl.nc));
    cl.command_filter_start(&mut s0)?;
    Ok(s0)
}

/// Runs one case on `model`.
pub fn simulate(model: &dyn Model, cfg: &Config) -> Result<Run, String> {
    check_case(model.info(), cfg)?;
    let sc = scenario(model, cfg)?;
    if Closed::wants_kernels(model.info(), cfg) {
        let mut run = None;
        let lent = model.with_two_stage_kernels(&cfg.plant_params, &cfg.ctrl_params, &mut |k| {
            run = Some(simulate_with(model, cfg, &sc, Some(k)));
        });
        if let (true, Some(run)) = (lent, run) {
            return run;
        }
    }
    simulate_with(model, cfg, &sc, None)
}

/// [`simulate`] with the model's two-stage kernels where it lent them.
fn simulate_with<'a>(
    model: &'a dyn Model,
    cfg: &'a Config,
    sc: &Scenario,
    kernels: Option<&'a mut dyn TwoStageKernels>,
) -> Result<Run, String> {
    let cl = setup(model, cfg, sc, kernels)?;
    let mut s0 = initial_state(&cl, sc)?;
    let stop: RefCell<Option<Stop>> = RefCell::new(None);
    let mut samples = Samples::new(&cl, sc);
    if let Some(est) = &cfg.estimator {
        if let Err(st) = cl.filter_init(&mut s0) {
            return samples.finish(&cl, sc, Some((0.0, None)), Some(st));
        }
        let (early, trace, summary) = {
            let mut rec = |t: f64, s: &[f64]| samples.record(&cl, t, s);
            estimated::run(&cl, &s0, est, &mut rec)?
        };
        let (ended, stop) = match early {
            Some((t, st)) => (Some((t, None)), Some(st)),
            None => (None, None),
        };
        let mut run = samples.finish(&cl, sc, ended, stop)?;
        run.summary.estimation = summary;
        run.estimate = Some(trace);
        return Ok(run);
    }
    let ended = run_loop(&cl, &mut s0, &stop, &mut |t, s| samples.record(&cl, t, s))?;
    samples.finish(&cl, sc, ended, stop.into_inner())
}

/// The rows a run records on the output grid, and per actuator input and state the number of samples at a limit.
struct Samples {
    run: Run,
    /// Case 3: the tracked actuator outputs per sample.
    ya: Vec<Vec<f64>>,
    sat: Vec<usize>,
    at_lim: Vec<usize>,
    /// Per actuator channel, samples at which the command filter's bounds were active.
    filter_lim: Vec<usize>,
    /// The output-error bound of this run: [`Config::error_bound`], or ten times the largest |reference| where that is larger (a
    /// speed step to 100 rad/s starts with an error of 100, which is no divergence; a ball 5000 m from a 0.2 m reference is).
    error_bound: f64,
}

impl Samples {
    fn new(cl: &Closed<'_>, sc: &Scenario) -> Samples {
        let run = Run {
            t: vec![],
            y: vec![],
            x: vec![],
            xa: vec![],
            u: vec![],
            ua: vec![],
            yd: vec![],
            y_des: vec![],
            y_ref: sc.y_ref.clone(),
            scenario: sc.clone(),
            // Filled in by `finish`.
            summary: Summary::new(cl.cfg, vec![]),
            estimate: None,
        };
        // The bound is in the outputs' own units: ten times the largest reference magnitude where that is above 100.
        let size = sc.y_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        Samples {
            error_bound: cl.cfg.error_bound.max(10.0 * size),
            run,
            ya: vec![],
            sat: vec![0; cl.limits.input.len()],
            at_lim: vec![0; cl.na],
            filter_lim: vec![
                0;
                if cl.nc > 0 {
                    cl.m.info().actuator_output_names.len()
                } else {
                    0
                }
            ],
        }
    }

    /// Checks the bounds at a sample and records it; in a sampled run the commands are the held ones.
    fn record(&mut self, cl: &Closed<'_>, t: f64, s: &[f64]) -> Result<(), Stop> {
        self.record_with(cl, t, s, &mut |b| {
            if cl.cfg.sample_rate.is_some() {
                cl.measure(t, s, b)
            } else {
                cl.control(t, s, b)
            }
        })
    }

    /// [`Samples::record`] with the controller's signals at (t, s) put into the run's buffer by `fill` (the two-lane loop has them already).
    fn record_with(
        &mut self,
        cl: &Closed<'_>,
        t: f64,
        s: &[f64],
        fill: &mut dyn FnMut(&mut closed::Buf) -> Result<(), Stop>,
    ) -> Result<(), Stop> {
        let (cfg, info, n) = (cl.cfg, cl.m.info(), cl.n);
        let x = &s[..n];
        if let Some(i) = (0..n).find(|&i| x[i].abs() > cfg.state_bound) {
            return Err(Stop::Diverged(format!(
                "state {} = {:.3e} exceeds {:e} at t = {t:.3} s",
                info.state_names[i], x[i], cfg.state_bound
            )));
        }
        let mut b = cl.buf.borrow_mut();
        let act = cl.uses_actuators();
        fill(&mut b)?;
        let y_des: Vec<f64> = b.yr.iter().step_by(cl.traj.order + 1).copied().collect();
        let bound = self.error_bound;
        if let Some(i) = (0..b.y.len()).find(|&i| (b.y[i] - y_des[i]).abs() > bound) {
            return Err(Stop::Diverged(format!(
                "output {} error {:.3e} exceeds {bound} at t = {t:.3} s: the outer loop did not track it",
                info.output_names[i],
                b.y[i] - y_des[i],
            )));
        }
        let run = &mut self.run;
        run.t.push(t);
        run.x.push(x.to_vec());
        run.xa.push(if act { b.xa.clone() } else { vec![] });
        run.y.push(b.y.clone());
        run.y_des.push(y_des);
        run.u.push(b.u.clone());
        run.ua.push(if act { b.ua.clone() } else { vec![] });
        let case3 = cfg.case == Case::TwoStage;
        run.yd.push(if case3 { b.yd.clone() } else { vec![] });
        self.ya.push(if case3 { b.ya.clone() } else { vec![] });
        if act {
            let count = |c: &mut [usize], at: &[bool]| {
                c.iter_mut()
                    .zip(at)
                    .for_each(|(c, s)| *c += usize::from(*s))
            };
            count(&mut self.sat, &b.ua_saturated);
            count(&mut self.at_lim, &b.xa_at_limit);
            if cl.nc > 0 {
                count(&mut self.filter_lim, &b.yc_limited);
            }
        }
        Ok(())
    }

    /// The finished run: how it ended, its error metrics and the time at each limit.
    fn finish(
        mut self,
        cl: &Closed<'_>,
        sc: &Scenario,
        ended: Ended,
        stop: Option<Stop>,
    ) -> Result<Run, String> {
        let (model, cfg) = (cl.m, cl.cfg);
        let mut sm = Summary::new(cfg, cl.outer.margins.clone());
        sm.record_end(stop.as_ref(), ended.as_ref());
        sm.reference_reachable = sc.reachable();
        sm.crossover = cfg.wc.clone().unwrap_or_else(|| default_wc(model));
        let start = || {
            let a = Args {
                x: &sc.x0,
                p: &cfg.plant_params,
                ..Default::default()
            };
            Ok((call(model, Function::H, &a)?, cl.traj.values(0.0)))
        };
        sm.record_errors(&self.run, &self.ya, start)?;
        let complete = stop.is_none() && ended.is_none();
        let verdict = internal::judge(model, cfg, &self.run, sc, complete);
        let info = model.info();
        sm.record_internal(&verdict, info.state_names, info.actuator_state_names);
        if cl.uses_actuators() {
            let dt = cfg.output_dt;
            sm.saturation_time_s =
                metrics::limit_times(&self.sat, info.actuator_input_names, &cl.limits.input, dt);
            sm.state_limit_time_s = metrics::limit_times(
                &self.at_lim,
                info.actuator_state_names,
                &cl.limits.state,
                dt,
            );
            sm.filter_limited_time_s = info
                .actuator_output_names
                .iter()
                .zip(&self.filter_lim)
                .map(|(n, c)| (n.to_string(), *c as f64 * dt))
                .collect();
        }
        self.run.summary = sm;
        Ok(self.run)
    }
}

/// What a continuous-time run checks at each sample after recording it: det beta (`last_det`: the last nonzero one and its time) must
/// not change sign between samples.
fn det_sign_check(
    cl: &Closed<'_>,
    last_det: &mut Option<(f64, f64)>,
    t: f64,
    s: &[f64],
) -> Result<(), Stop> {
    let det = cl.det_beta(s);
    if let (Some((t0, d0)), Some(d)) = (*last_det, det) {
        if d0 * d < 0.0 {
            return Err(Stop::Singular(format!(
                "det beta changed sign between t = {t0:.3} s and t = {t:.3} s: the trajectory crossed the law's singular set, where its input is unbounded"
            )));
        }
    }
    if let Some(d) = det.filter(|d| *d != 0.0) {
        *last_det = Some((t, d));
    }
    Ok(())
}

/// A backstop against overflow between samples (the integrator's [`Span::max_abs`]); the physical bounds are checked per sample.
const OVERFLOW_BOUND: f64 = 1e12;

/// Where and how a run ended early: the integrator's time, and whether an event came from outside the right-hand side (overflow).
type Ended = Option<(f64, Option<String>)>;

/// What an integrator's overflow event says: the bound, and the state that was largest at the last sample (the one running away).
fn overflow_message(cl: &Closed<'_>, kind: &EventKind, last: Option<&(f64, Vec<f64>)>) -> String {
    let what = match kind {
        EventKind::Nonfinite => "a state became NaN or infinite".to_string(),
        _ => format!("a state exceeded {OVERFLOW_BOUND:e} in magnitude"),
    };
    let info = cl.m.info();
    let names = info
        .state_names
        .iter()
        .chain(info.actuator_state_names.iter());
    let Some((t, x)) = last else {
        return format!("{what} between samples");
    };
    let worst = names
        .zip(x.iter())
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
    match worst {
        Some((name, v)) => format!(
            "{what} between samples; at the last sample (t = {t:.3} s) the largest state was {name} = {v:.3e}"
        ),
        None => format!("{what} between samples"),
    }
}

/// Runs the continuous-time or sampled-data loop from `s0`, calling `record` on the output grid.
fn run_loop(
    cl: &Closed<'_>,
    s0: &mut [f64],
    stop: &RefCell<Option<Stop>>,
    record: &mut sampled::Recorder<'_>,
) -> Result<Ended, String> {
    let cfg = cl.cfg;
    if let Err(st) = cl.filter_init(s0) {
        *stop.borrow_mut() = Some(st);
        return Ok(Some((0.0, None)));
    }
    if let Some(rate) = cfg.sample_rate {
        let early = sampled::run(cl, s0, rate, record)?;
        return Ok(early.map(|(t, st)| {
            *stop.borrow_mut() = Some(st);
            (t, None)
        }));
    }
    let keep = |st: Stop| {
        let msg = st.message().to_string();
        stop.borrow_mut().get_or_insert(st);
        msg
    };
    let mut rhs = |t: f64, s: &[f64], ds: &mut [f64]| -> Result<(), String> {
        cl.rhs(t, s, ds).map_err(keep)
    };
    let mut last_det: Option<(f64, f64)> = None;
    let mut on_sample = |t: f64, s: &[f64]| -> Result<(), String> {
        record(t, s).map_err(keep)?;
        det_sign_check(cl, &mut last_det, t, s).map_err(keep)
    };
    let mut span = Span::new(0.0, cfg.t_end, cfg.output_dt);
    span.max_abs = OVERFLOW_BOUND;
    let traj = match cfg.integrator {
        Integrator::Rk4 => rk4(&mut rhs, s0, &span, cfg.dt, Some(&mut on_sample)),
        Integrator::Dp45 { rtol } => {
            let opts = Dp45Options {
                rtol,
                atol: rtol * 1e-3,
                h_max: cfg.output_dt,
                ..Dp45Options::default()
            };
            dp45(&mut rhs, s0, &span, &opts, Some(&mut on_sample))
        }
    }
    .map_err(|e| e.to_string())?;
    let last = traj
        .x
        .last()
        .map(|x| (traj.t.last().copied().unwrap_or(0.0), x.clone()));
    Ok(traj.event.map(|ev| {
        let outside = match ev.kind {
            EventKind::RhsFailed(_) => None,
            EventKind::Diverged | EventKind::Nonfinite => {
                Some(overflow_message(cl, &ev.kind, last.as_ref()))
            }
            k => Some(format!("{k:?}")),
        };
        (ev.t, outside)
    }))
}
