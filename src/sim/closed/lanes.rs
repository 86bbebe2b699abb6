//! The closed loop of two runs at once ([`Closed2`]): Case 3's right-hand side on [`F2`] lanes, lane k of run k, through the model's
//! two-lane kernels ([`TwoStageKernels2`]), with each lane computing exactly the bits that run's [`Closed::rhs`] computes.
//!
//! Only the common campaign configuration runs this way (the fused Case 3 path, no actuator limits, a packed controller without
//! compensator, the same controller in both runs); [`Closed2::new`] says None otherwise, and the caller runs each run alone.

use super::{inner, Buf, Closed, Stop};
use crate::sim::Case;
use feedlin_model::{TwoStageKernels2, F2};
use std::cell::RefCell;

/// Every intermediate of one two-lane evaluation, allocated once per pair.
struct Buf2 {
    y: Vec<F2>,
    yr: Vec<F2>,
    /// Each run's reference (its trajectory may start from its own initial output).
    yr_lane: [Vec<f64>; 2],
    v: Vec<F2>,
    dxk: Vec<F2>,
    u_law: Vec<F2>,
    u: Vec<F2>,
    xdot: Vec<F2>,
    rhs: Vec<F2>,
    yd: Vec<F2>,
    yd_dot: Vec<F2>,
    zeta_a: Vec<F2>,
    act_b: Vec<F2>,
    ua: Vec<F2>,
    dxf: Vec<F2>,
    gains: Vec<f64>,
}

/// Two runs' closed loops stepped together (see the module doc).
pub struct Closed2<'a> {
    cl: [&'a Closed<'a>; 2],
    k: RefCell<&'a mut dyn TwoStageKernels2>,
    buf: RefCell<Buf2>,
    /// Both runs' references are constant in time (a step): `yr` is evaluated once, here.
    constant_reference: bool,
}

impl<'a> Closed2<'a> {
    /// The pair's loop, or None where either run's configuration is not one this loop computes exactly as [`Closed::rhs`] does.
    pub fn new(cl: [&'a Closed<'a>; 2], k: &'a mut dyn TwoStageKernels2) -> Option<Closed2<'a>> {
        let [a, b] = cl;
        let runs_here = |c: &Closed<'_>| {
            c.is_fused()
                && c.cfg.case == Case::TwoStage
                && !c.limited
                && c.nc == 0
                && !c.outer.needs_z()
                && c.cfg.sample_rate.is_none()
        };
        let same = a.n == b.n
            && a.na == b.na
            && a.nk == b.nk
            && a.nf == b.nf
            && a.ra == b.ra
            && a.traj.order == b.traj.order
            && a.cfg.inner_gain.to_bits() == b.cfg.inner_gain.to_bits()
            && a.cfg.filter_tau.to_bits() == b.cfg.filter_tau.to_bits()
            && a.outer.lanes_with(&b.outer);
        if !(runs_here(a) && runs_here(b) && same) {
            return None;
        }
        let sb = a.buf.borrow();
        let z = |v: &Vec<f64>| vec![F2::ZERO; v.len()];
        let buf = Buf2 {
            y: z(&sb.y),
            yr: z(&sb.yr),
            yr_lane: [sb.yr.clone(), sb.yr.clone()],
            v: z(&sb.v),
            dxk: z(&sb.dxk),
            u_law: z(&sb.u_law),
            u: z(&sb.u),
            xdot: z(&sb.xdot),
            rhs: z(&sb.u_law),
            yd: z(&sb.yd),
            yd_dot: z(&sb.yd),
            zeta_a: z(&sb.zeta_a),
            act_b: z(&sb.act_b),
            ua: z(&sb.ua),
            dxf: z(&sb.dxf),
            gains: sb.gains.clone(),
        };
        drop(sb);
        let mut buf = buf;
        let constant_reference = a.traj.is_constant() && b.traj.is_constant();
        if constant_reference {
            a.traj.eval(0.0, &mut buf.yr_lane[0]);
            b.traj.eval(0.0, &mut buf.yr_lane[1]);
            for (o, (p, q)) in buf
                .yr
                .iter_mut()
                .zip(buf.yr_lane[0].iter().zip(&buf.yr_lane[1]))
            {
                *o = F2::new(*p, *q);
            }
        }
        Some(Closed2 {
            cl,
            k: RefCell::new(k),
            buf: RefCell::new(buf),
            constant_reference,
        })
    }

    /// Lane `k`'s signals of the last [`Closed2::rhs`] (at that run's state `s`) into its run's buffer: what [`Closed::control`] writes
    /// there and a sample records (y, the reference, the applied input, the commands, the actuator state, y_d and the tracked outputs).
    pub fn signals(&self, k: usize, s: &[f64], out: &mut Buf) {
        let b = self.buf.borrow();
        let c = self.cl[k];
        let lane = |from: &[F2], to: &mut [f64]| {
            for (o, v) in to.iter_mut().zip(from) {
                *o = v.lane(k);
            }
        };
        lane(&b.y, &mut out.y);
        out.yr.copy_from_slice(&b.yr_lane[k]);
        lane(&b.u, &mut out.u);
        lane(&b.ua, &mut out.ua);
        out.xa.copy_from_slice(&s[c.n..c.n + c.na]);
        lane(&b.yd, &mut out.yd);
        let mut row = 0;
        for (ya, &r) in out.ya.iter_mut().zip(&c.ra) {
            *ya = b.zeta_a[row].lane(k);
            row += r;
        }
    }

    /// Both runs' [`Closed::rhs`] at time `t` on the lane state `s` (plant, actuators, controller, filters), into `dx`: the same steps in
    /// the same order as [`Closed::control`]'s fused Case 3 path and [`Closed::plant_rate`], lane by lane where there is a branch.
    pub fn rhs(&self, t: f64, s: &[F2], dx: &mut [F2]) -> Result<(), Stop> {
        let c = self.cl[0];
        let (n, na, nk, nf) = (c.n, c.na, c.nk, c.nf);
        let mut k = self.k.borrow_mut();
        let b = &mut *self.buf.borrow_mut();
        let singular =
            |what: &str, e: feedlin_model::LawError| Stop::Singular(format!("{what}: {e}"));
        let (x, xa) = (&s[..n], &s[n..n + na]);
        let xk = &s[n + na..n + na + nk];
        let xf = &s[n + na + nk..n + na + nk + nf];
        k.h(x, &mut b.y);
        if !self.constant_reference {
            for (cl, yr) in self.cl.iter().zip(&mut b.yr_lane) {
                cl.traj.eval(t, yr);
            }
            for (o, (p, q)) in b.yr.iter_mut().zip(b.yr_lane[0].iter().zip(&b.yr_lane[1])) {
                *o = F2::new(*p, *q);
            }
        }
        let stride = c.traj.order + 1;
        // v, x_k' and v' (a packed controller's v' is C x_k' + y_d^(r+1): it does not read b + beta u, so it can come first).
        c.outer
            .all2(xk, &b.y, &b.yr, stride, &mut b.v, &mut b.dxk, &mut b.rhs);
        k.law(x, &b.v, &mut b.u_law)
            .map_err(|e| singular("law", e))?;
        k.drive_xdot(x, xa, &mut b.u, &mut b.xdot);
        k.u_dot(x, &b.xdot, &b.u_law, &mut b.rhs)
            .map_err(|e| singular("u': beta", e))?;
        k.reference(&b.u_law, &b.rhs, &mut b.yd, &mut b.yd_dot);
        k.act(xa, &mut b.zeta_a, &mut b.act_b);
        let (mut row, mut f) = (0, 0);
        for (i, &r) in c.ra.iter().enumerate() {
            let va = if r == 1 {
                let d = [b.yd[i], b.yd_dot[i]];
                inner::backstep_in2(&b.zeta_a[row..row + 1], &d, &b.gains[..1])
            } else {
                let dd = (b.yd_dot[i] - xf[f]) / c.cfg.filter_tau;
                b.dxf[f] = dd;
                f += 1;
                let d = [b.yd[i], b.yd_dot[i], dd];
                inner::backstep_in2(&b.zeta_a[row..row + 2], &d, &b.gains[..2])
            };
            b.ua[i] = va - b.act_b[i];
            row += r;
        }
        k.act_solve(xa, &mut b.ua)
            .map_err(|e| singular("actuator law: act_beta", e))?;
        dx[..n].copy_from_slice(&b.xdot);
        k.act_rate(xa, &b.ua, &mut dx[n..n + na]);
        dx[n + na..n + na + nk].copy_from_slice(&b.dxk);
        dx[n + na + nk..n + na + nk + nf].copy_from_slice(&b.dxf);
        Ok(())
    }
}
