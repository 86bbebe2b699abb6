//! Outer-loop linear controllers of the simulations: one per output channel of a feedback-linearised chain y^(r) = v, giving v and its exact time derivative v'.
//!
//! Two kinds:
//! - [`ControllerKind::Lsdp`]: the Glover-McFarlane loop-shaping controller of
//!   trirotor-reference.md section 5 ([`crate::control::lsdp::integrator_chain_design`]), a dynamic
//!   controller in positive feedback v = K (y - r). Its feedthrough is zero (W1 K_inf with K_inf
//!   strictly proper), so v' = C (A x_k + B e) needs only the controller state and the error.
//! - [`ControllerKind::Place`]: static pole placement on the normal-form coordinates
//!   zeta = T(x), v_i = -sum_j k_j (zeta_ij - zeta_ref_ij), all r poles at -wc
//!   ([`crate::control::lqr::chain_gains_repeated`]); v' follows from zeta' = (zeta_2, ..., y^(r)).
//! - [`ControllerKind::Lqr`]: the same static structure with the LQR gain of the chain for
//!   J = integral of y^2 + wc^(-2r) v^2, from the Riccati equation ([`crate::control::lqr::lqr`]); by the
//!   symmetric root locus its closed-loop poles lie on a Butterworth pattern of radius wc.

use crate::control::lqr::chain_gains_repeated;
use crate::control::lsdp::{integral_chain_design, integrator_chain_design};
use crate::control::statespace::StateSpace;
use feedlin_model::F2;
use nalgebra::DMatrix;

/// Which outer-loop design to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    /// Loop-shaping design per channel (the paper's choice).
    Lsdp,
    /// Pole placement on the normal-form coordinates.
    Place,
    /// LQR state feedback on the normal-form coordinates.
    Lqr,
}

#[derive(Clone, Debug)]
#[allow(
    clippy::large_enum_variant,
    reason = "one per output channel, built once per run"
)]
enum Channel {
    /// v = y_d^(r) + C x_k with x_k' = A x_k + B e; `zoh` = (A_d, B_d) once discretised.
    /// `flat` holds A (row-major), B and C as plain slices for the right-hand side, which runs them every evaluation.
    Dynamic {
        ss: StateSpace,
        off: usize,
        zoh: Option<(DMatrix<f64>, DMatrix<f64>)>,
        flat: Flat,
    },
    /// v = y_d^(r) - sum_j k_j (zeta_j - y_d^(j)), preceded by - k_I q with q' = e when `integral` holds q's offset.
    Static {
        gains: Vec<f64>,
        integral: Option<usize>,
    },
}

/// Robustness figures of one loop-shaping channel design.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LsdpMargins {
    /// Smallest achievable gamma for the shaped plant, sqrt(1 + lambda_max(XZ)).
    pub gamma_min: f64,
    /// Largest normalised-coprime-factor stability margin, 1 / gamma_min.
    pub epsilon_max: f64,
    /// The gamma the central controller was built for (1.1 gamma_min).
    pub gamma: f64,
}

/// The outer controller of all channels.
///
/// Signals are passed channel by channel: `y` the outputs, `z` the normal-form coordinates
/// (rows channel by channel, needed by the static designs only), `yd` the reference with its
/// derivatives, `yd[i * stride + k]` = y_d,i^(k) (`stride` at least r_i + 2 where v' is needed).
/// No method allocates.
#[derive(Clone, Debug)]
pub struct Outer {
    channels: Vec<Channel>,
    /// Per channel, the loop-shaping margins (LSDP designs only).
    pub margins: Vec<Option<LsdpMargins>>,
    /// Relative degree of each channel (the chain length the controller was designed for).
    pub degrees: Vec<usize>,
    /// Whether the design has integral action.
    pub integral: bool,
    nk: usize,
    /// Per channel, the anti-windup compensator's gains (all r poles at -wc; see [`Outer::compensator_rates`]).
    aw: Vec<Vec<f64>>,
    /// The channels side by side where they allow it ([`Packed`]): the right-hand side's fast path.
    packed: Option<Packed>,
}

impl Outer {
    /// Designs one controller per channel of relative degree `degrees[i]` at crossover (or pole magnitude) `wc[i]`, with integral action when `integral` (see the module doc).
    pub fn design(
        kind: ControllerKind,
        degrees: &[usize],
        wc: &[f64],
        integral: bool,
    ) -> Result<Outer, String> {
        if degrees.len() != wc.len() {
            return Err(format!(
                "{} crossover frequencies given for {} channels",
                wc.len(),
                degrees.len()
            ));
        }
        let mut channels = Vec::new();
        let mut margins = Vec::new();
        let mut nk = 0;
        for (&r, &w) in degrees.iter().zip(wc) {
            match kind {
                ControllerKind::Lsdp => {
                    let design = if integral {
                        integral_chain_design(r, w)
                    } else {
                        integrator_chain_design(r, w)
                    }
                    .map_err(|e| format!("LSDP design for 1/s^{r} at wc {w}: {e}"))?;
                    margins.push(Some(LsdpMargins {
                        gamma_min: design.gamma_min,
                        epsilon_max: design.epsilon_max,
                        gamma: design.gamma,
                    }));
                    let ss = design.controller;
                    if ss.d.iter().any(|&d| d != 0.0) {
                        // v' below relies on a strictly proper controller.
                        return Err("LSDP controller has feedthrough".into());
                    }
                    let n = ss.nx();
                    channels.push(Channel::Dynamic {
                        flat: Flat::of(&ss),
                        ss,
                        off: nk,
                        zoh: None,
                    });
                    nk += n;
                }
                ControllerKind::Place => {
                    margins.push(None);
                    // Placement with an extra pole: the chain extended by the error integral, all r + 1 poles at -wc.
                    let order = r + usize::from(integral);
                    channels.push(Channel::Static {
                        gains: chain_gains_repeated(order, w),
                        integral: integral.then_some(nk),
                    });
                    nk += usize::from(integral);
                }
                ControllerKind::Lqr => {
                    margins.push(None);
                    // With integral action the chain starts with q = integral of e, and J weights q instead of y.
                    let order = r + usize::from(integral);
                    let chain = StateSpace::integrator_chain(order);
                    let q = chain.c.transpose() * &chain.c;
                    let rho = DMatrix::from_element(1, 1, w.powi(-2 * order as i32));
                    let k = crate::control::lqr::lqr(&chain.a, &chain.b, &q, &rho)
                        .map_err(|e| format!("LQR design for 1/s^{order} at wc {w}: {e}"))?
                        .k;
                    channels.push(Channel::Static {
                        gains: k.iter().copied().collect(),
                        integral: integral.then_some(nk),
                    });
                    nk += usize::from(integral);
                }
            }
        }
        Ok(Outer {
            packed: Packed::of(&channels),
            channels,
            margins,
            degrees: degrees.to_vec(),
            integral,
            nk,
            aw: degrees
                .iter()
                .zip(wc)
                .map(|(&r, &w)| chain_gains_repeated(r, w))
                .collect(),
        })
    }

    /// Number of controller states (LSDP states and integral states).
    pub fn nk(&self) -> usize {
        self.nk
    }

    /// Whether v needs the normal-form coordinates `z`.
    pub fn needs_z(&self) -> bool {
        self.channels
            .iter()
            .any(|c| matches!(c, Channel::Static { .. }))
    }

    /// Exact zero-order-hold discretisation of every dynamic channel for sample time `ts`:
    /// [A_d B_d; 0 I] = exp([A B; 0 0] ts). Integral states advance by ts e (the same, exact).
    pub fn discretise(&mut self, ts: f64) {
        for ch in &mut self.channels {
            if let Channel::Dynamic { ss, zoh, .. } = ch {
                let n = ss.nx();
                let mut m = DMatrix::zeros(n + 1, n + 1);
                m.view_mut((0, 0), (n, n)).copy_from(&(&ss.a * ts));
                m.view_mut((0, n), (n, 1)).copy_from(&(&ss.b * ts));
                let e = m.exp();
                *zoh = Some((
                    e.view((0, 0), (n, n)).into_owned(),
                    e.view((0, n), (n, 1)).into_owned(),
                ));
            }
        }
    }

    /// v into `out`.
    pub fn v(&self, xk: &[f64], z: &[f64], yd: &[f64], stride: usize, out: &mut [f64]) {
        self.v_compensated(xk, z, yd, stride, &[], out);
    }

    /// v on compensated errors (see [`Outer::compensator_rates`]): the controller acts on z_bar = e - xi (and its derivatives), and the
    /// compensator's own feedback -k_aw . xi is added; `xi` empty is [`Outer::v`] (the same arithmetic, the same bits).
    pub fn v_compensated(
        &self,
        xk: &[f64],
        z: &[f64],
        yd: &[f64],
        stride: usize,
        xi: &[f64],
        out: &mut [f64],
    ) {
        if let (Some(p), true) = (&self.packed, xi.is_empty()) {
            return p.outputs(&self.degrees, 0, xk, yd, stride, out);
        }
        let mut row = 0;
        for (i, (ch, &r)) in self.channels.iter().zip(&self.degrees).enumerate() {
            let d = &yd[i * stride..];
            out[i] = match ch {
                Channel::Dynamic { flat, off, .. } => d[r] + flat.c_dot(&xk[*off..]),
                Channel::Static { gains, integral } => {
                    let (k, q) = split(gains, *integral, xk);
                    let mut acc = 0.0;
                    for j in 0..r {
                        let e = z[row + j] - d[j];
                        acc += k[j] * if xi.is_empty() { e } else { e - xi[row + j] };
                    }
                    d[r] - (q + acc)
                }
            };
            if !xi.is_empty() {
                out[i] -= dot(&self.aw[i], &xi[row..row + r]);
            }
            row += r;
        }
    }

    /// The anti-windup compensator of the command-filtered law, per channel a copy of the chain
    /// xi^(r) = -k_aw . (xi, xi', ..., xi^(r-1)) + dv (Farrell et al. 2009's xi' = -K xi + the achieved minus the wanted input's effect),
    /// with dv = beta (u_achieved - u_wanted) and k_aw the chain gains with all r poles at -wc: its rates into `dxi` (rows as in `z`).
    /// With e^(r) = v - y_d^(r) + dv, the compensated error z_bar = e - xi obeys the nominal loop (controller on z_bar, v from
    /// [`Outer::v_compensated`]) whatever the limits do, so no controller state (integrators included) winds up, and xi decays
    /// at the poles -wc once the limits let go.
    pub fn compensator_rates(&self, xi: &[f64], dv: &[f64], dxi: &mut [f64]) {
        let mut row = 0;
        for (i, &r) in self.degrees.iter().enumerate() {
            let x = &xi[row..row + r];
            dxi[row..row + r - 1].copy_from_slice(&x[1..]);
            dxi[row + r - 1] = dv[i] - dot(&self.aw[i], x);
            row += r;
        }
    }

    /// v' into `out`, given the channels' top derivatives `y_top[i] = y_i^(r_i)` and the controller rates `dxk` that
    /// [`Outer::deriv`] gave for the same x_k, y and reference: v' = C x_k' = C (A x_k + B e), so A x_k is formed once per evaluation.
    #[allow(clippy::too_many_arguments, reason = "signals of one evaluation")]
    pub fn v_dot(
        &self,
        dxk: &[f64],
        y: &[f64],
        z: &[f64],
        yd: &[f64],
        stride: usize,
        y_top: &[f64],
        out: &mut [f64],
    ) {
        if let Some(p) = &self.packed {
            return p.outputs(&self.degrees, 1, dxk, yd, stride, out);
        }
        let mut row = 0;
        for (i, (ch, &r)) in self.channels.iter().zip(&self.degrees).enumerate() {
            let d = &yd[i * stride..];
            let e = y[i] - d[0];
            out[i] = match ch {
                Channel::Dynamic { flat, off, .. } => d[r + 1] + flat.c_dot(&dxk[*off..]),
                Channel::Static { gains, integral } => {
                    let k = if integral.is_some() {
                        &gains[1..]
                    } else {
                        &gains[..]
                    };
                    let qd = if integral.is_some() {
                        gains[0] * e
                    } else {
                        0.0
                    };
                    let mut acc = 0.0;
                    for j in 0..r {
                        let zd = if j + 1 < r { z[row + j + 1] } else { y_top[i] };
                        acc += k[j] * (zd - d[j + 1]);
                    }
                    d[r + 1] - (qd + acc)
                }
            };
            row += r;
        }
    }

    /// Controller state derivative, written into `dxk`.
    pub fn deriv(&self, xk: &[f64], y: &[f64], yd: &[f64], stride: usize, dxk: &mut [f64]) {
        self.deriv_compensated(xk, y, yd, stride, &[], dxk);
    }

    /// [`Outer::deriv`] driven by the compensated error z_bar = e - xi (`xi` empty: by e, the same bits).
    pub fn deriv_compensated(
        &self,
        xk: &[f64],
        y: &[f64],
        yd: &[f64],
        stride: usize,
        xi: &[f64],
        dxk: &mut [f64],
    ) {
        if let (Some(p), true) = (&self.packed, xi.is_empty()) {
            return p.rates(xk, y, yd, stride, dxk);
        }
        let mut row = 0;
        for (i, ch) in self.channels.iter().enumerate() {
            let mut e = y[i] - yd[i * stride];
            if !xi.is_empty() {
                e -= xi[row];
            }
            row += self.degrees[i];
            match ch {
                Channel::Dynamic { flat, off, .. } => {
                    flat.rates(&xk[*off..*off + flat.n], e, &mut dxk[*off..*off + flat.n])
                }
                Channel::Static {
                    integral: Some(off),
                    ..
                } => dxk[*off] = e,
                Channel::Static { integral: None, .. } => {}
            }
        }
    }

    /// One sample period of the discretised controller (after [`Outer::discretise`]): x_k <- A_d x_k + B_d e, q <- q + ts e.
    pub fn step(
        &self,
        xk: &mut [f64],
        y: &[f64],
        yd: &[f64],
        stride: usize,
        ts: f64,
        tmp: &mut [f64],
    ) {
        for (i, ch) in self.channels.iter().enumerate() {
            let e = y[i] - yd[i * stride];
            match ch {
                Channel::Dynamic { ss, off, zoh, .. } => {
                    let (ad, bd) = zoh.as_ref().expect("discretise before step");
                    let n = ss.nx();
                    for a in 0..n {
                        let mut acc = 0.0;
                        for j in 0..n {
                            acc += ad[(a, j)] * xk[off + j];
                        }
                        tmp[a] = acc + bd[(a, 0)] * e;
                    }
                    xk[*off..off + n].copy_from_slice(&tmp[..n]);
                }
                Channel::Static {
                    integral: Some(off),
                    ..
                } => xk[*off] += ts * e,
                Channel::Static { integral: None, .. } => {}
            }
        }
    }
}

/// A strictly proper channel's A (column by column), B and C as plain slices: the same products in the same order as the matrix
/// entries, without the dynamic matrices' index arithmetic and bounds checks.
#[derive(Clone, Debug)]
struct Flat {
    n: usize,
    /// A by columns: `a_cols[j * n + a]` = A_aj, so x' = A x accumulates all rows at once, column after column.
    a_cols: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
}

impl Flat {
    fn of(ss: &StateSpace) -> Flat {
        let n = ss.nx();
        Flat {
            n,
            a_cols: (0..n * n).map(|k| ss.a[(k % n, k / n)]).collect(),
            b: (0..n).map(|k| ss.b[(k, 0)]).collect(),
            c: (0..n).map(|k| ss.c[(0, k)]).collect(),
        }
    }

    /// C w for the channel's first n entries of `w`, summed from j = 0 up.
    #[inline(always)]
    fn c_dot(&self, w: &[f64]) -> f64 {
        match self.n {
            1 => dot_n::<1>(&self.c, w),
            2 => dot_n::<2>(&self.c, w),
            3 => dot_n::<3>(&self.c, w),
            4 => dot_n::<4>(&self.c, w),
            5 => dot_n::<5>(&self.c, w),
            6 => dot_n::<6>(&self.c, w),
            _ => dot_seq(&self.c, &w[..self.n]),
        }
    }

    /// x' = A x + B e into `dx`: per row the sum of A_aj x_j from j = 0 up (starting at 0), then B_a e.
    fn rates(&self, x: &[f64], e: f64, dx: &mut [f64]) {
        match self.n {
            1 => rates_n::<1>(self, x, e, dx),
            2 => rates_n::<2>(self, x, e, dx),
            3 => rates_n::<3>(self, x, e, dx),
            4 => rates_n::<4>(self, x, e, dx),
            5 => rates_n::<5>(self, x, e, dx),
            6 => rates_n::<6>(self, x, e, dx),
            n => {
                dx[..n].fill(0.0);
                for (col, xj) in self.a_cols.chunks_exact(n).zip(x) {
                    for (dx, a) in dx.iter_mut().zip(col) {
                        *dx += a * xj;
                    }
                }
                for (dx, b) in dx.iter_mut().zip(&self.b) {
                    *dx += b * e;
                }
            }
        }
    }
}

/// Every channel dynamic with the same state count n <= 8 and its states at n i (the loop-shaping design, without integral
/// states of static channels between them): A, B and C of all channels in one array each, so that the right-hand side runs
/// fixed-size loops with one dispatch on n per call, the same products in the same order as [`Flat`] (the same bits).
#[derive(Clone, Debug)]
struct Packed {
    n: usize,
    /// Channel after channel, A by columns ([`Flat::a_cols`]).
    a_cols: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    /// The same entries in both lanes of an F2, for [`Outer::all2`]: one aligned load per product instead of a load and a shuffle.
    lanes: [Vec<F2>; 3],
}

impl Packed {
    fn of(channels: &[Channel]) -> Option<Packed> {
        let mut p = Packed {
            lanes: [vec![], vec![], vec![]],
            n: 0,
            a_cols: vec![],
            b: vec![],
            c: vec![],
        };
        for (i, ch) in channels.iter().enumerate() {
            let Channel::Dynamic { flat, off, .. } = ch else {
                return None;
            };
            if i == 0 {
                p.n = flat.n;
            }
            if flat.n != p.n || *off != i * p.n || !(1..=8).contains(&p.n) {
                return None;
            }
            p.a_cols.extend(&flat.a_cols);
            p.b.extend(&flat.b);
            p.c.extend(&flat.c);
        }
        let splat = |v: &[f64]| v.iter().map(|&x| F2::splat(x)).collect();
        p.lanes = [splat(&p.a_cols), splat(&p.b), splat(&p.c)];
        Some(p)
    }

    /// out_i = y_d,i^(r_i + k) + C_i w_i: v (k = 0, w = x_k) or v' (k = 1, w = x_k').
    fn outputs(
        &self,
        degrees: &[usize],
        k: usize,
        w: &[f64],
        yd: &[f64],
        stride: usize,
        out: &mut [f64],
    ) {
        fn go<const N: usize>(
            p: &Packed,
            degrees: &[usize],
            k: usize,
            w: &[f64],
            yd: &[f64],
            stride: usize,
            out: &mut [f64],
        ) {
            let (c, _) = p.c.as_chunks::<N>();
            let (w, _) = w.as_chunks::<N>();
            for (i, ((o, c), w)) in out.iter_mut().zip(c).zip(w).enumerate() {
                let mut acc = 0.0;
                for j in 0..N {
                    acc += c[j] * w[j];
                }
                *o = yd[i * stride + degrees[i] + k] + acc;
            }
        }
        match self.n {
            1 => go::<1>(self, degrees, k, w, yd, stride, out),
            2 => go::<2>(self, degrees, k, w, yd, stride, out),
            3 => go::<3>(self, degrees, k, w, yd, stride, out),
            4 => go::<4>(self, degrees, k, w, yd, stride, out),
            5 => go::<5>(self, degrees, k, w, yd, stride, out),
            6 => go::<6>(self, degrees, k, w, yd, stride, out),
            7 => go::<7>(self, degrees, k, w, yd, stride, out),
            _ => go::<8>(self, degrees, k, w, yd, stride, out),
        }
    }

    /// x_k' = A x_k + B e, e_i = y_i - y_d,i, channel by channel ([`rates_n`]'s arithmetic).
    fn rates(&self, xk: &[f64], y: &[f64], yd: &[f64], stride: usize, dxk: &mut [f64]) {
        fn go<const N: usize>(
            p: &Packed,
            xk: &[f64],
            y: &[f64],
            yd: &[f64],
            stride: usize,
            dxk: &mut [f64],
        ) {
            for i in 0..p.b.len() / N {
                let a: &[[f64; N]; N] = p.a_cols[i * N * N..(i + 1) * N * N]
                    .as_chunks::<N>()
                    .0
                    .try_into()
                    .unwrap();
                let b: &[f64; N] = p.b[i * N..(i + 1) * N].try_into().unwrap();
                let x: &[f64; N] = xk[i * N..(i + 1) * N].try_into().unwrap();
                let e = y[i] - yd[i * stride];
                let mut acc = [0.0; N];
                for j in 0..N {
                    let xj = x[j];
                    for r in 0..N {
                        acc[r] += a[j][r] * xj;
                    }
                }
                let dx: &mut [f64; N] = (&mut dxk[i * N..(i + 1) * N]).try_into().unwrap();
                for r in 0..N {
                    dx[r] = acc[r] + b[r] * e;
                }
            }
        }
        match self.n {
            1 => go::<1>(self, xk, y, yd, stride, dxk),
            2 => go::<2>(self, xk, y, yd, stride, dxk),
            3 => go::<3>(self, xk, y, yd, stride, dxk),
            4 => go::<4>(self, xk, y, yd, stride, dxk),
            5 => go::<5>(self, xk, y, yd, stride, dxk),
            6 => go::<6>(self, xk, y, yd, stride, dxk),
            7 => go::<7>(self, xk, y, yd, stride, dxk),
            _ => go::<8>(self, xk, y, yd, stride, dxk),
        }
    }
}

/// The packed controller on two runs at once ([`feedlin_model::F2`], lane k of run k, both runs with this controller): the same products
/// in the same order as [`Packed::outputs`] and [`Packed::rates`], so each lane has the f64 path's bits.
impl Outer {
    /// Whether the two-lane right-hand side can run this controller: channels packed, and `o` the same controller.
    pub fn lanes_with(&self, o: &Outer) -> bool {
        match (&self.packed, &o.packed) {
            (Some(a), Some(b)) => {
                a.n == b.n
                    && a.a_cols == b.a_cols
                    && a.b == b.b
                    && a.c == b.c
                    && self.degrees == o.degrees
                    && self.nk == o.nk
            }
            _ => false,
        }
    }

    /// [`Outer::v`] into `v`, [`Outer::deriv`] into `dxk` and [`Outer::v_dot`] into `v_dot` on two lanes in one pass over the channels
    /// (each entry's arithmetic that of [`Packed::outputs`] and [`Packed::rates`], so each lane has the f64 path's bits); packed controllers only.
    #[allow(clippy::too_many_arguments, reason = "signals of one evaluation")]
    pub fn all2(
        &self,
        xk: &[F2],
        y: &[F2],
        yd: &[F2],
        stride: usize,
        v: &mut [F2],
        dxk: &mut [F2],
        v_dot: &mut [F2],
    ) {
        #[allow(clippy::too_many_arguments, reason = "as above")]
        fn go<const N: usize>(
            p: &Packed,
            degrees: &[usize],
            xk: &[F2],
            y: &[F2],
            yd: &[F2],
            stride: usize,
            v: &mut [F2],
            dxk: &mut [F2],
            v_dot: &mut [F2],
        ) {
            let channels = p.b.len() / N;
            let (a_all, _) = p.lanes[0].as_chunks::<N>();
            let (b_all, _) = p.lanes[1].as_chunks::<N>();
            let (c_all, _) = p.lanes[2].as_chunks::<N>();
            let (x_all, _) = xk.as_chunks::<N>();
            let (dx_all, _) = dxk.as_chunks_mut::<N>();
            for i in 0..channels {
                let (a, b, c, x) = (&a_all[i * N..(i + 1) * N], &b_all[i], &c_all[i], &x_all[i]);
                let row = &yd[i * stride..];
                let mut acc = F2::ZERO;
                for j in 0..N {
                    acc += c[j] * x[j];
                }
                v[i] = row[degrees[i]] + acc;
                let e = y[i] - row[0];
                let mut acc = [F2::ZERO; N];
                for j in 0..N {
                    let xj = x[j];
                    for r in 0..N {
                        acc[r] += a[j][r] * xj;
                    }
                }
                let dx = &mut dx_all[i];
                for r in 0..N {
                    dx[r] = acc[r] + b[r] * e;
                }
                let mut acc = F2::ZERO;
                for j in 0..N {
                    acc += c[j] * dx[j];
                }
                v_dot[i] = row[degrees[i] + 1] + acc;
            }
        }
        let p = self.packed.as_ref().expect("a packed controller");
        let d = &self.degrees;
        match p.n {
            1 => go::<1>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            2 => go::<2>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            3 => go::<3>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            4 => go::<4>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            5 => go::<5>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            6 => go::<6>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            7 => go::<7>(p, d, xk, y, yd, stride, v, dxk, v_dot),
            _ => go::<8>(p, d, xk, y, yd, stride, v, dxk, v_dot),
        }
    }
}

/// Sum of a_j b_j from j = 0 up, starting at 0.
fn dot_seq(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = 0.0;
    for (a, b) in a.iter().zip(b) {
        acc += a * b;
    }
    acc
}

/// [`dot_seq`] of the first N entries, with N known to the compiler (unrolled, no bounds checks in the loop).
#[inline(always)]
fn dot_n<const N: usize>(a: &[f64], b: &[f64]) -> f64 {
    let (a, b): (&[f64; N], &[f64; N]) = (a[..N].try_into().unwrap(), b[..N].try_into().unwrap());
    let mut acc = 0.0;
    for j in 0..N {
        acc += a[j] * b[j];
    }
    acc
}

/// [`Flat::rates`] for n = N: the rows accumulate side by side (each row's sum in the same order as [`dot_n`], so the same bits),
/// which the compiler turns into vector operations across rows.
#[inline(always)]
fn rates_n<const N: usize>(f: &Flat, x: &[f64], e: f64, dx: &mut [f64]) {
    let x: &[f64; N] = x[..N].try_into().unwrap();
    let b: &[f64; N] = f.b[..N].try_into().unwrap();
    let cols: &[[f64; N]; N] = f.a_cols.as_chunks::<N>().0[..N].try_into().unwrap();
    let mut acc = [0.0; N];
    for (col, xj) in cols.iter().zip(x) {
        for a in 0..N {
            acc[a] += col[a] * xj;
        }
    }
    let dx: &mut [f64; N] = (&mut dx[..N]).try_into().unwrap();
    for a in 0..N {
        dx[a] = acc[a] + b[a] * e;
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// The state gains (after the integral gain, if any) and the integral term k_I q.
fn split<'a>(gains: &'a [f64], integral: Option<usize>, xk: &[f64]) -> (&'a [f64], f64) {
    match integral {
        Some(off) => (&gains[1..], gains[0] * xk[off]),
        None => (gains, 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// v of a design for outputs `y`, coordinates `z` and reference rows `yd` (stride 4).
    fn v_of(o: &Outer, xk: &[f64], z: &[f64], yd: &[f64]) -> Vec<f64> {
        let mut v = vec![0.0; o.degrees.len()];
        o.v(xk, z, yd, 4, &mut v);
        v
    }

    #[test]
    fn packed_channels_give_the_per_channel_bits() {
        // Loop-shaping designs of several orders (relative degrees 1 to 3, with and without integral action): the packed
        // right-hand side must reproduce the channel-by-channel arithmetic exactly, since runs are compared byte for byte.
        for (r, integral) in [(1, false), (2, false), (2, true), (3, false), (3, true)] {
            let o = Outer::design(ControllerKind::Lsdp, &[r, r, r], &[1.5, 2.0, 3.0], integral)
                .unwrap();
            let mut slow = o.clone();
            slow.packed = None;
            let n = o.nk() / 3;
            assert_eq!(
                o.packed.is_some(),
                n <= 8,
                "r = {r}, integral {integral}, n = {n}"
            );
            let stride = r + 2;
            let mut rng = crate::verify::Rng(7 + r as u64);
            let xk: Vec<f64> = (0..o.nk()).map(|_| rng.range(-2.0, 2.0)).collect();
            let y: Vec<f64> = (0..3).map(|_| rng.range(-1.0, 1.0)).collect();
            let yd: Vec<f64> = (0..3 * stride).map(|_| rng.range(-1.0, 1.0)).collect();
            let run = |o: &Outer| {
                let (mut v, mut dxk, mut vd) = (vec![0.0; 3], vec![0.0; o.nk()], vec![0.0; 3]);
                o.v_compensated(&xk, &[], &yd, stride, &[], &mut v);
                o.deriv_compensated(&xk, &y, &yd, stride, &[], &mut dxk);
                o.v_dot(&dxk, &y, &[], &yd, stride, &[0.0; 3], &mut vd);
                let bits = |w: &[f64]| w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                (bits(&v), bits(&dxk), bits(&vd))
            };
            assert_eq!(run(&o), run(&slow), "r = {r}, integral {integral}");
        }
    }

    #[test]
    fn lsdp_rate_matches_finite_difference_of_output() {
        for integral in [false, true] {
            let o = Outer::design(ControllerKind::Lsdp, &[2, 3], &[2.0, 1.0], integral).unwrap();
            let xk: Vec<f64> = (0..o.nk()).map(|i| 0.1 * i as f64 - 0.3).collect();
            // Outputs 0.4 and -0.7 against a zero reference; stride r + 2 for v'.
            let (y, yd) = ([0.4, -0.7], [0.0; 10]);
            let mut d = vec![0.0; o.nk()];
            o.deriv(&xk, &y, &yd, 5, &mut d);
            let h = 1e-6;
            let xp: Vec<f64> = xk.iter().zip(&d).map(|(x, d)| x + h * d).collect();
            let xm: Vec<f64> = xk.iter().zip(&d).map(|(x, d)| x - h * d).collect();
            let (mut vp, mut vm) = (vec![0.0; 2], vec![0.0; 2]);
            o.v(&xp, &[], &yd, 5, &mut vp);
            o.v(&xm, &[], &yd, 5, &mut vm);
            let mut vd = vec![0.0; 2];
            o.v_dot(&d, &y, &[], &yd, 5, &[0.0, 0.0], &mut vd);
            for i in 0..2 {
                let fd = (vp[i] - vm[i]) / (2.0 * h);
                assert!(
                    (fd - vd[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{fd} vs {}",
                    vd[i]
                );
            }
        }
    }

    #[test]
    fn lqr_gains_put_the_chain_poles_on_a_butterworth_circle_of_radius_wc() {
        for (r, integral) in [(2usize, false), (3, false), (2, true)] {
            let w = 1.7;
            let o = Outer::design(ControllerKind::Lqr, &[r], &[w], integral).unwrap();
            let Channel::Static { gains, .. } = &o.channels[0] else {
                panic!("static")
            };
            // With integral action the gains close the chain extended by the error integral.
            let order = r + usize::from(integral);
            let chain = StateSpace::integrator_chain(order);
            let k = DMatrix::from_row_slice(1, order, gains);
            let acl = &chain.a - &chain.b * k;
            for ev in crate::control::statespace::eigenvalues(&acl).unwrap() {
                assert!(ev.re < 0.0, "unstable pole {ev}");
                assert!(
                    (ev.norm() - w).abs() < 1e-6 * w,
                    "pole {ev} not on radius {w}"
                );
            }
        }
    }

    #[test]
    fn placement_closes_chain_with_poles_at_minus_w_and_feeds_the_reference_forward() {
        // y'' = v with v = y_d'' - (k0 (y - y_d) + k1 (y' - y_d')): (s + w)^2 gives k0 = w^2, k1 = 2 w.
        let o = Outer::design(ControllerKind::Place, &[2], &[3.0], false).unwrap();
        assert_eq!(v_of(&o, &[], &[1.0, 0.0], &[0.0; 4]), vec![-9.0]);
        assert_eq!(v_of(&o, &[], &[0.0, 1.0], &[0.0; 4]), vec![-6.0]);
        assert_eq!(v_of(&o, &[], &[1.0, 1.0], &[1.0, 1.0, 0.5, 0.0]), vec![0.5]);
        // v' = y_d^(3) - (k0 (y' - y_d') + k1 (y'' - y_d'')).
        let mut vd = [0.0];
        o.v_dot(&[], &[0.0], &[0.0, 1.0], &[0.0; 4], 4, &[2.0], &mut vd);
        assert_eq!(vd, [-9.0 - 12.0]);
        // With the extra pole: (s + w)^3 = s^3 + 3 w s^2 + 3 w^2 s + w^3, the integral gain first.
        let o = Outer::design(ControllerKind::Place, &[2], &[3.0], true).unwrap();
        assert_eq!(o.nk(), 1);
        assert_eq!(v_of(&o, &[1.0], &[0.0, 0.0], &[0.0; 4]), vec![-27.0]);
    }

    #[test]
    fn zero_order_hold_discretisation_is_exact_for_the_controller_states() {
        // Under a constant error the ZOH step equals integrating x' = A x + B e over ts.
        for (r, integral, ts) in [(2, true, 0.01), (4, false, 0.01), (4, false, 5e-5)] {
            let mut o = Outer::design(ControllerKind::Lsdp, &[r], &[2.0], integral).unwrap();
            o.discretise(ts);
            let (y, yd) = ([0.3], [0.0; 6]);
            let mut xk = vec![0.05; o.nk()];
            let mut exact = xk.clone();
            let mut tmp = vec![0.0; o.nk()];
            o.step(&mut xk, &y, &yd, 6, ts, &mut tmp);
            let steps = 10_000;
            let h = ts / steps as f64;
            let mut d = vec![0.0; o.nk()];
            for _ in 0..steps {
                // Midpoint rule: second order, ample at h = 1e-6 s.
                o.deriv(&exact, &y, &yd, 6, &mut d);
                let mid: Vec<f64> = exact.iter().zip(&d).map(|(x, d)| x + 0.5 * h * d).collect();
                o.deriv(&mid, &y, &yd, 6, &mut d);
                exact.iter_mut().zip(&d).for_each(|(x, d)| *x += h * d);
            }
            for (a, b) in xk.iter().zip(&exact) {
                assert!(
                    (a - b).abs() < 1e-9 * (1.0 + b.abs()),
                    "r={r} ts={ts}: {a} vs {b}"
                );
            }
        }
    }
}
