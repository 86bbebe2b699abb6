//! The closed loop of one run: generated-function indices resolved once, preallocated buffers, and the right-hand side (control law, actuator limits, plant and controller rates) evaluated without allocation or name lookup.
//!
//! [`Closed::control`] computes the commands from a state (the whole controller: outer law, u',
//! inner loop, saturation); [`Closed::plant_rate`] the plant and actuator rates for given
//! commands. The continuous-time loop calls both at every evaluation; the sampled-data loop
//! ([`super::sampled`]) calls `control` at the sample instants and holds the commands.
//!
//! Actuator limits ([`Limits`]): actuator commands saturate at their bounds; a bounded actuator
//! state is a hard stop: every use of the state sees it clamped to its bounds, and its rate is
//! set to zero while it pushes outwards at a bound, so the state stays there (up to one
//! integration step of overshoot, which the clamp hides) until the dynamics turn it back.

use super::reference::Trajectory;
use super::{inner, Case, Config, Outer};
use crate::solve::{lu_solve, Newton, NewtonError};
use feedlin_model::{Args, Model, ModelInfo};
use std::cell::RefCell;

/// Why the right-hand side stopped.
#[derive(Clone, Debug)]
pub enum Stop {
    Singular(String),
    Diverged(String),
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.message())
    }
}

impl Stop {
    pub fn message(&self) -> &str {
        match self {
            Stop::Singular(m) | Stop::Diverged(m) => m,
        }
    }
}

/// Bounds per actuator input and state, (min, max), infinite where the spec declares none.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    pub input: Vec<(f64, f64)>,
    pub state: Vec<(f64, f64)>,
}

impl Limits {
    /// The spec's `[actuators.limits]`.
    pub fn from_spec(info: &ModelInfo) -> Limits {
        let mut l = Limits::free(info);
        for lim in info.actuator_limits {
            let slot = match lim.on {
                feedlin_model::LimitOn::Input => &mut l.input[lim.index],
                feedlin_model::LimitOn::State => &mut l.state[lim.index],
            };
            *slot = (lim.min, lim.max);
        }
        l
    }

    /// No bounds.
    pub fn free(info: &ModelInfo) -> Limits {
        let free = (f64::NEG_INFINITY, f64::INFINITY);
        Limits {
            input: vec![free; info.actuator_input_names.len()],
            state: vec![free; info.actuator_state_names.len()],
        }
    }

    /// No finite bound anywhere.
    pub fn is_free(&self) -> bool {
        self.input
            .iter()
            .chain(&self.state)
            .all(|(a, b)| a.is_infinite() && b.is_infinite())
    }
}

/// Indices of the generated functions a run uses, resolved from their typed ids here and nowhere else.
#[derive(Clone, Copy, Debug, Default)]
struct Ids {
    h: Option<usize>,
    t: Option<usize>,
    law: Option<usize>,
    xdot: Option<usize>,
    b: Option<usize>,
    beta: Option<usize>,
    b_dot: Option<usize>,
    beta_dot: Option<usize>,
    drive: Option<usize>,
    fa: Option<usize>,
    ga: Option<usize>,
    full_law: Option<usize>,
    full_t: Option<usize>,
    act_t: Option<usize>,
    act_alpha: Option<usize>,
    act_b: Option<usize>,
    act_beta: Option<usize>,
    reference: Option<usize>,
    reference_jacobian: Option<usize>,
    det: Option<usize>,
    full_det: Option<usize>,
}

impl Ids {
    fn resolve(info: &ModelInfo) -> Ids {
        use feedlin_model::{Function as F, System as S};
        let f = |id: F| info.index(id);
        Ids {
            h: f(F::H),
            t: f(F::T(S::Plant)),
            law: f(F::Law(S::Plant)),
            xdot: f(F::Xdot),
            b: f(F::B(S::Plant)),
            beta: f(F::Beta(S::Plant)),
            b_dot: f(F::BDot),
            beta_dot: f(F::BetaDot),
            drive: f(F::Drive),
            fa: f(F::Fa),
            ga: f(F::Ga),
            full_law: f(F::Law(S::Full)),
            full_t: f(F::T(S::Full)),
            act_t: f(F::T(S::Actuator)),
            act_alpha: f(F::Alpha(S::Actuator)),
            act_b: f(F::B(S::Actuator)),
            act_beta: f(F::Beta(S::Actuator)),
            reference: f(F::Reference),
            reference_jacobian: f(F::ReferenceJacobian),
            det: f(F::DetBeta(S::Plant)),
            full_det: f(F::DetBeta(S::Full)),
        }
    }
}

/// Every intermediate of one evaluation, allocated once per run.
#[derive(Default)]
pub struct Buf {
    /// Outputs h(x).
    pub y: Vec<f64>,
    /// Outer reference and its derivatives, `order + 1` per output.
    pub yr: Vec<f64>,
    z: Vec<f64>,
    v: Vec<f64>,
    /// Law output u (the plant input the outer loop asks for).
    u_law: Vec<f64>,
    /// Plant input applied (u_law in Case 1, drive(x_a) otherwise).
    pub u: Vec<f64>,
    /// Actuator command after saturation.
    pub ua: Vec<f64>,
    /// Per actuator input, whether the command was clamped.
    pub ua_saturated: Vec<bool>,
    /// Actuator state as the loop sees it (clamped to its limits).
    pub xa: Vec<f64>,
    /// Per actuator state, whether it sits at a bound.
    pub xa_at_limit: Vec<bool>,
    xdot: Vec<f64>,
    dxk: Vec<f64>,
    dxf: Vec<f64>,
    fa: Vec<f64>,
    ga: Vec<f64>,
    b: Vec<f64>,
    beta: Vec<f64>,
    y_top: Vec<f64>,
    v_dot: Vec<f64>,
    b_dot: Vec<f64>,
    beta_dot: Vec<f64>,
    rhs: Vec<f64>,
    /// Case 3: inner reference y_d = reference(u) and the tracked actuator outputs.
    pub yd: Vec<f64>,
    pub ya: Vec<f64>,
    jac: Vec<f64>,
    zeta_a: Vec<f64>,
    act_b: Vec<f64>,
    act_beta: Vec<f64>,
    va: Vec<f64>,
    gains: Vec<f64>,
    work: Vec<f64>,
    // Case 2's Newton iteration on act_t: its target, solution and work space.
    n_target: Vec<f64>,
    n_xa: Vec<f64>,
    newton: Newton,
    tmp: Vec<f64>,
}

/// The closed loop of one run.
pub struct Closed<'a> {
    pub m: &'a dyn Model,
    pub cfg: &'a Config,
    pub outer: Outer,
    pub traj: Trajectory,
    pub limits: Limits,
    /// Whether any limit is finite (otherwise the clamps are skipped).
    limited: bool,
    pub n: usize,
    pub na: usize,
    pub nk: usize,
    /// Number of command-filter states (Case 3 with r_a = 2).
    pub nf: usize,
    ra: Vec<usize>,
    ids: Ids,
    pub buf: RefCell<Buf>,
}

fn need(id: Option<usize>) -> Result<usize, Stop> {
    id.ok_or_else(|| Stop::Singular("the model lacks a generated function this case needs".into()))
}

impl<'a> Closed<'a> {
    /// Resolves the functions and allocates the buffers.
    pub fn new(
        m: &'a dyn Model,
        cfg: &'a Config,
        outer: Outer,
        traj: Trajectory,
        nf: usize,
    ) -> Closed<'a> {
        let info = m.info();
        let (n, na) = (info.state_names.len(), info.actuator_state_names.len());
        let (ny, nu, nua) = (
            info.output_names.len(),
            info.input_names.len(),
            info.actuator_input_names.len(),
        );
        let ra = info.actuator_relative_degrees.to_vec();
        let limits = cfg.limits.clone();
        let limited = cfg.case.uses_actuators() && !limits.is_free();
        let nzeta_a: usize = ra.iter().sum();
        let rmax = ra.iter().copied().max().unwrap_or(0).max(1);
        let nz = if cfg.case == Case::Classical {
            info.full_relative_degrees.iter().sum()
        } else {
            info.relative_degrees.iter().sum()
        };
        let z = |k: usize| vec![0.0; k];
        let buf = Buf {
            y: z(ny),
            yr: z(ny * (traj.order + 1)),
            z: z(nz),
            v: z(ny),
            u_law: z(nu),
            u: z(nu),
            ua: z(nua),
            ua_saturated: vec![false; nua],
            xa: z(na),
            xa_at_limit: vec![false; na],
            xdot: z(n),
            dxk: z(outer.nk()),
            dxf: z(nf),
            fa: z(na),
            ga: z(na * nua),
            b: z(ny),
            beta: z(ny * nu),
            y_top: z(ny),
            v_dot: z(ny),
            b_dot: z(ny),
            beta_dot: z(ny * nu),
            rhs: z(nu.max(nua).max(na)),
            yd: z(nua),
            ya: z(nua),
            jac: z(nua * nu),
            zeta_a: z(nzeta_a),
            act_b: z(nua),
            act_beta: z(nua * nua),
            va: z(nua),
            gains: vec![cfg.inner_gain; rmax],
            work: z(3 * rmax + 3),
            n_target: z(na),
            n_xa: z(na),
            newton: Newton::new(na),
            tmp: z(n + na + outer.nk()),
        };
        Closed {
            m,
            cfg,
            nk: outer.nk(),
            outer,
            traj,
            limits,
            limited,
            n,
            na,
            nf,
            ra,
            ids: Ids::resolve(info),
            buf: RefCell::new(buf),
        }
    }

    /// Whether the actuators are simulated (cases 2-4).
    pub fn uses_actuators(&self) -> bool {
        self.cfg.case.uses_actuators()
    }

    /// Offset of the controller states in the state vector.
    pub fn off_k(&self) -> usize {
        self.n + if self.uses_actuators() { self.na } else { 0 }
    }

    /// Evaluates generated function `id` into `out`, with the plant's or the controller's parameters.
    fn call(
        &self,
        id: Option<usize>,
        a: Args<'_>,
        plant: bool,
        out: &mut [f64],
    ) -> Result<(), Stop> {
        let p = if plant {
            &self.cfg.plant_params
        } else {
            &self.cfg.ctrl_params
        };
        let id = need(id)?;
        self.m
            .call(id, &Args { p, ..a }, out)
            .map_err(|e| Stop::Singular(format!("{}: {e}", self.m.info().functions[id].name)))
    }

    /// det beta of the system whose law this case evaluates (the full system's in Case 4, else the plant's), with the controller's
    /// parameters, at state `s`; None where it is not finite. A sign change between samples means the run stepped across the singular set,
    /// where no sample need come close enough to it for the laws' guard to refuse.
    pub fn det_beta(&self, s: &[f64]) -> Option<f64> {
        let n = self.n;
        let (id, xa) = if self.cfg.case == Case::Classical {
            (self.ids.full_det, &s[n..n + self.na])
        } else {
            (self.ids.det, &s[..0])
        };
        let a = Args {
            x: &s[..n],
            xa,
            u: &[],
            xdot: &[],
            v: &[],
            p: &[],
        };
        let mut out = [0.0];
        self.call(id, a, false, &mut out).ok()?;
        out[0].is_finite().then_some(out[0])
    }

    /// The actuator state as the loop sees it, clamped to its limits, into `b.xa`.
    fn clamp_state(&self, xa: &[f64], b: &mut Buf) {
        b.xa.copy_from_slice(xa);
        if self.limited {
            for (i, v) in b.xa.iter_mut().enumerate() {
                let (lo, hi) = self.limits.state[i];
                b.xa_at_limit[i] = *v <= lo || *v >= hi;
                *v = v.clamp(lo, hi);
            }
        }
    }

    /// The whole controller at time `t` and state `s`: fills y, the references, the commands (u_law or ua, saturated), the applied u, x', and the controller and filter rates.
    pub fn control(&self, t: f64, s: &[f64], b: &mut Buf) -> Result<(), Stop> {
        let (n, na, nk) = (self.n, self.na, self.nk);
        if self.uses_actuators() {
            self.clamp_state(&s[n..n + na], b);
        }
        let off_k = self.off_k();
        let (xk, xf) = (&s[off_k..off_k + nk], &s[off_k + nk..off_k + nk + self.nf]);
        // The clamped actuator state is read while the rest of the buffers are written.
        let xa_vec = std::mem::take(&mut b.xa);
        let xa: &[f64] = if self.uses_actuators() { &xa_vec } else { &[] };
        let r = self.control_at(t, &s[..n], xa, xk, xf, b);
        b.xa = xa_vec;
        r
    }

    /// What the sampled-data loop records between control instants: y = h(x), the reference at t, the clamped actuator state and the applied plant input for the held commands.
    pub fn measure(&self, t: f64, s: &[f64], b: &mut Buf) -> Result<(), Stop> {
        let n = self.n;
        let x = &s[..n];
        self.traj.eval(t, &mut b.yr);
        if self.uses_actuators() {
            self.clamp_state(&s[n..n + self.na], b);
            let a = Args {
                x,
                xa: &b.xa,
                ..Default::default()
            };
            self.call(self.ids.drive, a, true, &mut b.u)?;
        } else {
            b.u.copy_from_slice(&b.u_law);
        }
        self.call(
            self.ids.h,
            Args {
                x,
                ..Default::default()
            },
            true,
            &mut b.y,
        )
    }

    /// The discrete controller update of one sample period `ts` after [`Closed::control`] at its start: controller states by the ZOH-discretised outer law, command filters exactly (p <- p + tau (1 - e^(-ts/tau)) p').
    pub fn discrete_update(&self, s: &mut [f64], ts: f64, b: &mut Buf) {
        let off_k = self.off_k();
        let stride = self.traj.order + 1;
        let (xk, xf) = s[off_k..].split_at_mut(self.nk);
        self.outer.step(xk, &b.y, &b.yr, stride, ts, &mut b.tmp);
        let tau = self.cfg.filter_tau;
        for (p, d) in xf.iter_mut().zip(&b.dxf) {
            *p += tau * (1.0 - (-ts / tau).exp()) * d;
        }
    }

    #[allow(clippy::too_many_arguments, reason = "state parts of one evaluation")]
    fn control_at(
        &self,
        t: f64,
        x: &[f64],
        xa: &[f64],
        xk: &[f64],
        xf: &[f64],
        b: &mut Buf,
    ) -> Result<(), Stop> {
        let ids = self.ids;
        let ax = Args {
            x,
            xa,
            ..Default::default()
        };
        // Measurements are physical, so they use the plant's parameters.
        self.call(ids.h, ax, true, &mut b.y)?;
        self.traj.eval(t, &mut b.yr);
        let stride = self.traj.order + 1;
        if self.outer.needs_z() {
            let zid = if self.cfg.case == Case::Classical {
                ids.full_t
            } else {
                ids.t
            };
            self.call(zid, ax, false, &mut b.z)?;
        }
        self.outer.v(xk, &b.z, &b.yr, stride, &mut b.v);
        match self.cfg.case {
            Case::PlantOnly => {
                self.call(ids.law, Args { v: &b.v, ..ax }, false, &mut b.u_law)?;
                b.u.copy_from_slice(&b.u_law);
                self.call(ids.xdot, Args { u: &b.u, ..ax }, true, &mut b.xdot)?;
            }
            Case::ActuatorsIgnored => {
                self.call(ids.law, Args { v: &b.v, ..ax }, false, &mut b.u_law)?;
                // The command goes straight to the actuators: the actuator input that would hold their outputs at reference(u) in steady state,
                // with no compensation of their dynamics (for unit-gain actuators such as the tri-rotor's, reference(u) itself).
                self.call(ids.reference, Args { u: &b.u_law, ..ax }, false, &mut b.yd)?;
                self.actuator_state_for(b)?;
                let xa_ss = std::mem::take(&mut b.n_xa);
                let r = self.call(ids.act_alpha, Args { xa: &xa_ss, ..ax }, false, &mut b.ua);
                b.n_xa = xa_ss;
                r?;
                self.call(ids.drive, ax, true, &mut b.u)?;
                self.call(ids.xdot, Args { u: &b.u, ..ax }, true, &mut b.xdot)?;
            }
            Case::TwoStage => {
                self.call(ids.law, Args { v: &b.v, ..ax }, false, &mut b.u_law)?;
                self.call(ids.drive, ax, true, &mut b.u)?;
                self.call(ids.xdot, Args { u: &b.u, ..ax }, true, &mut b.xdot)?;
                self.two_stage(ax, xk, xf, b)?;
            }
            Case::Classical => {
                self.call(ids.full_law, Args { v: &b.v, ..ax }, false, &mut b.ua)?;
                self.call(ids.drive, ax, true, &mut b.u)?;
                self.call(ids.xdot, Args { u: &b.u, ..ax }, true, &mut b.xdot)?;
            }
        }
        if self.limited {
            for (i, u) in b.ua.iter_mut().enumerate() {
                let (lo, hi) = self.limits.input[i];
                b.ua_saturated[i] = *u < lo || *u > hi;
                *u = u.clamp(lo, hi);
            }
        }
        self.outer.deriv(xk, &b.y, &b.yr, stride, &mut b.dxk);
        Ok(())
    }

    /// Case 2: the actuator state whose normal-form coordinates are (y_d, 0, ...), by Newton's method on act_t from 0; into `b.n_xa`.
    fn actuator_state_for(&self, b: &mut Buf) -> Result<(), Stop> {
        super::scenario::trim_target(&self.ra, &b.yd, &mut b.n_target);
        let at = |xa: &[f64], out: &mut [f64]| {
            self.call(
                self.ids.act_t,
                Args {
                    xa,
                    ..Default::default()
                },
                false,
                out,
            )
        };
        b.n_xa.fill(0.0);
        b.newton
            .solve(at, &b.n_target, &mut b.n_xa)
            .map_err(|e| match e {
                NewtonError::Eval(stop) => stop,
                e => Stop::Singular(format!("actuator trim: Newton on act_t: {e}")),
            })
    }

    /// Case 3's inner loop: u_a into `b.ua`, the command-filter rates into `b.dxf`, y_d and y_a recorded.
    fn two_stage(&self, ax: Args<'_>, xk: &[f64], xf: &[f64], b: &mut Buf) -> Result<(), Stop> {
        let ids = self.ids;
        let m = b.u_law.len();
        let stride = self.traj.order + 1;
        // Top derivatives y^(r) = b + beta u_applied, for v' of a static controller.
        self.call(ids.b, ax, false, &mut b.b)?;
        self.call(ids.beta, ax, false, &mut b.beta)?;
        for i in 0..m {
            let mut acc = 0.0;
            for j in 0..m {
                acc += b.beta[i * m + j] * b.u[j];
            }
            b.y_top[i] = b.b[i] + acc;
        }
        self.outer
            .v_dot(xk, &b.y, &b.z, &b.yr, stride, &b.y_top, &mut b.v_dot);
        self.call(
            ids.b_dot,
            Args {
                xdot: &b.xdot,
                ..ax
            },
            false,
            &mut b.b_dot,
        )?;
        self.call(
            ids.beta_dot,
            Args {
                xdot: &b.xdot,
                ..ax
            },
            false,
            &mut b.beta_dot,
        )?;
        for i in 0..m {
            let mut acc = 0.0;
            for j in 0..m {
                acc += b.beta_dot[i * m + j] * b.u_law[j];
            }
            b.rhs[i] = b.v_dot[i] - b.b_dot[i] - acc;
        }
        // u' = beta^-1 (v' - b' - beta' u), into rhs.
        lu_solve(&b.beta, &mut b.rhs[..m]).map_err(|e| Stop::Singular(format!("u': beta {e}")))?;
        self.call(ids.reference, Args { u: &b.u_law, ..ax }, false, &mut b.yd)?;
        self.call(
            ids.reference_jacobian,
            Args { u: &b.u_law, ..ax },
            false,
            &mut b.jac,
        )?;
        self.call(ids.act_t, ax, false, &mut b.zeta_a)?;
        self.call(ids.act_b, ax, false, &mut b.act_b)?;
        self.call(ids.act_beta, ax, false, &mut b.act_beta)?;
        let ma = b.yd.len();
        let (mut row, mut f) = (0, 0);
        for (i, &r) in self.ra.iter().enumerate() {
            let mut yd_dot = 0.0;
            for j in 0..m {
                yd_dot += b.jac[i * m + j] * b.rhs[j];
            }
            let mut d = [b.yd[i], yd_dot, 0.0];
            if r == 2 {
                let dd = (yd_dot - xf[f]) / self.cfg.filter_tau;
                b.dxf[f] = dd;
                d[2] = dd;
                f += 1;
            }
            let (g, w) = (&b.gains[..r], &mut b.work);
            b.va[i] = inner::backstep_in(&b.zeta_a[row..row + r], &d[..r + 1], g, w);
            b.ya[i] = b.zeta_a[row];
            row += r;
        }
        for i in 0..ma {
            b.ua[i] = b.va[i] - b.act_b[i];
        }
        lu_solve(&b.act_beta, &mut b.ua)
            .map_err(|e| Stop::Singular(format!("actuator law: act_beta {e}")))
    }

    /// Plant and actuator rates for the commands in `b` (u_law in Case 1, ua otherwise), into `dx[..n + na]`; recomputes x' unless `have_xdot`.
    pub fn plant_rate(
        &self,
        s: &[f64],
        b: &mut Buf,
        have_xdot: bool,
        dx: &mut [f64],
    ) -> Result<(), Stop> {
        let (n, na) = (self.n, self.na);
        let ids = self.ids;
        let x = &s[..n];
        if !self.uses_actuators() {
            if !have_xdot {
                let a = Args {
                    x,
                    u: &b.u_law,
                    ..Default::default()
                };
                self.call(ids.xdot, a, true, &mut b.xdot)?;
            }
            dx[..n].copy_from_slice(&b.xdot);
            return Ok(());
        }
        if !have_xdot {
            self.clamp_state(&s[n..n + na], b);
            let a = Args {
                x,
                xa: &b.xa,
                ..Default::default()
            };
            self.call(ids.drive, a, true, &mut b.u)?;
            self.call(ids.xdot, Args { u: &b.u, ..a }, true, &mut b.xdot)?;
        }
        dx[..n].copy_from_slice(&b.xdot);
        let a = Args {
            x,
            xa: &b.xa,
            ..Default::default()
        };
        self.call(ids.fa, a, true, &mut b.fa)?;
        self.call(ids.ga, a, true, &mut b.ga)?;
        let nua = b.ua.len();
        for i in 0..na {
            let mut acc = 0.0;
            for j in 0..nua {
                acc += b.ga[i * nua + j] * b.ua[j];
            }
            let mut r = b.fa[i] + acc;
            if self.limited {
                // A hard stop: no motion outwards at a bound.
                let (lo, hi) = self.limits.state[i];
                let xi = s[n + i];
                if (xi >= hi && r > 0.0) || (xi <= lo && r < 0.0) {
                    r = 0.0;
                }
            }
            dx[n + i] = r;
        }
        Ok(())
    }

    /// The continuous-time right-hand side: controller, plant, controller and filter rates.
    pub fn rhs(&self, t: f64, s: &[f64], dx: &mut [f64]) -> Result<(), Stop> {
        let mut b = self.buf.borrow_mut();
        self.control(t, s, &mut b)?;
        self.plant_rate(s, &mut b, true, dx)?;
        let off_k = self.off_k();
        dx[off_k..off_k + self.nk].copy_from_slice(&b.dxk);
        dx[off_k + self.nk..].copy_from_slice(&b.dxf);
        Ok(())
    }

    /// Initial value of the command filter: the exact y_d' at the initial state.
    pub fn filter_init(&self, s: &mut [f64]) -> Result<(), Stop> {
        if self.nf == 0 {
            return Ok(());
        }
        // With the filter at 0 the recorded y_d' is not affected, so evaluate once and read it back.
        let off = s.len() - self.nf;
        let mut dx = vec![0.0; s.len()];
        self.rhs(0.0, s, &mut dx)?;
        for k in 0..self.nf {
            // dxf = (y_d' - 0) / tau_f.
            s[off + k] = dx[off + k] * self.cfg.filter_tau;
        }
        Ok(())
    }
}
