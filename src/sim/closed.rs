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
//! integration step of overshoot, which the clamp hides) until the dynamics turn it back; a
//! state with a rate bound (`[actuators.rate_limits]`, the hardware's slew rate) moves no faster.
//!
//! Case 3 under limits with [`LimitsMethod::Filter`] (the default) is command-filtered
//! backstepping ([`command_filter`]): the inner loop tracks the filtered references y_c (filter
//! states, exact derivatives) instead of reference(u), and the outer loop runs on the compensated
//! errors of [`Outer::v_compensated`], driven by dv = beta (u_c - u) with u_c the plant input that
//! y_c gives (drive of the actuator state whose normal-form coordinates are the filter's).

use super::command_filter::{self, ChannelBounds, FilterSettings};
use super::reference::Trajectory;
use super::{inner, Case, Config, LimitsMethod, Outer};
use crate::solve::{lu_solve, Newton, NewtonError};
use feedlin_model::{Args, Model, ModelInfo, TwoStageKernels};
use std::cell::RefCell;

mod lanes;
pub use lanes::Closed2;

/// The fraction of an actuator's achievable rate the command filter may ask for ([`Closed::achievable`]).
pub const RATE_MARGIN: f64 = 0.8;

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

/// Bounds per actuator input and state, and on each actuator state's rate, (min, max), infinite where the spec declares none.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    pub input: Vec<(f64, f64)>,
    pub state: Vec<(f64, f64)>,
    /// Rate bounds per actuator state [units per second] (`[actuators.rate_limits]`).
    pub rate: Vec<(f64, f64)>,
}

impl Limits {
    /// The spec's `[actuators.limits]` and the state entries of `[actuators.rate_limits]` (rate bounds on inputs are not used).
    pub fn from_spec(info: &ModelInfo) -> Limits {
        let mut l = Limits::free(info);
        for lim in info.actuator_limits {
            let slot = match lim.on {
                feedlin_model::LimitOn::Input => &mut l.input[lim.index],
                feedlin_model::LimitOn::State => &mut l.state[lim.index],
            };
            *slot = (lim.min, lim.max);
        }
        for lim in info.actuator_rate_limits {
            if lim.on == feedlin_model::LimitOn::State {
                l.rate[lim.index] = (lim.min, lim.max);
            }
        }
        l
    }

    /// No bounds.
    pub fn free(info: &ModelInfo) -> Limits {
        let free = (f64::NEG_INFINITY, f64::INFINITY);
        Limits {
            input: vec![free; info.actuator_input_names.len()],
            state: vec![free; info.actuator_state_names.len()],
            rate: vec![free; info.actuator_state_names.len()],
        }
    }

    /// No finite bound anywhere.
    pub fn is_free(&self) -> bool {
        self.input
            .iter()
            .chain(&self.state)
            .chain(&self.rate)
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
    n: Option<usize>,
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
            n: f(F::N),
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
    /// Case 3: inner reference (y_d = reference(u), or the filtered y_c with the command filter) and the tracked actuator outputs.
    pub yd: Vec<f64>,
    /// Case 3 with the fused kernels: y_d' = J_ref(u) u'.
    yd_dot: Vec<f64>,
    pub ya: Vec<f64>,
    /// Case 3 with the command filter: per channel, whether a magnitude or rate bound clipped the filter's input.
    pub yc_limited: Vec<bool>,
    /// Rates of the command filters and the compensator.
    dxc: Vec<f64>,
    /// The plant input the filtered references give, and its effect beta (u_c - u) on the outputs' top derivatives.
    u_c: Vec<f64>,
    dv: Vec<f64>,
    /// The command filters' work: per channel the bounds in force, N (drive's Jacobian) and the box-constrained least squares.
    cf_bounds: Vec<ChannelBounds>,
    cf_n: Vec<f64>,
    lsq: command_filter::BoxLeastSquares,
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
    /// Number of states of the limits-aware law (Case 3 with [`LimitsMethod::Filter`]): two per actuator channel, then the compensator's, one per normal-form coordinate.
    pub nc: usize,
    /// The command filters' settings and per-channel bounds, when that law runs.
    cf: Option<(FilterSettings, Vec<ChannelBounds>)>,
    /// Whether the tracked actuator outputs are the actuator states themselves (relative degree 1), so that the magnitude bounds can act on all channels together ([`Closed::project_magnitude`]).
    outputs_are_states: bool,
    ra: Vec<usize>,
    ids: Ids,
    pub buf: RefCell<Buf>,
    /// The typed kernels of Cases 1 and 3 (`feedlin_model::TwoStageKernels`, emitted per model), where [`Closed::wants_kernels`] and the model has them.
    fused: Option<RefCell<&'a mut dyn TwoStageKernels>>,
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
        kernels: Option<&'a mut dyn TwoStageKernels>,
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
        let cf = Closed::filtered(cfg).then(|| {
            let b = command_filter::channel_bounds(info, &limits);
            (cfg.command_filter, b)
        });
        let nc = if cf.is_some() { 2 * nua + nz } else { 0 };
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
            yd_dot: z(nua),
            ya: z(nua),
            yc_limited: vec![false; nua],
            dxc: z(nc),
            u_c: z(nu),
            dv: z(ny),
            cf_bounds: vec![
                ChannelBounds {
                    magnitude: (0.0, 0.0),
                    rate: (0.0, 0.0)
                };
                nua
            ],
            cf_n: z(nu * na),
            lsq: command_filter::BoxLeastSquares::new(nua, ny),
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
            nc,
            cf,
            outputs_are_states: info.actuator_output_names == info.actuator_state_names
                && info.actuator_relative_degrees.iter().all(|&r| r == 1),
            fused: kernels
                .filter(|_| Closed::wants_kernels(info, cfg))
                .map(RefCell::new),
            ra,
            ids: Ids::resolve(info),
            buf: RefCell::new(buf),
        }
    }

    /// Whether this run uses the fused kernels.
    pub fn is_fused(&self) -> bool {
        self.fused.is_some()
    }

    /// Whether a run of this configuration would use a model's [`TwoStageKernels`]: `--kernels fused` in Case 1 (the law and x'), or in
    /// Case 3 without the limits-aware command filter and with actuator channels of relative degree 1 or 2.
    pub fn wants_kernels(info: &feedlin_model::ModelInfo, cfg: &Config) -> bool {
        cfg.fused
            && match cfg.case {
                Case::PlantOnly => true,
                Case::TwoStage => {
                    !Closed::filtered(cfg) && info.actuator_relative_degrees.iter().all(|&r| r <= 2)
                }
                _ => false,
            }
    }

    /// Whether a run of `cfg` uses the limits-aware two-stage law: Case 3, finite limits, [`LimitsMethod::Filter`].
    pub fn filtered(cfg: &Config) -> bool {
        cfg.case == Case::TwoStage
            && cfg.limits_method == LimitsMethod::Filter
            && !cfg.limits.is_free()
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
        let (xk, rest) = s[off_k..].split_at(nk);
        let (xf, xc) = rest[..self.nf + self.nc].split_at(self.nf);
        // The clamped actuator state is read while the rest of the buffers are written.
        let xa_vec = std::mem::take(&mut b.xa);
        let xa: &[f64] = if self.uses_actuators() { &xa_vec } else { &[] };
        let r = self.control_at(t, &s[..n], xa, (xk, xf, xc), b);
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

    /// The controller at plant state `x`, clamped actuator state `xa` and controller states `(xk, xf, xc)` (outer, r_a = 2 filters, limits-aware law).
    fn control_at(
        &self,
        t: f64,
        x: &[f64],
        xa: &[f64],
        (xk, xf, xc): (&[f64], &[f64], &[f64]),
        b: &mut Buf,
    ) -> Result<(), Stop> {
        let ids = self.ids;
        let ax = Args {
            x,
            xa,
            ..Default::default()
        };
        if let Some(k) = &self.fused {
            let k = &mut **k.borrow_mut();
            return match self.cfg.case {
                Case::PlantOnly => self.control_fused_plant(k, t, x, xk, b),
                _ => self.control_fused(k, t, (x, xa), (xk, xf, xc), b),
            };
        }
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
        // The compensator's states (empty unless the limits-aware law runs).
        let xi = xc.get(2 * b.yd.len()..).unwrap_or(&[]);
        self.outer
            .v_compensated(xk, &b.z, &b.yr, stride, xi, &mut b.v);
        // The controller rates now: v' (Case 3) reuses them.
        self.outer
            .deriv_compensated(xk, &b.y, &b.yr, stride, xi, &mut b.dxk);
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
                match &self.cf {
                    Some(cf) => self.two_stage_filtered(ax, cf, xc, b)?,
                    None => self.two_stage(ax, xf, b)?,
                }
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
        Ok(())
    }

    /// [`Closed::control_at`] for Case 1 with the fused kernels: the same steps as the table path (h, the outer law, the law, x'), typed.
    fn control_fused_plant(
        &self,
        k: &mut dyn TwoStageKernels,
        t: f64,
        x: &[f64],
        xk: &[f64],
        b: &mut Buf,
    ) -> Result<(), Stop> {
        k.h(x, &mut b.y);
        self.traj.eval(t, &mut b.yr);
        let stride = self.traj.order + 1;
        if self.outer.needs_z() {
            self.call(
                self.ids.t,
                Args {
                    x,
                    ..Default::default()
                },
                false,
                &mut b.z,
            )?;
        }
        self.outer
            .v_compensated(xk, &b.z, &b.yr, stride, &[], &mut b.v);
        self.outer
            .deriv_compensated(xk, &b.y, &b.yr, stride, &[], &mut b.dxk);
        k.law(x, &b.v, &mut b.u_law)
            .map_err(|e| Stop::Singular(format!("law: {e}")))?;
        b.u.copy_from_slice(&b.u_law);
        k.xdot(x, &b.u, &mut b.xdot);
        Ok(())
    }

    /// [`Closed::control_at`] for Case 3 with the fused kernels (no limits-aware command filter; actuator channels of relative degree 1
    /// or 2, the latter with y_d'' from the first-order filter on y_d' as in [`Closed::two_stage`]): the same steps and the same order, typed calls.
    fn control_fused(
        &self,
        k: &mut dyn TwoStageKernels,
        t: f64,
        (x, xa): (&[f64], &[f64]),
        (xk, xf, xc): (&[f64], &[f64], &[f64]),
        b: &mut Buf,
    ) -> Result<(), Stop> {
        let singular =
            |what: &str, e: feedlin_model::LawError| Stop::Singular(format!("{what}: {e}"));
        k.h(x, &mut b.y);
        self.traj.eval(t, &mut b.yr);
        let stride = self.traj.order + 1;
        if self.outer.needs_z() {
            self.call(
                self.ids.t,
                Args {
                    x,
                    xa,
                    ..Default::default()
                },
                false,
                &mut b.z,
            )?;
        }
        let xi = xc.get(2 * b.yd.len()..).unwrap_or(&[]);
        self.outer
            .v_compensated(xk, &b.z, &b.yr, stride, xi, &mut b.v);
        self.outer
            .deriv_compensated(xk, &b.y, &b.yr, stride, xi, &mut b.dxk);
        k.law(x, &b.v, &mut b.u_law)
            .map_err(|e| singular("law", e))?;
        k.drive_xdot(x, xa, &mut b.u, &mut b.xdot);
        let m = b.u_law.len();
        k.y_top(&b.u, &mut b.y_top);
        self.outer
            .v_dot(&b.dxk, &b.y, &b.z, &b.yr, stride, &b.y_top, &mut b.v_dot);
        b.rhs[..m].copy_from_slice(&b.v_dot);
        k.u_dot(x, &b.xdot, &b.u_law, &mut b.rhs[..m])
            .map_err(|e| singular("u': beta", e))?;
        k.reference(&b.u_law, &b.rhs[..m], &mut b.yd, &mut b.yd_dot);
        k.act(xa, &mut b.zeta_a, &mut b.act_b);
        let (mut row, mut f) = (0, 0);
        for (i, &r) in self.ra.iter().enumerate() {
            let w = &mut b.work;
            // Each order at its compile-time size (a first-order channel's backstepping is a few operations).
            b.va[i] = if r == 1 {
                let d = [b.yd[i], b.yd_dot[i]];
                inner::backstep_in(&b.zeta_a[row..row + 1], &d, &b.gains[..1], w)
            } else {
                let dd = (b.yd_dot[i] - xf[f]) / self.cfg.filter_tau;
                b.dxf[f] = dd;
                f += 1;
                let d = [b.yd[i], b.yd_dot[i], dd];
                inner::backstep_in(&b.zeta_a[row..row + 2], &d, &b.gains[..2], w)
            };
            b.ya[i] = b.zeta_a[row];
            row += r;
        }
        for i in 0..b.yd.len() {
            b.ua[i] = b.va[i] - b.act_b[i];
        }
        k.act_solve(xa, &mut b.ua)
            .map_err(|e| singular("actuator law: act_beta", e))?;
        if self.limited {
            for (i, u) in b.ua.iter_mut().enumerate() {
                let (lo, hi) = self.limits.input[i];
                b.ua_saturated[i] = *u < lo || *u > hi;
                *u = u.clamp(lo, hi);
            }
        }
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
    fn two_stage(&self, ax: Args<'_>, xf: &[f64], b: &mut Buf) -> Result<(), Stop> {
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
            .v_dot(&b.dxk, &b.y, &b.z, &b.yr, stride, &b.y_top, &mut b.v_dot);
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

    /// Case 3 with command filters: the filters' rates from reference(u), the inner loop on the filtered references (y_c, y_c', y_c''
    /// from the filter states), u_a into `b.ua`, and the compensator's rates; `b.yd` records y_c, the reference the inner loop tracks.
    fn two_stage_filtered(
        &self,
        ax: Args<'_>,
        (settings, bounds): &(FilterSettings, Vec<ChannelBounds>),
        xc: &[f64],
        b: &mut Buf,
    ) -> Result<(), Stop> {
        let ids = self.ids;
        self.call(ids.reference, Args { u: &b.u_law, ..ax }, false, &mut b.yd)?;
        self.call(ids.act_t, ax, false, &mut b.zeta_a)?;
        self.call(ids.act_b, ax, false, &mut b.act_b)?;
        self.call(ids.act_beta, ax, false, &mut b.act_beta)?;
        self.filter_rates(ax, settings, bounds, xc, b)?;
        let ma = b.yd.len();
        let mut row = 0;
        for (i, &r) in self.ra.iter().enumerate() {
            let (x1, x2) = (xc[2 * i], xc[2 * i + 1]);
            let d = [x1, x2, b.dxc[2 * i + 1]];
            let (g, w) = (&b.gains[..r], &mut b.work);
            b.va[i] = inner::backstep_in(&b.zeta_a[row..row + r], &d[..r + 1], g, w);
            b.ya[i] = b.zeta_a[row];
            // The normal-form coordinates of the actuator state that would deliver y_c (r_a <= 2 in Case 3).
            b.n_target[row] = x1;
            if r == 2 {
                b.n_target[row + 1] = x2;
            }
            row += r;
        }
        for i in 0..ma {
            b.ua[i] = b.va[i] - b.act_b[i];
            b.yd[i] = xc[2 * i];
        }
        lu_solve(&b.act_beta, &mut b.ua)
            .map_err(|e| Stop::Singular(format!("actuator law: act_beta {e}")))?;
        self.compensation(ax, &xc[2 * ma..], b)
    }

    /// The filters' rates into `b.dxc[..2 ma]` and whether a bound was active into `b.yc_limited`: S_R clips each channel's rate
    /// (within what the actuator can deliver, [`Closed::achievable`]); S_M clips each channel too, except where the tracked outputs
    /// are the actuator states (relative degree 1), where it acts on all channels together ([`Closed::project_magnitude`]).
    fn filter_rates(
        &self,
        ax: Args<'_>,
        s: &FilterSettings,
        bounds: &[ChannelBounds],
        xc: &[f64],
        b: &mut Buf,
    ) -> Result<(), Stop> {
        for (i, &r) in self.ra.iter().enumerate() {
            b.cf_bounds[i] = self.achievable(i, r, &bounds[i], b);
        }
        let projected = self.outputs_are_states && self.project_magnitude(ax, b)?;
        for i in 0..b.yd.len() {
            let fr = command_filter::rates(*s, &b.cf_bounds[i], xc[2 * i], xc[2 * i + 1], b.yd[i]);
            (b.dxc[2 * i], b.dxc[2 * i + 1]) = (fr.dx1, fr.dx2);
            b.yc_limited[i] = fr.limited || projected;
        }
        Ok(())
    }

    /// Channel `i`'s bounds with the rate bound narrowed to what the actuator can deliver from its present state with its bounded
    /// input, times [`RATE_MARGIN`] (so the inner loop keeps authority to correct its error): for a channel of relative degree 1
    /// whose input enters only its own output (act_beta diagonal in that row), y_a' = act_b + act_beta u_a over u_a in the input's
    /// bounds. A first-order servo near its stop can move only slowly towards it ((0.5 - a) / tau_s for the tri-rotor's), whatever
    /// its declared slew rate.
    fn achievable(&self, i: usize, r: usize, bi: &ChannelBounds, b: &Buf) -> ChannelBounds {
        let ma = b.act_b.len();
        let row = &b.act_beta[i * ma..(i + 1) * ma];
        let (lo, hi) = self
            .limits
            .input
            .get(i)
            .copied()
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let own = row.iter().enumerate().all(|(j, v)| j == i || *v == 0.0);
        if r != 1 || !own || !lo.is_finite() || !hi.is_finite() {
            return *bi;
        }
        let (ra, rb) = (b.act_b[i] + row[i] * lo, b.act_b[i] + row[i] * hi);
        let (rlo, rhi) = (RATE_MARGIN * ra.min(rb), RATE_MARGIN * ra.max(rb));
        ChannelBounds {
            magnitude: bi.magnitude,
            rate: (bi.rate.0.max(rlo).min(0.0), bi.rate.1.min(rhi).max(0.0)),
        }
    }

    /// S_M as a projection in the outer law's coordinates: where reference(u) leaves the magnitude bounds, `b.yd` becomes the y
    /// in the bounds whose plant input drive(y) comes closest to u in its effect on the outputs' top derivatives,
    /// min |beta (drive(y) - u)| ([`command_filter::BoxLeastSquares`] from the clipped y_d). Clipping each actuator on its own
    /// would instead keep a motor's speed while its servo stops, which turns the rotor's thrust: on the tri-rotor tens of rad/s^2
    /// of spurious roll and pitch acceleration. Returns whether y_d left the bounds.
    fn project_magnitude(&self, ax: Args<'_>, b: &mut Buf) -> Result<bool, Stop> {
        let inside = b.yd.iter().zip(&b.cf_bounds).all(|(y, c)| {
            let (lo, hi) = c.magnitude;
            lo <= *y && *y <= hi
        });
        if inside {
            return Ok(false);
        }
        for (y, c) in b.yd.iter_mut().zip(&b.cf_bounds) {
            *y = y.clamp(c.magnitude.0, c.magnitude.1);
        }
        self.call(self.ids.beta, ax, false, &mut b.beta)?;
        let Buf {
            yd,
            cf_bounds,
            lsq,
            u_c,
            u_law,
            beta,
            cf_n,
            ..
        } = b;
        let m = u_law.len();
        lsq.solve(
            yd,
            |k| cf_bounds[k].magnitude,
            |y, r, j| {
                let a = Args { xa: y, ..ax };
                self.call(self.ids.drive, a, false, u_c)?;
                self.call(self.ids.n, a, false, cf_n)?;
                let na = y.len();
                for i in 0..r.len() {
                    r[i] = (0..m).map(|l| beta[i * m + l] * (u_c[l] - u_law[l])).sum();
                    for k in 0..na {
                        j[i * na + k] = (0..m).map(|l| beta[i * m + l] * cf_n[l * na + k]).sum();
                    }
                }
                Ok(())
            },
        )?;
        Ok(true)
    }

    /// dv = beta (u_c - u), u_c = drive(x_a,c) with T_a(x_a,c) = the filter states (Newton on act_t from the measured actuator state), and the compensator's rates.
    fn compensation(&self, ax: Args<'_>, xi: &[f64], b: &mut Buf) -> Result<(), Stop> {
        let ids = self.ids;
        b.n_xa.copy_from_slice(ax.xa);
        let at = |xa: &[f64], out: &mut [f64]| {
            let a = Args {
                xa,
                ..Default::default()
            };
            self.call(ids.act_t, a, false, out)
        };
        b.newton
            .solve(at, &b.n_target, &mut b.n_xa)
            .map_err(|e| match e {
                NewtonError::Eval(stop) => stop,
                e => Stop::Singular(format!("filtered actuator state: Newton on act_t: {e}")),
            })?;
        let xa_c = std::mem::take(&mut b.n_xa);
        let r = self.call(ids.drive, Args { xa: &xa_c, ..ax }, false, &mut b.u_c);
        b.n_xa = xa_c;
        r?;
        self.call(ids.beta, ax, false, &mut b.beta)?;
        let m = b.u_c.len();
        for i in 0..b.dv.len() {
            let mut acc = 0.0;
            for j in 0..m {
                acc += b.beta[i * m + j] * (b.u_c[j] - b.u_law[j]);
            }
            b.dv[i] = acc;
        }
        let ma = b.yd.len();
        self.outer
            .compensator_rates(xi, &b.dv, &mut b.dxc[2 * ma..]);
        Ok(())
    }

    /// The limits-aware law's filter states at the start: each filter at its actuator's output and rate (so the inner loop starts without error); the compensator at zero.
    pub fn command_filter_start(&self, s: &mut [f64]) -> Result<(), String> {
        if self.nc == 0 {
            return Ok(());
        }
        let mut zeta = vec![0.0; self.ra.iter().sum()];
        let xa = &s[self.n..self.n + self.na];
        let a = Args {
            xa,
            ..Default::default()
        };
        self.call(self.ids.act_t, a, false, &mut zeta)
            .map_err(|e| e.to_string())?;
        let off = self.off_k() + self.nk + self.nf;
        let mut row = 0;
        for (i, &r) in self.ra.iter().enumerate() {
            s[off + 2 * i] = zeta[row];
            s[off + 2 * i + 1] = if r == 2 { zeta[row + 1] } else { 0.0 };
            row += r;
        }
        Ok(())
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
        let done = match &self.fused {
            Some(k) => {
                k.borrow().act_rate(&b.xa, &b.ua, &mut dx[n..n + na]);
                true
            }
            None => false,
        };
        if !done {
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
                dx[n + i] = b.fa[i] + acc;
            }
        }
        if self.limited {
            for i in 0..na {
                let mut r = dx[n + i];
                // A hard stop: no motion outwards at a bound.
                let (lo, hi) = self.limits.state[i];
                let xi = s[n + i];
                if (xi >= hi && r > 0.0) || (xi <= lo && r < 0.0) {
                    r = 0.0;
                }
                // The hardware's slew rate.
                let (rlo, rhi) = self.limits.rate[i];
                r = r.clamp(rlo, rhi);
                dx[n + i] = r;
            }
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
        let off_f = off_k + self.nk;
        dx[off_f..off_f + self.nf].copy_from_slice(&b.dxf);
        dx[off_f + self.nf..].copy_from_slice(&b.dxc);
        Ok(())
    }

    /// Initial value of the command filter: the exact y_d' at the initial state.
    pub fn filter_init(&self, s: &mut [f64]) -> Result<(), Stop> {
        if self.nf == 0 {
            return Ok(());
        }
        // With the filter at 0 the recorded y_d' is not affected, so evaluate once and read it back.
        let off = self.off_k() + self.nk;
        let mut dx = vec![0.0; s.len()];
        self.rhs(0.0, s, &mut dx)?;
        for k in 0..self.nf {
            // dxf = (y_d' - 0) / tau_f.
            s[off + k] = dx[off + k] * self.cfg.filter_tau;
        }
        Ok(())
    }
}
