//! Closed-loop simulation of the paper's four cases (section V) for any compiled-in model: scenario, control laws, integration, summary metrics; `feedlin simulate` drives it.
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
//! Scenario. Tri-rotor: trirotor-reference.md section 6, reference eta = 0, lambda = (0, 0, 5),
//! initial eta = (0.2, -0.2, 0.3), lambda = (1, -1, 3), v = w = 0, actuators at hover trim; the trim
//! is computed, not typed in: the hover input alpha(x_hover) (the law at v = 0) mapped through the
//! reference map, then to actuator states. Other models: the initial state is 0 (or 0.1 in every
//! component where the law cannot be evaluated at 0, e.g. a magnet gap of zero), moved by Newton's
//! method on T(x) to rest at the same outputs (all output derivatives zero: for maglev the current
//! that holds the ball) where T determines the state; the reference is the initial outputs plus
//! 0.2, and actuators start at the trim of alpha(x0). `--from-rest`
//! starts all actuator states at zero.
//!
//! Divergence: any plant state above `state_bound` (1e4) or any output error above `error_bound`
//! (100) at a sample. A law that cannot be evaluated ends the run as singular.
//!
//! Beyond the paper (all off by default, so the paper's runs are unchanged): references with
//! derivatives ([`reference`], v = y_d^(r) + feedback on the error), integral action in every
//! outer design ([`Config::integral`], [`outer`]), the spec's actuator limits ([`Config::limits`],
//! [`closed`]) and a sampled-data controller with zero-order hold ([`Config::sample_rate`],
//! [`sampled`]). [`closed`] holds the right-hand side, which neither allocates nor looks names up.

pub mod closed;
pub mod flight;
pub mod inner;
pub mod outer;
pub mod reference;
pub mod report;
pub mod sampled;
pub mod sweep;

use crate::eval::call_named as call;
use crate::integrate::{dp45, rk4, Dp45Options, EventKind, Span};
use crate::solve::{Newton, NewtonError};
pub use closed::Limits;
use closed::{Closed, Stop};
use feedlin_model::{Args, Function, Model, System};
pub use outer::ControllerKind;
use outer::Outer;
use reference::Trajectory;
pub use reference::{ReferenceKind, Shape};
use std::cell::RefCell;

/// Settling band: a fraction of each output's reference step.
pub const SETTLING_BAND: f64 = 0.02;

/// Everything a run needs besides the model.
#[derive(Clone, Debug)]
pub struct Config {
    /// 1 to 4, as in the paper.
    pub case: u8,
    /// Start every actuator state at zero.
    pub from_rest: bool,
    pub controller: ControllerKind,
    /// Crossover per output channel; `None` picks the defaults (see [`default_wc`]).
    pub wc: Option<Vec<f64>>,
    /// Backstepping gain c_ik, the same for every channel and k (Case 3).
    pub inner_gain: f64,
    /// Time constant of the command filter for r_a = 2 (Case 3).
    pub filter_tau: f64,
    /// RK4 step.
    pub dt: f64,
    /// Fixed-step RK4 (with `dt`) or adaptive Dormand-Prince 5(4).
    pub integrator: Integrator,
    pub t_end: f64,
    /// Sample spacing of the CSV and of the metrics.
    pub output_dt: f64,
    /// Parameters of the simulated plant and actuators (spec order).
    pub plant_params: Vec<f64>,
    /// Parameters the controller believes (differ from the plant's under `--model-error`).
    pub ctrl_params: Vec<f64>,
    pub state_bound: f64,
    pub error_bound: f64,
    /// Output reference (`--reference`; default the paper's step).
    pub reference: ReferenceKind,
    /// Duration, period and radius of the shaped references.
    pub reference_shape: Shape,
    /// Integral action in the outer loop (`--integral`; off by default, as in the paper).
    pub integral: bool,
    /// Controller sample rate in Hz with zero-order hold (`--sample-rate`); None runs the controller in continuous time.
    pub sample_rate: Option<f64>,
    /// Actuator limits applied in cases 2-4 (default: none; [`Config::spec_limits`] takes the spec's `[actuators.limits]`, `--limits` on the command line).
    pub limits: Limits,
}

impl Config {
    /// The defaults of `feedlin simulate MODEL --case N`.
    pub fn new(model: &dyn Model, case: u8) -> Config {
        let p = model.info().param_defaults.to_vec();
        Config {
            case,
            from_rest: false,
            controller: ControllerKind::Lsdp,
            wc: None,
            inner_gain: 150.0,
            filter_tau: 0.005,
            dt: 1e-3,
            integrator: Integrator::Rk4,
            t_end: model
                .info()
                .scenario
                .and_then(|sc| sc.t_end)
                .unwrap_or(15.0),
            output_dt: 0.01,
            plant_params: p.clone(),
            ctrl_params: p,
            state_bound: 1e4,
            error_bound: 100.0,
            reference: ReferenceKind::Step,
            reference_shape: Shape::default(),
            integral: false,
            sample_rate: None,
            limits: Limits::free(model.info()),
        }
    }

    /// Applies the actuator limits declared in the spec (no change for a spec without them).
    pub fn spec_limits(&mut self, model: &dyn Model) {
        self.limits = Limits::from_spec(model.info());
    }

    /// Sets a parameter by name in both the plant and the controller.
    pub fn set_param(&mut self, model: &dyn Model, name: &str, value: f64) -> Result<(), String> {
        let info = model.info();
        let i = info
            .param_names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| format!("model {} has no parameter `{name}`", info.name))?;
        self.plant_params[i] = value;
        self.ctrl_params[i] = value;
        Ok(())
    }

    /// The controller's parameters become the plant's scaled by (1 + pct/100): a uniform modelling error.
    pub fn model_error(&mut self, pct: f64) {
        self.ctrl_params = self
            .plant_params
            .iter()
            .map(|p| p * (1.0 + pct / 100.0))
            .collect();
    }
}

/// Which integrator a run uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Integrator {
    /// Fixed-step classical Runge-Kutta with [`Config::dt`].
    Rk4,
    /// Adaptive Dormand-Prince 5(4) with this relative tolerance (absolute tolerance 1e-3 of it).
    Dp45 { rtol: f64 },
}

impl std::str::FromStr for Integrator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rk4" => Ok(Integrator::Rk4),
            "dp45" => Ok(Integrator::Dp45 { rtol: 1e-8 }),
            other => Err(format!(
                "unknown integrator `{other}` (expected rk4 or dp45)"
            )),
        }
    }
}

/// Default crossovers: the spec's `[scenario.crossover]` (the tri-rotor's: 2 rad/s on attitude, 1 rad/s on position, trirotor-reference.md section 5), 1 rad/s for every output it does not name.
pub fn default_wc(model: &dyn Model) -> Vec<f64> {
    let info = model.info();
    let mut wc = vec![1.0; info.output_names.len()];
    for &(i, w) in info.scenario.map_or(&[][..], |sc| sc.crossover) {
        wc[i] = w;
    }
    wc
}

/// Initial plant and actuator state and output reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub x0: Vec<f64>,
    pub xa0: Vec<f64>,
    pub y_ref: Vec<f64>,
}

/// The actuator normal-form coordinates (y_a, 0, ..., 0) per channel, into `target`: the actuators at rest at outputs `ya`.
pub(crate) fn trim_target(ra: &[usize], ya: &[f64], target: &mut [f64]) {
    let mut row = 0;
    for (i, &r) in ra.iter().enumerate() {
        target[row] = ya[i];
        target[row + 1..row + r].fill(0.0);
        row += r;
    }
}

/// Actuator state whose actuator normal-form coordinates are (y_a, 0, ..., 0): Newton on act_t from 0 (act_t is the identity for the tri-rotor, so one step).
fn actuator_state_for(model: &dyn Model, ya: &[f64], p: &[f64]) -> Result<Vec<f64>, String> {
    let info = model.info();
    let na = info.actuator_state_names.len();
    let mut target = vec![0.0; na];
    trim_target(info.actuator_relative_degrees, ya, &mut target);
    let id = Function::T(System::Actuator);
    let at = |xa: &[f64], out: &mut [f64]| {
        let a = Args {
            xa,
            p,
            ..Default::default()
        };
        model
            .call_fn(id, &a, out)
            .map_err(|e| format!("{}: {e}", id.name()))
    };
    let mut xa = vec![0.0; na];
    Newton::new(na)
        .solve(at, &target, &mut xa)
        .map_err(|e| match e {
            NewtonError::Eval(m) => m,
            e => format!("actuator trim: Newton on act_t: {e}"),
        })?;
    Ok(xa)
}

/// Actuator trim for plant input u: reference(u) turned into actuator states.
fn trim(model: &dyn Model, u: &[f64], p: &[f64]) -> Result<Vec<f64>, String> {
    let ya = call(
        model,
        "reference",
        &Args {
            u,
            p,
            ..Default::default()
        },
    )?;
    actuator_state_for(model, &ya, p)
}

/// The state with the outputs of `x0` and all their derivatives zero, found by Newton's method on the normal-form coordinates T(x);
/// `None` when T does not determine the state (zero dynamics) or Newton does not converge.
fn rest_state(model: &dyn Model, p: &[f64], x0: &[f64]) -> Option<Vec<f64>> {
    let info = model.info();
    let n = x0.len();
    let id = Function::T(System::Plant);
    fn at<'a>(x: &'a [f64], p: &'a [f64]) -> Args<'a> {
        Args {
            x,
            p,
            ..Default::default()
        }
    }
    let mut target = crate::eval::call(model, id, &at(x0, p)).ok()?;
    if target.len() != n {
        return None;
    }
    let mut row = 0;
    for &r in info.relative_degrees {
        target[row + 1..row + r].iter_mut().for_each(|v| *v = 0.0);
        row += r;
    }
    let t = |x: &[f64], out: &mut [f64]| model.call_fn(id, &at(x, p), out);
    let mut x = x0.to_vec();
    Newton::new(n).solve(t, &target, &mut x).ok()?;
    Some(x)
}

/// The scenario of the module doc.
pub fn scenario(model: &dyn Model, cfg: &Config) -> Result<Scenario, String> {
    let info = model.info();
    let n = info.state_names.len();
    let p = &cfg.plant_params[..];
    let alpha = |x: &[f64]| {
        call(
            model,
            "alpha",
            &Args {
                x,
                p,
                ..Default::default()
            },
        )
    };
    let spec_scenario = info
        .scenario
        .filter(|sc| !sc.initial.is_empty() || !sc.reference.is_empty());
    let (x0, y_ref, x_trim) = if let Some(sc) = spec_scenario {
        // The spec's scenario: its initial state (others 0), its reference (other outputs held), the actuators at their steady state for its trim state.
        let mut x0 = vec![0.0; n];
        for &(i, v) in sc.initial {
            x0[i] = v;
        }
        let mut y_ref = call(
            model,
            "h",
            &Args {
                x: &x0,
                p,
                ..Default::default()
            },
        )?;
        for &(i, v) in sc.reference {
            y_ref[i] = v;
        }
        let mut trim = if sc.trim.is_empty() {
            x0.clone()
        } else {
            vec![0.0; n]
        };
        for &(i, v) in sc.trim {
            trim[i] = v;
        }
        (x0, y_ref, trim)
    } else {
        let mut x0 = vec![0.0; n];
        if alpha(&x0).is_err() {
            x0 = vec![0.1; n];
        }
        // Start at rest: the same outputs with every output derivative zero (an equilibrium, e.g. the levitated ball's balancing current), where T(x) determines the state.
        if let Some(x) = rest_state(model, p, &x0).filter(|x| alpha(x).is_ok()) {
            x0 = x;
        }
        let y0 = call(
            model,
            "h",
            &Args {
                x: &x0,
                p,
                ..Default::default()
            },
        )?;
        let y_ref = y0.iter().map(|y| y + 0.2).collect();
        (x0.clone(), y_ref, x0)
    };
    let xa0 = if !info.has_actuators || cfg.from_rest {
        vec![0.0; info.actuator_state_names.len()]
    } else {
        let u = alpha(&x_trim).map_err(|e| format!("hover input: {e}"))?;
        trim(model, &u, p)?
    };
    Ok(Scenario { x0, xa0, y_ref })
}

/// One-line summary of a run (DESIGN.md section 4).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub case: u8,
    pub diverged: bool,
    pub t_diverged: Option<f64>,
    pub settling_time_s: Option<f64>,
    pub final_error: f64,
    pub singular: bool,
    /// Case 3: max over samples from [`INNER_SKIP`] s on of max_j |y_aj - y_dj|.
    pub inner_error_max: Option<f64>,
    /// Why the run ended early, if it did.
    pub message: Option<String>,
    /// Per output channel, the loop-shaping margins of the outer controller (LSDP only).
    pub outer_margins: Vec<Option<outer::LsdpMargins>>,
    /// The reference's name (`step`, `smooth`, `circle`, `figure8` or the CSV path).
    pub reference: String,
    /// Per output, the RMS and the largest |y - y_d(t)| over the samples.
    pub tracking_rms: Vec<f64>,
    pub tracking_max: Vec<f64>,
    /// Per actuator input (by name), the time its command was saturated (sample count times the output spacing); empty without limits.
    pub saturation_time_s: Vec<(String, f64)>,
    /// Per bounded actuator state, the time it sat at a bound.
    pub state_limit_time_s: Vec<(String, f64)>,
    pub integral: bool,
    /// Controller sample rate, None for continuous time.
    pub sample_rate_hz: Option<f64>,
}

/// Case 3's inner-error metric skips the first 0.05 s: the scenario starts the actuators at trim, not at y_d(0), and that initial mismatch is the same whatever c is; after 0.05 s the metric shows how far it has decayed (as exp(-c t)) plus the tracking lag.
pub const INNER_SKIP: f64 = 0.05;

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

impl Summary {
    pub fn json(&self) -> serde_json::Value {
        let named = |list: &[(String, f64)]| {
            serde_json::Value::Object(
                list.iter()
                    .map(|(n, v)| (n.clone(), serde_json::json!(v)))
                    .collect(),
            )
        };
        serde_json::json!({
            "case": self.case,
            "diverged": self.diverged,
            "t_diverged": self.t_diverged,
            "settling_time_s": self.settling_time_s,
            "final_error": finite_or_null(self.final_error),
            "singular": self.singular,
            "inner_error_max": self.inner_error_max,
            "outer_gamma_min": self.outer_margins.iter().map(|m| m.map(|m| m.gamma_min)).collect::<Vec<_>>(),
            "outer_epsilon_max": self.outer_margins.iter().map(|m| m.map(|m| m.epsilon_max)).collect::<Vec<_>>(),
            "reference": self.reference,
            "tracking_rms": self.tracking_rms.iter().map(|v| finite_or_null(*v)).collect::<Vec<_>>(),
            "tracking_max": self.tracking_max.iter().map(|v| finite_or_null(*v)).collect::<Vec<_>>(),
            "saturation_time_s": named(&self.saturation_time_s),
            "state_limit_time_s": named(&self.state_limit_time_s),
            "integral": self.integral,
            "sample_rate_hz": self.sample_rate_hz,
        })
    }
}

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
    pub summary: Summary,
}

/// Checks a case against the model before a run.
fn check_case(info: &feedlin_model::ModelInfo, cfg: &Config) -> Result<(), String> {
    if !(1..=4).contains(&cfg.case) {
        return Err(format!("case must be 1 to 4, not {}", cfg.case));
    }
    if cfg.case >= 2 && !info.has_actuators {
        return Err(format!(
            "case {} needs actuator dynamics; model {} has none",
            cfg.case, info.name
        ));
    }
    if cfg.case == 3 && !info.has_reference {
        return Err(format!(
            "case 3 needs an [actuators.reference] map; model {} has none",
            info.name
        ));
    }
    if cfg.case == 3 && info.actuator_relative_degrees.iter().any(|&r| r > 2) {
        return Err("case 3 supports actuator relative degree 1 or 2 (see the module doc)".into());
    }
    Ok(())
}

/// Builds the closed loop of a run: outer design (discretised for a sampled controller), reference, buffers.
fn setup<'a>(model: &'a dyn Model, cfg: &'a Config, sc: &Scenario) -> Result<Closed<'a>, String> {
    let info = model.info();
    let degrees = if cfg.case == 4 {
        info.full_relative_degrees
    } else {
        info.relative_degrees
    };
    let wc = cfg.wc.clone().unwrap_or_else(|| default_wc(model));
    let mut outer = Outer::design(cfg.controller, degrees, &wc, cfg.integral)?;
    if let Some(rate) = cfg.sample_rate {
        if !(rate > 0.0 && rate.is_finite()) {
            return Err(format!("sample rate {rate} must be positive"));
        }
        outer.discretise(1.0 / rate);
    }
    let y0 = call(
        model,
        "h",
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
    let nf = if cfg.case == 3 {
        info.actuator_relative_degrees
            .iter()
            .filter(|&&r| r == 2)
            .count()
    } else {
        0
    };
    Ok(Closed::new(model, cfg, outer, traj, nf))
}

/// The closed loop of a run and its initial state (plant, actuators, controller, filters), for benchmarks and tests of the right-hand side.
pub fn closed_loop<'a>(
    model: &'a dyn Model,
    cfg: &'a Config,
) -> Result<(Closed<'a>, Vec<f64>), String> {
    check_case(model.info(), cfg)?;
    let sc = scenario(model, cfg)?;
    let cl = setup(model, cfg, &sc)?;
    let s0 = initial_state(&cl, &sc);
    Ok((cl, s0))
}

fn initial_state(cl: &Closed<'_>, sc: &Scenario) -> Vec<f64> {
    let mut s0 = sc.x0.clone();
    if cl.uses_actuators() {
        s0.extend(&sc.xa0);
    }
    s0.extend(std::iter::repeat_n(0.0, cl.nk + cl.nf));
    s0
}

/// Runs one case on `model`.
pub fn simulate(model: &dyn Model, cfg: &Config) -> Result<Run, String> {
    let info = model.info();
    check_case(info, cfg)?;
    let sc = scenario(model, cfg)?;
    let cl = setup(model, cfg, &sc)?;
    let (n, na) = (cl.n, cl.na);
    let mut s0 = initial_state(&cl, &sc);
    let stop: RefCell<Option<Stop>> = RefCell::new(None);
    let mut run = Run {
        t: vec![],
        y: vec![],
        x: vec![],
        xa: vec![],
        u: vec![],
        ua: vec![],
        yd: vec![],
        y_des: vec![],
        y_ref: sc.y_ref.clone(),
        summary: Summary {
            case: cfg.case,
            diverged: false,
            t_diverged: None,
            settling_time_s: None,
            final_error: f64::NAN,
            singular: false,
            inner_error_max: None,
            message: None,
            outer_margins: cl.outer.margins.clone(),
            reference: cfg.reference.name(),
            tracking_rms: vec![],
            tracking_max: vec![],
            saturation_time_s: vec![],
            state_limit_time_s: vec![],
            integral: cfg.integral,
            sample_rate_hz: cfg.sample_rate,
        },
    };
    let mut ya_rows: Vec<Vec<f64>> = Vec::new();
    let (mut sat, mut at_lim) = (vec![0usize; cl.limits.input.len()], vec![0usize; na]);
    let stride = cl.traj.order + 1;
    let sampled = cfg.sample_rate.is_some();
    // Checks the bounds at a sample and records it; in a sampled run the commands are the held ones.
    let mut record = |t: f64, s: &[f64]| -> Result<(), Stop> {
        let x = &s[..n];
        if let Some(i) = (0..n).find(|&i| x[i].abs() > cfg.state_bound) {
            return Err(Stop::Diverged(format!(
                "state {} = {:.3e} exceeds {:e} at t = {t:.3} s",
                info.state_names[i], x[i], cfg.state_bound
            )));
        }
        let mut b = cl.buf.borrow_mut();
        if sampled {
            cl.measure(t, s, &mut b)?;
        } else {
            cl.control(t, s, &mut b)?;
        }
        let y_des: Vec<f64> = b.yr.iter().step_by(stride).copied().collect();
        if let Some(i) = (0..b.y.len()).find(|&i| (b.y[i] - y_des[i]).abs() > cfg.error_bound) {
            return Err(Stop::Diverged(format!(
                "output {} error {:.3e} exceeds {} at t = {t:.3} s",
                info.output_names[i],
                b.y[i] - y_des[i],
                cfg.error_bound
            )));
        }
        run.t.push(t);
        run.x.push(x.to_vec());
        let act = cl.uses_actuators();
        run.xa.push(if act { b.xa.clone() } else { vec![] });
        run.y.push(b.y.clone());
        run.y_des.push(y_des);
        run.u.push(b.u.clone());
        run.ua.push(if act { b.ua.clone() } else { vec![] });
        let case3 = cfg.case == 3;
        run.yd.push(if case3 { b.yd.clone() } else { vec![] });
        ya_rows.push(if case3 { b.ya.clone() } else { vec![] });
        if act {
            sat.iter_mut()
                .zip(&b.ua_saturated)
                .for_each(|(c, s)| *c += usize::from(*s));
            at_lim
                .iter_mut()
                .zip(&b.xa_at_limit)
                .for_each(|(c, s)| *c += usize::from(*s));
        }
        Ok(())
    };
    // The recorder borrows the run's rows until the integration ends.
    let ended = {
        let record = &mut record;
        integrate(&cl, &mut s0, &stop, record)?
    };
    finish(
        model,
        cfg,
        &sc,
        &cl,
        &mut run,
        &ya_rows,
        ended,
        stop.into_inner(),
    )?;
    let limit_times = |counts: &[usize], names: &[&str], lims: &[(f64, f64)]| {
        counts
            .iter()
            .zip(names)
            .zip(lims)
            .filter(|(_, (a, b))| a.is_finite() || b.is_finite())
            .map(|((c, n), _)| (n.to_string(), *c as f64 * cfg.output_dt))
            .collect::<Vec<_>>()
    };
    if cl.uses_actuators() {
        run.summary.saturation_time_s =
            limit_times(&sat, info.actuator_input_names, &cl.limits.input);
        run.summary.state_limit_time_s =
            limit_times(&at_lim, info.actuator_state_names, &cl.limits.state);
    }
    Ok(run)
}

/// Where and how a run ended early: the integrator's time, and whether an event came from outside the right-hand side (overflow).
type Ended = Option<(f64, Option<String>)>;

/// Runs the continuous-time or sampled-data loop from `s0`, calling `record` on the output grid.
fn integrate(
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
    let mut on_sample = |t: f64, s: &[f64]| -> Result<(), String> { record(t, s).map_err(keep) };
    let mut span = Span::new(0.0, cfg.t_end, cfg.output_dt);
    // A backstop against overflow between samples; the physical bounds are checked per sample.
    span.max_abs = 1e12;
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
    Ok(traj.event.map(|ev| {
        let outside = match ev.kind {
            EventKind::RhsFailed(_) => None,
            k => Some(format!("{k:?}")),
        };
        (ev.t, outside)
    }))
}

/// Fills the summary: how the run ended, final error, settling, tracking and inner errors.
#[allow(clippy::too_many_arguments, reason = "the pieces of one finished run")]
fn finish(
    model: &dyn Model,
    cfg: &Config,
    sc: &Scenario,
    cl: &Closed<'_>,
    run: &mut Run,
    ya_rows: &[Vec<f64>],
    ended: Ended,
    stop: Option<Stop>,
) -> Result<(), String> {
    let sm = &mut run.summary;
    let t_end = ended.as_ref().map(|e| e.0);
    match (&stop, &ended) {
        (Some(Stop::Singular(m)), _) => {
            sm.singular = true;
            sm.message = Some(format!(
                "control law cannot be evaluated at t = {:.3} s: {m}",
                t_end.unwrap_or(0.0)
            ));
        }
        (Some(Stop::Diverged(m)), _) => {
            sm.diverged = true;
            sm.t_diverged = t_end;
            sm.message = Some(format!("diverged: {m}"));
        }
        (None, Some((t, kind))) => {
            // Overflow or non-finite state between samples.
            sm.diverged = true;
            sm.t_diverged = Some(*t);
            let kind = kind.clone().unwrap_or_default();
            sm.message = Some(format!("diverged: {kind} at t = {t:.3} s"));
        }
        (None, None) => {}
    }
    // Final error from the last known state; with no samples, from the initial state.
    let (last_y, last_des) = match (run.y.last(), run.y_des.last()) {
        (Some(y), Some(d)) => (y.clone(), d.clone()),
        _ => (
            call(
                model,
                "h",
                &Args {
                    x: &sc.x0,
                    p: &cfg.plant_params,
                    ..Default::default()
                },
            )?,
            cl.traj.values(0.0),
        ),
    };
    sm.final_error = last_y
        .iter()
        .zip(&last_des)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    if !sm.diverged && !sm.singular {
        sm.settling_time_s = settling_time_tracking(&run.t, &run.y, &run.y_des, &sc.y_ref);
    }
    let no = sc.y_ref.len();
    let k = run.t.len().max(1) as f64;
    sm.tracking_rms = (0..no)
        .map(|i| {
            let ss: f64 = run
                .y
                .iter()
                .zip(&run.y_des)
                .map(|(y, d)| (y[i] - d[i]).powi(2))
                .sum();
            (ss / k).sqrt()
        })
        .collect();
    sm.tracking_max = (0..no)
        .map(|i| {
            run.y
                .iter()
                .zip(&run.y_des)
                .map(|(y, d)| (y[i] - d[i]).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    if cfg.case == 3 {
        sm.inner_error_max = run
            .t
            .iter()
            .zip(&run.yd)
            .zip(ya_rows)
            .filter(|((t, _), _)| **t >= INNER_SKIP)
            .map(|((_, yd), ya)| {
                yd.iter()
                    .zip(ya)
                    .map(|(d, a)| (a - d).abs())
                    .fold(0.0, f64::max)
            })
            .reduce(f64::max);
    }
    Ok(())
}

/// [`settling_time`] against a moving reference: the last sample time at which any |y_i - y_d,i(t)| exceeds SETTLING_BAND times output i's step from its start to the final reference (the largest step where an output's is zero); None if outside at the end.
pub fn settling_time_tracking(
    t: &[f64],
    y: &[Vec<f64>],
    y_des: &[Vec<f64>],
    y_ref: &[f64],
) -> Option<f64> {
    let y0 = y.first()?;
    let steps: Vec<f64> = y0.iter().zip(y_ref).map(|(a, b)| (b - a).abs()).collect();
    let largest = steps.iter().fold(0.0f64, |m, s| m.max(*s));
    let band: Vec<f64> = steps
        .iter()
        .map(|&s| SETTLING_BAND * if s > 0.0 { s } else { largest })
        .collect();
    let outside = |k: usize| (0..y_ref.len()).any(|i| (y[k][i] - y_des[k][i]).abs() > band[i]);
    match (0..t.len()).rev().find(|&k| outside(k)) {
        None => Some(t[0]),
        Some(k) if k + 1 == t.len() => None,
        Some(k) => Some(t[k]),
    }
}

/// Last sample time at which any output is outside SETTLING_BAND times its reference step (the step of an output whose reference equals its start is taken as the largest step), or None if it is still outside at the end.
pub fn settling_time(t: &[f64], y: &[Vec<f64>], y_ref: &[f64]) -> Option<f64> {
    let des = vec![y_ref.to_vec(); y.len()];
    settling_time_tracking(t, y, &des, y_ref)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_time_is_last_exit_from_band() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let y = vec![vec![0.0], vec![1.1], vec![0.99], vec![1.0]];
        assert_eq!(settling_time(&t, &y, &[1.0]), Some(1.0));
        let y = vec![vec![0.0], vec![1.1], vec![0.99], vec![0.9]];
        assert_eq!(settling_time(&t, &y, &[1.0]), None);
    }

    #[test]
    fn trirotor_trim_is_hover_equilibrium() {
        let m = crate::find("trirotor").unwrap();
        let cfg = Config::new(m, 2);
        let sc = scenario(m, &cfg).unwrap();
        let p = &cfg.plant_params;
        let u = call(
            m,
            "drive",
            &Args {
                xa: &sc.xa0,
                p,
                ..Default::default()
            },
        )
        .unwrap();
        let mut hover = vec![0.0; 12];
        hover[11] = 5.0;
        let xd = call(
            m,
            "xdot",
            &Args {
                x: &hover,
                u: &u,
                p,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(xd.iter().all(|v| v.abs() < 1e-9), "{xd:?}");
        // Reference section 1: w_m = sqrt(M g / (3 kf cos a_s0)), a_s0 = atan(kt / (l kf)).
        let get = |n: &str| p[m.info().param_names.iter().position(|s| *s == n).unwrap()];
        let a0 = (get("kt") / (get("l") * get("kf"))).atan();
        let w = (get("M") * get("g") / (3.0 * get("kf") * a0.cos())).sqrt();
        for i in 0..3 {
            assert!((sc.xa0[i] - w).abs() < 1e-9 * w, "{} vs {w}", sc.xa0[i]);
            assert!((sc.xa0[3 + i] - a0).abs() < 1e-12);
        }
    }
}
