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

pub mod inner;
pub mod outer;
pub mod report;
pub mod sweep;

use crate::eval::call_named as call;
use crate::integrate::{dp45, rk4, Dp45Options, EventKind, Span};
use feedlin_model::{Args, Model};
use nalgebra::{DMatrix, DVector};
use outer::{ControllerKind, Outer};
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
            t_end: 15.0,
            output_dt: 0.01,
            plant_params: p.clone(),
            ctrl_params: p,
            state_bound: 1e4,
            error_bound: 100.0,
        }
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

/// Default crossovers: tri-rotor 2 rad/s on attitude and 1 rad/s on position (trirotor-reference.md section 5), 1 rad/s elsewhere.
pub fn default_wc(model: &dyn Model) -> Vec<f64> {
    let info = model.info();
    if info.name == "trirotor" {
        vec![2.0, 2.0, 2.0, 1.0, 1.0, 1.0]
    } else {
        vec![1.0; info.output_names.len()]
    }
}

/// Initial plant and actuator state and output reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub x0: Vec<f64>,
    pub xa0: Vec<f64>,
    pub y_ref: Vec<f64>,
}

fn idx(names: &[&str], n: &str) -> Result<usize, String> {
    names
        .iter()
        .position(|s| *s == n)
        .ok_or_else(|| format!("no state `{n}`"))
}

/// Actuator state whose actuator normal-form coordinates are (y_a, 0, ..., 0): Newton on act_t with a finite-difference Jacobian (act_t is the identity for the tri-rotor, so one step).
fn actuator_state_for(model: &dyn Model, ya: &[f64], p: &[f64]) -> Result<Vec<f64>, String> {
    let info = model.info();
    let na = info.actuator_state_names.len();
    let ra = info.actuator_relative_degrees;
    let mut target = Vec::with_capacity(na);
    for (i, &r) in ra.iter().enumerate() {
        target.push(ya[i]);
        target.extend(std::iter::repeat_n(0.0, r - 1));
    }
    let at = |xa: &[f64]| {
        call(
            model,
            "act_t",
            &Args {
                xa,
                p,
                ..Default::default()
            },
        )
    };
    let mut xa = vec![0.0; na];
    for _ in 0..50 {
        let f0 = at(&xa)?;
        let res: Vec<f64> = f0.iter().zip(&target).map(|(a, b)| a - b).collect();
        let scale = target.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        if res.iter().all(|r| r.abs() < 1e-12 * scale) {
            return Ok(xa);
        }
        let mut j = DMatrix::zeros(na, na);
        for k in 0..na {
            let h = 1e-6 * (1.0 + xa[k].abs());
            let mut xp = xa.clone();
            xp[k] += h;
            let fp = at(&xp)?;
            for r in 0..na {
                j[(r, k)] = (fp[r] - f0[r]) / h;
            }
        }
        let step = j
            .lu()
            .solve(&DVector::from_vec(res))
            .ok_or("actuator trim: act_t Jacobian is singular")?;
        for k in 0..na {
            xa[k] -= step[k];
        }
    }
    Err("actuator trim: Newton on act_t did not converge".into())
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

/// The scenario of the module doc.
/// The state with the outputs of `x0` and all their derivatives zero, found by Newton's method on the normal-form coordinates T(x);
/// `None` when T does not determine the state (zero dynamics) or Newton does not converge.
fn rest_state(model: &dyn Model, p: &[f64], x0: &[f64]) -> Option<Vec<f64>> {
    let info = model.info();
    let n = x0.len();
    let t = |x: &[f64]| {
        call(
            model,
            "t",
            &Args {
                x,
                p,
                ..Default::default()
            },
        )
        .ok()
    };
    let mut target = t(x0)?;
    if target.len() != n {
        return None;
    }
    let mut row = 0;
    for &r in info.relative_degrees {
        target[row + 1..row + r].iter_mut().for_each(|v| *v = 0.0);
        row += r;
    }
    let mut x = x0.to_vec();
    for _ in 0..50 {
        let tx = t(&x)?;
        let res = DVector::from_iterator(n, tx.iter().zip(&target).map(|(a, b)| a - b));
        let scale = target.iter().chain(&tx).fold(1.0f64, |m, v| m.max(v.abs()));
        if res.amax() <= 1e-12 * scale {
            return x.iter().all(|v| v.is_finite()).then_some(x);
        }
        // Jacobian of T by central differences.
        let mut jac = DMatrix::zeros(n, n);
        for j in 0..n {
            let h = 1e-6 * x[j].abs().max(1.0);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += h;
            xm[j] -= h;
            let (tp, tm) = (t(&xp)?, t(&xm)?);
            for i in 0..n {
                jac[(i, j)] = (tp[i] - tm[i]) / (2.0 * h);
            }
        }
        let step = jac.lu().solve(&res)?;
        x.iter_mut().zip(step.iter()).for_each(|(xi, d)| *xi -= d);
    }
    None
}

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
    let (x0, y_ref, x_trim) = if info.name == "trirotor" {
        let s = info.state_names;
        let mut x0 = vec![0.0; n];
        for (name, v) in [
            ("phi", 0.2),
            ("theta", -0.2),
            ("psi", 0.3),
            ("x", 1.0),
            ("y", -1.0),
            ("z", 3.0),
        ] {
            x0[idx(s, name)?] = v;
        }
        let mut hover = vec![0.0; n];
        hover[idx(s, "z")?] = 5.0;
        (x0, vec![0.0, 0.0, 0.0, 0.0, 0.0, 5.0], hover)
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
}

/// Case 3's inner-error metric skips the first 0.05 s: the scenario starts the actuators at trim, not at y_d(0), and that initial mismatch is the same whatever c is; after 0.05 s the metric shows how far it has decayed (as exp(-c t)) plus the tracking lag.
pub const INNER_SKIP: f64 = 0.05;

impl Summary {
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "case": self.case,
            "diverged": self.diverged,
            "t_diverged": self.t_diverged,
            "settling_time_s": self.settling_time_s,
            "final_error": if self.final_error.is_finite() { serde_json::json!(self.final_error) } else { serde_json::Value::Null },
            "singular": self.singular,
            "inner_error_max": self.inner_error_max,
            "outer_gamma_min": self.outer_margins.iter().map(|m| m.map(|m| m.gamma_min)).collect::<Vec<_>>(),
            "outer_epsilon_max": self.outer_margins.iter().map(|m| m.map(|m| m.epsilon_max)).collect::<Vec<_>>(),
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
    /// Actuator commands (empty rows in Case 1).
    pub ua: Vec<Vec<f64>>,
    /// Case 3: inner reference y_d per sample.
    pub yd: Vec<Vec<f64>>,
    pub y_ref: Vec<f64>,
    pub summary: Summary,
}

/// Why the right-hand side stopped.
#[derive(Clone, Debug)]
enum Stop {
    Singular(String),
    Diverged(String),
}

/// What one evaluation of the closed loop gives.
struct Eval {
    y: Vec<f64>,
    u: Vec<f64>,
    ua: Vec<f64>,
    yd: Vec<f64>,
    ya: Vec<f64>,
}

struct Closed<'a> {
    m: &'a dyn Model,
    cfg: &'a Config,
    y_ref: Vec<f64>,
    outer: Outer,
    n: usize,
    na: usize,
    nk: usize,
    /// Number of command-filter states (Case 3 with r_a = 2).
    nf: usize,
    ra: Vec<usize>,
}

fn solve(a: &[f64], n: usize, rhs: &[f64]) -> Result<Vec<f64>, String> {
    let s = DMatrix::from_row_slice(n, n, a)
        .lu()
        .solve(&DVector::from_column_slice(rhs))
        .ok_or("matrix is singular")?;
    if s.iter().all(|v| v.is_finite()) {
        Ok(s.as_slice().to_vec())
    } else {
        Err("solution is not finite".into())
    }
}

impl Closed<'_> {
    fn uses_actuators(&self) -> bool {
        self.cfg.case >= 2
    }

    fn c(&self, name: &str, a: Args<'_>, plant: bool) -> Result<Vec<f64>, Stop> {
        let p = if plant {
            &self.cfg.plant_params
        } else {
            &self.cfg.ctrl_params
        };
        call(self.m, name, &Args { p, ..a }).map_err(Stop::Singular)
    }

    /// State derivative (written into `dx` when given) and the recorded quantities.
    fn eval(&self, s: &[f64], dx: Option<&mut [f64]>) -> Result<Eval, Stop> {
        let (n, na, nk) = (self.n, self.na, self.nk);
        let x = &s[..n];
        let xa = if self.uses_actuators() {
            &s[n..n + na]
        } else {
            &[][..]
        };
        let off_k = n + if self.uses_actuators() { na } else { 0 };
        let xk = &s[off_k..off_k + nk];
        let xf = &s[off_k + nk..off_k + nk + self.nf];
        let ax = Args {
            x,
            xa,
            ..Default::default()
        };
        // Measurements are physical, so they use the plant's parameters.
        let y = self.c("h", ax, true)?;
        let e: Vec<f64> = y.iter().zip(&self.y_ref).map(|(a, b)| a - b).collect();
        let full = self.cfg.case == 4;
        let z_name = if full { "full_t" } else { "t" };
        let z = if self.cfg.controller == ControllerKind::Place {
            self.c(z_name, ax, false)?
        } else {
            Vec::new()
        };
        let mut dz = z.clone();
        if !dz.is_empty() {
            let mut row = 0;
            for (i, &r) in self.outer.degrees.iter().enumerate() {
                dz[row] -= self.y_ref[i];
                row += r;
            }
        }
        let v = self.outer.v(xk, &e, &dz);
        let mut ev = Eval {
            y,
            u: Vec::new(),
            ua: Vec::new(),
            yd: Vec::new(),
            ya: Vec::new(),
        };
        let mut dxa = vec![0.0; na];
        let mut dxf = vec![0.0; self.nf];
        let x_dot;
        match self.cfg.case {
            1 => {
                ev.u = self.c("law", Args { v: &v, ..ax }, false)?;
                x_dot = self.c("xdot", Args { u: &ev.u, ..ax }, true)?;
            }
            2 => {
                let u = self.c("law", Args { v: &v, ..ax }, false)?;
                // The command goes straight to the actuators: the actuator input that would hold their outputs at reference(u) in steady state,
                // with no compensation of their dynamics (for unit-gain actuators such as the tri-rotor's, reference(u) itself).
                let ya = self.c("reference", Args { u: &u, ..ax }, false)?;
                let xa_ss = actuator_state_for(self.m, &ya, &self.cfg.ctrl_params)
                    .map_err(Stop::Singular)?;
                ev.ua = self.c("act_alpha", Args { xa: &xa_ss, ..ax }, false)?;
                ev.u = self.c("drive", ax, true)?;
                x_dot = self.c("xdot", Args { u: &ev.u, ..ax }, true)?;
            }
            3 => {
                let u = self.c("law", Args { v: &v, ..ax }, false)?;
                ev.u = self.c("drive", ax, true)?;
                x_dot = self.c("xdot", Args { u: &ev.u, ..ax }, true)?;
                ev.ua = self.two_stage(ax, &u, &x_dot, xk, &e, &z, xf, &mut dxf, &mut ev)?;
            }
            4 => {
                ev.ua = self.c("full_law", Args { v: &v, ..ax }, false)?;
                ev.u = self.c("drive", ax, true)?;
                x_dot = self.c("xdot", Args { u: &ev.u, ..ax }, true)?;
            }
            c => return Err(Stop::Singular(format!("no case {c}"))),
        }
        if let Some(dx) = dx {
            dx[..n].copy_from_slice(&x_dot);
            if self.uses_actuators() {
                let fa = self.c("fa", ax, true)?;
                let ga = self.c("ga", ax, true)?;
                let nua = ev.ua.len();
                for i in 0..na {
                    dxa[i] = fa[i] + (0..nua).map(|j| ga[i * nua + j] * ev.ua[j]).sum::<f64>();
                }
                dx[n..n + na].copy_from_slice(&dxa);
            }
            self.outer.deriv(xk, &e, &mut dx[off_k..off_k + nk]);
            dx[off_k + nk..].copy_from_slice(&dxf);
        }
        Ok(ev)
    }

    /// Case 3's inner loop: returns u_a, writes the command-filter derivative, records y_d and y_a.
    #[allow(clippy::too_many_arguments)]
    fn two_stage(
        &self,
        ax: Args<'_>,
        u: &[f64],
        x_dot: &[f64],
        xk: &[f64],
        e: &[f64],
        z: &[f64],
        xf: &[f64],
        dxf: &mut [f64],
        ev: &mut Eval,
    ) -> Result<Vec<f64>, Stop> {
        let m = u.len();
        // Top derivatives y^(r) = b + beta u_applied, for v' of a static controller.
        let b = self.c("b", ax, false)?;
        let beta = self.c("beta", ax, false)?;
        let y_top: Vec<f64> = (0..m)
            .map(|i| b[i] + (0..m).map(|j| beta[i * m + j] * ev.u[j]).sum::<f64>())
            .collect();
        let v_dot = self.outer.v_dot(xk, e, z, &y_top);
        let b_dot = self.c("b_dot", Args { xdot: x_dot, ..ax }, false)?;
        let beta_dot = self.c("beta_dot", Args { xdot: x_dot, ..ax }, false)?;
        let rhs: Vec<f64> = (0..m)
            .map(|i| v_dot[i] - b_dot[i] - (0..m).map(|j| beta_dot[i * m + j] * u[j]).sum::<f64>())
            .collect();
        let u_dot = solve(&beta, m, &rhs).map_err(|e| Stop::Singular(format!("u': beta {e}")))?;
        let yd = self.c("reference", Args { u, ..ax }, false)?;
        let jac = self.c("reference_jacobian", Args { u, ..ax }, false)?;
        let ma = yd.len();
        let yd_dot: Vec<f64> = (0..ma)
            .map(|i| (0..m).map(|j| jac[i * m + j] * u_dot[j]).sum())
            .collect();
        let zeta_a = self.c("act_t", ax, false)?;
        let act_b = self.c("act_b", ax, false)?;
        let act_beta = self.c("act_beta", ax, false)?;
        let mut va = Vec::with_capacity(ma);
        let (mut row, mut f) = (0, 0);
        for (i, &r) in self.ra.iter().enumerate() {
            let mut d = vec![yd[i], yd_dot[i]];
            if r == 2 {
                let dd = (yd_dot[i] - xf[f]) / self.cfg.filter_tau;
                dxf[f] = dd;
                d.push(dd);
                f += 1;
            }
            let c = vec![self.cfg.inner_gain; r];
            va.push(inner::backstep(&zeta_a[row..row + r], &d, &c));
            ev.ya.push(zeta_a[row]);
            row += r;
        }
        ev.yd = yd;
        let rhs: Vec<f64> = va.iter().zip(&act_b).map(|(a, b)| a - b).collect();
        solve(&act_beta, ma, &rhs)
            .map_err(|e| Stop::Singular(format!("actuator law: act_beta {e}")))
    }

    /// Initial value of the command filter: the exact y_d' at the initial state.
    fn filter_init(&self, s: &mut [f64]) -> Result<(), Stop> {
        if self.nf == 0 {
            return Ok(());
        }
        // With the filter at 0 the recorded y_d' is not affected, so evaluate once and read it back.
        let off = s.len() - self.nf;
        let mut dx = vec![0.0; s.len()];
        self.eval(s, Some(&mut dx))?;
        for k in 0..self.nf {
            // dxf = (y_d' - 0) / tau_f.
            s[off + k] = dx[off + k] * self.cfg.filter_tau;
        }
        Ok(())
    }
}

/// Runs one case on `model`.
pub fn simulate(model: &dyn Model, cfg: &Config) -> Result<Run, String> {
    let info = model.info();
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
    let ra = info.actuator_relative_degrees.to_vec();
    if cfg.case == 3 && ra.iter().any(|&r| r > 2) {
        return Err("case 3 supports actuator relative degree 1 or 2 (see the module doc)".into());
    }
    let sc = scenario(model, cfg)?;
    let degrees = if cfg.case == 4 {
        info.full_relative_degrees
    } else {
        info.relative_degrees
    };
    let wc = cfg.wc.clone().unwrap_or_else(|| default_wc(model));
    let outer = Outer::design(cfg.controller, degrees, &wc)?;
    let (n, na) = (info.state_names.len(), info.actuator_state_names.len());
    let nf = if cfg.case == 3 {
        ra.iter().filter(|&&r| r == 2).count()
    } else {
        0
    };
    let cl = Closed {
        m: model,
        cfg,
        y_ref: sc.y_ref.clone(),
        nk: outer.nk(),
        outer,
        n,
        na,
        nf,
        ra,
    };
    let mut s0 = sc.x0.clone();
    if cl.uses_actuators() {
        s0.extend(&sc.xa0);
    }
    s0.extend(std::iter::repeat_n(0.0, cl.nk + nf));
    let stop: RefCell<Option<Stop>> = RefCell::new(None);
    let mut run = Run {
        t: vec![],
        y: vec![],
        x: vec![],
        xa: vec![],
        u: vec![],
        ua: vec![],
        yd: vec![],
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
        },
    };
    let mut ya_rows: Vec<Vec<f64>> = Vec::new();
    let start = cl.filter_init(&mut s0);
    let traj = if let Err(st) = start {
        *stop.borrow_mut() = Some(st);
        None
    } else {
        let mut rhs = |_t: f64, s: &[f64], ds: &mut [f64]| -> Result<(), String> {
            cl.eval(s, Some(ds)).map(|_| ()).map_err(|st| {
                let msg = match &st {
                    Stop::Singular(m) | Stop::Diverged(m) => m.clone(),
                };
                stop.borrow_mut().get_or_insert(st);
                msg
            })
        };
        let mut on_sample = |t: f64, s: &[f64]| -> Result<(), String> {
            let fail = |st: Stop| {
                let msg = match &st {
                    Stop::Singular(m) | Stop::Diverged(m) => m.clone(),
                };
                stop.borrow_mut().get_or_insert(st);
                Err(msg)
            };
            let x = &s[..n];
            if let Some(i) = (0..n).find(|&i| x[i].abs() > cfg.state_bound) {
                return fail(Stop::Diverged(format!(
                    "state {} = {:.3e} exceeds {:e} at t = {t:.3} s",
                    info.state_names[i], x[i], cfg.state_bound
                )));
            }
            let ev = match cl.eval(s, None) {
                Ok(ev) => ev,
                Err(st) => return fail(st),
            };
            if let Some(i) =
                (0..ev.y.len()).find(|&i| (ev.y[i] - sc.y_ref[i]).abs() > cfg.error_bound)
            {
                return fail(Stop::Diverged(format!(
                    "output {} error {:.3e} exceeds {} at t = {t:.3} s",
                    info.output_names[i],
                    ev.y[i] - sc.y_ref[i],
                    cfg.error_bound
                )));
            }
            run.t.push(t);
            run.x.push(x.to_vec());
            run.xa.push(if cl.uses_actuators() {
                s[n..n + na].to_vec()
            } else {
                vec![]
            });
            run.y.push(ev.y);
            run.u.push(ev.u);
            run.ua.push(ev.ua);
            run.yd.push(ev.yd);
            ya_rows.push(ev.ya);
            Ok(())
        };
        let mut span = Span::new(0.0, cfg.t_end, cfg.output_dt);
        // A backstop against overflow between samples; the physical bounds are checked per sample.
        span.max_abs = 1e12;
        let traj = match cfg.integrator {
            Integrator::Rk4 => rk4(&mut rhs, &s0, &span, cfg.dt, Some(&mut on_sample)),
            Integrator::Dp45 { rtol } => {
                let opts = Dp45Options {
                    rtol,
                    atol: rtol * 1e-3,
                    h_max: cfg.output_dt,
                    ..Dp45Options::default()
                };
                dp45(&mut rhs, &s0, &span, &opts, Some(&mut on_sample))
            }
        };
        Some(traj.map_err(|e| e.to_string())?)
    };
    let stop = stop.into_inner();
    let sm = &mut run.summary;
    match (&stop, traj.as_ref().and_then(|t| t.event.as_ref())) {
        (Some(Stop::Singular(m)), ev) => {
            sm.singular = true;
            let t = ev.map(|e| e.t).unwrap_or(0.0);
            sm.message = Some(format!(
                "control law cannot be evaluated at t = {t:.3} s: {m}"
            ));
        }
        (Some(Stop::Diverged(m)), ev) => {
            sm.diverged = true;
            sm.t_diverged = ev.map(|e| e.t);
            sm.message = Some(format!("diverged: {m}"));
        }
        (None, Some(ev)) => {
            // Overflow or non-finite state between samples.
            sm.diverged = true;
            sm.t_diverged = Some(ev.t);
            sm.message = Some(format!("diverged: {:?} at t = {:.3} s", ev.kind, ev.t));
            debug_assert!(!matches!(ev.kind, EventKind::RhsFailed(_)));
        }
        (None, None) => {}
    }
    // Final error from the last known state; with no samples, from the initial state.
    let last_y = match run.y.last() {
        Some(y) => y.clone(),
        None => call(
            model,
            "h",
            &Args {
                x: &sc.x0,
                p: &cfg.plant_params,
                ..Default::default()
            },
        )?,
    };
    sm.final_error = last_y
        .iter()
        .zip(&sc.y_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    if !sm.diverged && !sm.singular {
        sm.settling_time_s = settling_time(&run.t, &run.y, &sc.y_ref);
    }
    if cfg.case == 3 {
        sm.inner_error_max = run
            .t
            .iter()
            .zip(&run.yd)
            .zip(&ya_rows)
            .filter(|((t, _), _)| **t >= INNER_SKIP)
            .map(|((_, yd), ya)| {
                yd.iter()
                    .zip(ya)
                    .map(|(d, a)| (a - d).abs())
                    .fold(0.0, f64::max)
            })
            .reduce(f64::max);
    }
    Ok(run)
}

/// Last sample time at which any output is outside SETTLING_BAND times its reference step (the step of an output whose reference equals its start is taken as the largest step), or None if it is still outside at the end.
pub fn settling_time(t: &[f64], y: &[Vec<f64>], y_ref: &[f64]) -> Option<f64> {
    let y0 = y.first()?;
    let steps: Vec<f64> = y0.iter().zip(y_ref).map(|(a, b)| (b - a).abs()).collect();
    let largest = steps.iter().fold(0.0f64, |m, s| m.max(*s));
    let band: Vec<f64> = steps
        .iter()
        .map(|&s| SETTLING_BAND * if s > 0.0 { s } else { largest })
        .collect();
    let outside = |k: usize| (0..y_ref.len()).any(|i| (y[k][i] - y_ref[i]).abs() > band[i]);
    match (0..t.len()).rev().find(|&k| outside(k)) {
        None => Some(t[0]),
        Some(k) if k + 1 == t.len() => None,
        Some(k) => Some(t[k]),
    }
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
