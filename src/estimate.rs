//! State estimation: [`Ekf`], a continuous-discrete extended Kalman filter over any [`EkfModel`] (issue 35, item 3).
//!
//! The plant is x' = f(x, u) + w with w white noise of spectral density Q (n x n, units (state rate)^2 / Hz), sampled by
//! y = h_m(x) + v with v ~ N(0, R) per sample. The filter keeps the estimate x and its covariance P:
//!
//! - [`Ekf::predict`] holds u over dt and integrates the joint system x' = f(x, u), P' = A P + P A^T + Q (A = df/dx at the
//!   stage state) by one classical RK4 step. Integrating P on the same stages as x (instead of discretising A once at the start
//!   of the interval, Phi = I + A dt) keeps the covariance propagation as accurate as the state's, fourth order in dt, so a
//!   linear plant reproduces the exact discrete Kalman filter to rounding and a nonlinear one sees A where the state was.
//!   Each stage's slope is formed as M + M^T + Q with M = A P, so P stays exactly symmetric. RK4 is not a congruence,
//!   so a step whose truncation error exceeds P's smallest eigenvalue could make P indefinite; the predicted P is checked
//!   by Cholesky and such a step is refused (shorten it) instead of carried into the next update.
//! - [`Ekf::update`] forms nu = y - h_m(x), H = dh_m/dx, S = H P H^T + R (Cholesky; not positive definite is an error),
//!   K = P H^T S^-1, x += K nu and the Joseph form P = (I - K H) P (I - K H)^T + K R K^T, symmetrised. The Joseph form is a
//!   sum of two positive semidefinite terms, so rounding cannot make P indefinite the way the short form (I - K H) P does when
//!   a measurement is much more accurate than the prior (exactly the encoder case). It returns nu, S and the NIS
//!   nu^T S^-1 nu for consistency tests.
//! - [`Ekf::nees`] is (x_true - x)^T P^-1 (x_true - x) for Monte Carlo consistency tests.
//!
//! Every buffer is allocated once in [`Ekf::new`]; predict and update allocate nothing (the Cholesky factor of S reuses its
//! buffer, which is only reallocated after a failed factorisation). A non-finite input or model value, or an S or P that is
//! not positive definite, is an [`EstimateError`] and leaves the filter as it was.

use nalgebra::{Cholesky, DMatrix, DVector};
use std::fmt;

/// The model an [`Ekf`] runs on: dynamics, their Jacobian, the measurement function and its Jacobian.
///
/// Jacobian outputs arrive zeroed and sized (n x n, m x n), so an implementation writes only its nonzero entries.
pub trait EkfModel {
    /// Number of states n.
    fn states(&self) -> usize;
    /// Number of inputs (the length of u in [`Ekf::predict`]).
    fn inputs(&self) -> usize;
    /// Number of measurements m.
    fn measurements(&self) -> usize;
    /// x' = f(x, u) into `xdot` (length n).
    fn xdot(&self, x: &[f64], u: &[f64], xdot: &mut [f64]);
    /// A = df/dx at (x, u) into `a` (n x n).
    fn xdot_jacobian(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>);
    /// y_m = h_m(x) into `y` (length m).
    fn meas(&self, x: &[f64], y: &mut [f64]);
    /// H = dh_m/dx at x into `h` (m x n).
    fn meas_jacobian(&self, x: &[f64], h: &mut DMatrix<f64>);
}

/// An [`EkfModel`] made of four closures (tests, and models written by hand).
pub struct ClosureModel<F, A, Hm, Hj> {
    pub n: usize,
    pub inputs: usize,
    pub m: usize,
    pub f: F,
    pub a: A,
    pub h: Hm,
    pub h_jacobian: Hj,
}

impl<F, A, Hm, Hj> EkfModel for ClosureModel<F, A, Hm, Hj>
where
    F: Fn(&[f64], &[f64], &mut [f64]),
    A: Fn(&[f64], &[f64], &mut DMatrix<f64>),
    Hm: Fn(&[f64], &mut [f64]),
    Hj: Fn(&[f64], &mut DMatrix<f64>),
{
    fn states(&self) -> usize {
        self.n
    }
    fn inputs(&self) -> usize {
        self.inputs
    }
    fn measurements(&self) -> usize {
        self.m
    }
    fn xdot(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        (self.f)(x, u, xdot)
    }
    fn xdot_jacobian(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>) {
        (self.a)(x, u, a)
    }
    fn meas(&self, x: &[f64], y: &mut [f64]) {
        (self.h)(x, y)
    }
    fn meas_jacobian(&self, x: &[f64], h: &mut DMatrix<f64>) {
        (self.h_jacobian)(x, h)
    }
}

/// Why the filter refused a step (the filter is left as it was).
#[derive(Debug, Clone, PartialEq)]
pub enum EstimateError {
    /// An argument has the wrong size: what, expected, got.
    Dimension(&'static str, usize, usize),
    /// An argument or a model value is NaN or infinite (which one).
    NonFinite(&'static str),
    /// A matrix that must be symmetric positive definite is not (which one).
    NotPositiveDefinite(&'static str),
    /// The time step is negative.
    NegativeStep(f64),
}

impl fmt::Display for EstimateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EstimateError::Dimension(what, want, got) => {
                write!(f, "estimator: {what} has size {got}, expected {want}")
            }
            EstimateError::NonFinite(what) => write!(f, "estimator: {what} is not finite"),
            EstimateError::NotPositiveDefinite(what) => {
                write!(f, "estimator: {what} is not symmetric positive definite")
            }
            EstimateError::NegativeStep(dt) => write!(f, "estimator: time step {dt} is negative"),
        }
    }
}

impl std::error::Error for EstimateError {}

/// The result of a measurement update: innovation nu = y - h_m(x_prior), its covariance S, and NIS = nu^T S^-1 nu.
#[derive(Debug)]
pub struct Innovation<'a> {
    pub nu: &'a DVector<f64>,
    pub s: &'a DMatrix<f64>,
    pub nis: f64,
}

/// A continuous-discrete extended Kalman filter (see the module documentation for the equations).
pub struct Ekf<M: EkfModel> {
    model: M,
    x: DVector<f64>,
    p: DMatrix<f64>,
    q: DMatrix<f64>,
    // Prediction work: RK4 slopes of x and P, the stage state and covariance, A, A P.
    kx: [DVector<f64>; 4],
    kp: [DMatrix<f64>; 4],
    xs: DVector<f64>,
    ps: DMatrix<f64>,
    a: DMatrix<f64>,
    ap: DMatrix<f64>,
    // Update work.
    hx: DVector<f64>,
    h: DMatrix<f64>,
    ht: DMatrix<f64>,
    nu: DVector<f64>,
    s: DMatrix<f64>,
    chol: DMatrix<f64>,
    pht: DMatrix<f64>,
    kt: DMatrix<f64>,
    k: DMatrix<f64>,
    ikh: DMatrix<f64>,
    ikh_t: DMatrix<f64>,
    nn: DMatrix<f64>,
    kr: DMatrix<f64>,
    w: DVector<f64>,
    // Candidates, committed only when finite.
    x_new: DVector<f64>,
    p_new: DMatrix<f64>,
    // NEES work.
    e: DVector<f64>,
    pchol: DMatrix<f64>,
}

fn all_finite<'a>(v: impl IntoIterator<Item = &'a f64>) -> bool {
    v.into_iter().all(|x| x.is_finite())
}

fn check_square(what: &'static str, m: &DMatrix<f64>, n: usize) -> Result<(), EstimateError> {
    if m.nrows() != n {
        return Err(EstimateError::Dimension(what, n, m.nrows()));
    }
    if m.ncols() != n {
        return Err(EstimateError::Dimension(what, n, m.ncols()));
    }
    if !all_finite(m.iter()) {
        return Err(EstimateError::NonFinite(what));
    }
    Ok(())
}

fn is_symmetric(m: &DMatrix<f64>) -> bool {
    let n = m.nrows();
    let scale = m.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    (0..n).all(|i| (0..i).all(|j| (m[(i, j)] - m[(j, i)]).abs() <= 1e-12 * scale))
}

/// dst += c src, element by element, in place.
fn add_scaled(dst: &mut DMatrix<f64>, c: f64, src: &DMatrix<f64>) {
    for (d, s) in dst.as_mut_slice().iter_mut().zip(src.as_slice()) {
        *d += c * s;
    }
}

/// Makes `m` exactly symmetric by averaging it with its transpose.
fn symmetrise(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// Cholesky factorisation of `src` in the buffer `buf` without allocating on success; None when not positive definite.
fn factor(buf: &mut DMatrix<f64>, src: &DMatrix<f64>) -> Option<Cholesky<f64, nalgebra::Dyn>> {
    let n = src.nrows();
    buf.copy_from(src);
    let owned = std::mem::replace(buf, DMatrix::zeros(0, 0));
    match Cholesky::new(owned) {
        Some(c) => Some(c),
        None => {
            // The failed factorisation consumed the buffer: only this error path allocates.
            *buf = DMatrix::zeros(n, n);
            None
        }
    }
}

impl<M: EkfModel> Ekf<M> {
    /// A filter at estimate `x0` with covariance `p0` (symmetric positive definite) and process noise spectral density `q`
    /// (symmetric, n x n, nonnegative diagonal).
    pub fn new(
        model: M,
        x0: &[f64],
        p0: &DMatrix<f64>,
        q: &DMatrix<f64>,
    ) -> Result<Self, EstimateError> {
        let n = model.states();
        let m = model.measurements();
        if x0.len() != n {
            return Err(EstimateError::Dimension("initial estimate", n, x0.len()));
        }
        if !all_finite(x0) {
            return Err(EstimateError::NonFinite("initial estimate"));
        }
        check_square("initial covariance", p0, n)?;
        check_square("process noise", q, n)?;
        if !is_symmetric(p0) || Cholesky::new(p0.clone()).is_none() {
            return Err(EstimateError::NotPositiveDefinite("initial covariance"));
        }
        if !is_symmetric(q) || (0..n).any(|i| q[(i, i)] < 0.0) {
            return Err(EstimateError::NotPositiveDefinite("process noise"));
        }
        let mut p = p0.clone();
        symmetrise(&mut p);
        let mut qs = q.clone();
        symmetrise(&mut qs);
        let vn = || DVector::zeros(n);
        let mnn = || DMatrix::zeros(n, n);
        Ok(Ekf {
            x: DVector::from_column_slice(x0),
            p,
            q: qs,
            kx: [vn(), vn(), vn(), vn()],
            kp: [mnn(), mnn(), mnn(), mnn()],
            xs: vn(),
            ps: mnn(),
            a: mnn(),
            ap: mnn(),
            hx: DVector::zeros(m),
            h: DMatrix::zeros(m, n),
            ht: DMatrix::zeros(n, m),
            nu: DVector::zeros(m),
            s: DMatrix::zeros(m, m),
            chol: DMatrix::zeros(m, m),
            pht: DMatrix::zeros(n, m),
            kt: DMatrix::zeros(m, n),
            k: DMatrix::zeros(n, m),
            ikh: mnn(),
            ikh_t: mnn(),
            nn: mnn(),
            kr: DMatrix::zeros(n, m),
            w: DVector::zeros(m),
            x_new: vn(),
            p_new: mnn(),
            e: vn(),
            pchol: mnn(),
            model,
        })
    }

    /// The state estimate.
    pub fn x(&self) -> &DVector<f64> {
        &self.x
    }

    /// The estimate's covariance (exactly symmetric).
    pub fn p(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Slope of (x, P) at the stage (self.xs, self.ps) into kx[i], kp[i].
    fn slope(&mut self, i: usize, u: &[f64]) -> Result<(), EstimateError> {
        let n = self.x.len();
        self.model
            .xdot(self.xs.as_slice(), u, self.kx[i].as_mut_slice());
        if !all_finite(self.kx[i].iter()) {
            return Err(EstimateError::NonFinite("xdot"));
        }
        self.a.fill(0.0);
        self.model.xdot_jacobian(self.xs.as_slice(), u, &mut self.a);
        if !all_finite(self.a.iter()) {
            return Err(EstimateError::NonFinite("xdot_jacobian"));
        }
        self.ap.gemm(1.0, &self.a, &self.ps, 0.0);
        // A P + P A^T = M + M^T for symmetric P; summing pairs keeps the slope exactly symmetric.
        let kp = &mut self.kp[i];
        for j in 0..n {
            for r in 0..n {
                kp[(r, j)] = self.ap[(r, j)] + self.ap[(j, r)] + self.q[(r, j)];
            }
        }
        Ok(())
    }

    /// Propagates the estimate and covariance over `dt` with the input `u` held (one RK4 step; call repeatedly for steps
    /// longer than the dynamics allow).
    pub fn predict(&mut self, u: &[f64], dt: f64) -> Result<(), EstimateError> {
        if u.len() != self.model.inputs() {
            return Err(EstimateError::Dimension(
                "input",
                self.model.inputs(),
                u.len(),
            ));
        }
        if !all_finite(u) {
            return Err(EstimateError::NonFinite("input"));
        }
        if !dt.is_finite() {
            return Err(EstimateError::NonFinite("time step"));
        }
        if dt < 0.0 {
            return Err(EstimateError::NegativeStep(dt));
        }
        const STAGE: [f64; 3] = [0.5, 0.5, 1.0];
        self.xs.copy_from(&self.x);
        self.ps.copy_from(&self.p);
        self.slope(0, u)?;
        for (i, c) in STAGE.iter().enumerate() {
            self.xs.copy_from(&self.x);
            self.xs.axpy(c * dt, &self.kx[i], 1.0);
            self.ps.copy_from(&self.p);
            add_scaled(&mut self.ps, c * dt, &self.kp[i]);
            self.slope(i + 1, u)?;
        }
        self.x_new.copy_from(&self.x);
        self.p_new.copy_from(&self.p);
        for (i, w) in [1.0, 2.0, 2.0, 1.0].iter().enumerate() {
            self.x_new.axpy(w * dt / 6.0, &self.kx[i], 1.0);
            add_scaled(&mut self.p_new, w * dt / 6.0, &self.kp[i]);
        }
        if !all_finite(self.x_new.iter()) || !all_finite(self.p_new.iter()) {
            return Err(EstimateError::NonFinite("predicted state or covariance"));
        }
        symmetrise(&mut self.p_new);
        // RK4 on P is not a congruence: with P far more ill-conditioned than the step's truncation error the result can be
        // indefinite. Refuse it rather than carry it into the next update.
        match factor(&mut self.pchol, &self.p_new) {
            Some(c) => self.pchol = c.unpack(),
            None => {
                return Err(EstimateError::NotPositiveDefinite(
                    "predicted covariance P (shorten the step)",
                ))
            }
        }
        std::mem::swap(&mut self.x, &mut self.x_new);
        std::mem::swap(&mut self.p, &mut self.p_new);
        Ok(())
    }

    /// Fuses the measurement `y` with noise covariance `r` (m x m, symmetric). Returns the innovation, its covariance S and
    /// the NIS; an S that is not positive definite or a non-finite value is an error and leaves the filter unchanged.
    pub fn update(&mut self, y: &[f64], r: &DMatrix<f64>) -> Result<Innovation<'_>, EstimateError> {
        let m = self.model.measurements();
        if y.len() != m {
            return Err(EstimateError::Dimension("measurement", m, y.len()));
        }
        if !all_finite(y) {
            return Err(EstimateError::NonFinite("measurement"));
        }
        check_square("measurement noise", r, m)?;
        if !is_symmetric(r) {
            return Err(EstimateError::NotPositiveDefinite("measurement noise"));
        }
        self.model.meas(self.x.as_slice(), self.hx.as_mut_slice());
        if !all_finite(self.hx.iter()) {
            return Err(EstimateError::NonFinite("meas"));
        }
        self.h.fill(0.0);
        self.model.meas_jacobian(self.x.as_slice(), &mut self.h);
        if !all_finite(self.h.iter()) {
            return Err(EstimateError::NonFinite("meas_jacobian"));
        }
        for ((nu, y), hx) in self.nu.iter_mut().zip(y).zip(self.hx.iter()) {
            *nu = y - hx;
        }
        self.h.transpose_to(&mut self.ht);
        self.pht.gemm(1.0, &self.p, &self.ht, 0.0);
        self.s.gemm_tr(1.0, &self.ht, &self.pht, 0.0);
        self.s += r;
        symmetrise(&mut self.s);
        let Some(chol) = factor(&mut self.chol, &self.s) else {
            return Err(EstimateError::NotPositiveDefinite(
                "innovation covariance S",
            ));
        };
        // K^T = S^-1 H P (P symmetric), so K needs no explicit inverse.
        self.pht.transpose_to(&mut self.kt);
        chol.solve_mut(&mut self.kt);
        self.w.copy_from(&self.nu);
        chol.solve_mut(&mut self.w);
        let nis = self.nu.dot(&self.w);
        self.chol = chol.unpack();
        self.kt.transpose_to(&mut self.k);
        self.x_new.copy_from(&self.x);
        self.x_new.gemv(1.0, &self.k, &self.nu, 1.0);
        // Joseph form: (I - K H) P (I - K H)^T + K R K^T.
        self.ikh.gemm(-1.0, &self.k, &self.h, 0.0);
        for i in 0..self.x.len() {
            self.ikh[(i, i)] += 1.0;
        }
        self.ikh.transpose_to(&mut self.ikh_t);
        self.nn.gemm(1.0, &self.ikh, &self.p, 0.0);
        self.p_new.gemm(1.0, &self.nn, &self.ikh_t, 0.0);
        self.kr.gemm(1.0, &self.k, r, 0.0);
        self.p_new.gemm(1.0, &self.kr, &self.kt, 1.0);
        if !nis.is_finite() || !all_finite(self.x_new.iter()) || !all_finite(self.p_new.iter()) {
            return Err(EstimateError::NonFinite("updated state or covariance"));
        }
        symmetrise(&mut self.p_new);
        std::mem::swap(&mut self.x, &mut self.x_new);
        std::mem::swap(&mut self.p, &mut self.p_new);
        Ok(Innovation {
            nu: &self.nu,
            s: &self.s,
            nis,
        })
    }

    /// Normalised estimation error squared (x_true - x)^T P^-1 (x_true - x), the Monte Carlo consistency statistic
    /// (chi-square with n degrees of freedom for a consistent filter).
    pub fn nees(&mut self, x_true: &[f64]) -> Result<f64, EstimateError> {
        let n = self.x.len();
        if x_true.len() != n {
            return Err(EstimateError::Dimension("true state", n, x_true.len()));
        }
        if !all_finite(x_true) {
            return Err(EstimateError::NonFinite("true state"));
        }
        for ((e, t), x) in self.e.iter_mut().zip(x_true).zip(self.x.iter()) {
            *e = t - x;
        }
        let Some(chol) = factor(&mut self.pchol, &self.p) else {
            return Err(EstimateError::NotPositiveDefinite("covariance P"));
        };
        self.x_new.copy_from(&self.e);
        chol.solve_mut(&mut self.x_new);
        self.pchol = chol.unpack();
        Ok(self.e.dot(&self.x_new))
    }
}

/// An [`EkfModel`] over a generated model's `xdot`, `xdot_jacobian`, `meas` and `meas_jacobian` (models with `[measurements]`),
/// at fixed parameters. Each call writes into a scratch buffer allocated once, then into the filter's column-major matrix.
pub struct ModelEkf<'a> {
    model: &'a dyn feedlin_model::Model,
    params: Vec<f64>,
    ids: [usize; 4],
    n: usize,
    nu: usize,
    m: usize,
    scratch: std::cell::RefCell<Vec<f64>>,
}

impl<'a> ModelEkf<'a> {
    /// The filter model of `model` at parameters `params` (spec order); an error naming what is missing for a model without `[measurements]`.
    pub fn new(
        model: &'a dyn feedlin_model::Model,
        params: &[f64],
    ) -> Result<ModelEkf<'a>, String> {
        use feedlin_model::Function as F;
        let info = model.info();
        let est = model.estimation().ok_or_else(|| {
            format!(
                "model {} declares no [measurements]: it has no estimator",
                info.name
            )
        })?;
        let id = |f: F| {
            info.index(f)
                .ok_or_else(|| format!("model {} has no generated `{}`", info.name, f.name()))
        };
        let ids = [
            id(F::Xdot)?,
            id(F::XdotJacobian)?,
            id(F::Meas)?,
            id(F::MeasJacobian)?,
        ];
        if params.len() != info.param_names.len() {
            return Err(format!(
                "{} parameters given, model {} has {}",
                params.len(),
                info.name,
                info.param_names.len()
            ));
        }
        let (n, m) = (info.state_names.len(), est.measurements.len());
        Ok(ModelEkf {
            model,
            params: params.to_vec(),
            ids,
            n,
            nu: info.input_names.len(),
            m,
            scratch: std::cell::RefCell::new(vec![0.0; n * n.max(m)]),
        })
    }

    fn call(&self, which: usize, x: &[f64], u: &[f64], out: &mut [f64]) {
        let a = feedlin_model::Args {
            x,
            u,
            p: &self.params,
            ..Default::default()
        };
        // A refused call (wrong length) leaves NaN, which the filter reports as a non-finite model value.
        if self.model.call(self.ids[which], &a, out).is_err() {
            out.fill(f64::NAN);
        }
    }

    fn matrix(&self, which: usize, x: &[f64], u: &[f64], rows: usize, dst: &mut DMatrix<f64>) {
        let mut s = self.scratch.borrow_mut();
        let buf = &mut s[..rows * self.n];
        self.call(which, x, u, buf);
        for i in 0..rows {
            for j in 0..self.n {
                dst[(i, j)] = buf[i * self.n + j];
            }
        }
    }
}

impl EkfModel for ModelEkf<'_> {
    fn states(&self) -> usize {
        self.n
    }
    fn inputs(&self) -> usize {
        self.nu
    }
    fn measurements(&self) -> usize {
        self.m
    }
    fn xdot(&self, x: &[f64], u: &[f64], xdot: &mut [f64]) {
        self.call(0, x, u, xdot)
    }
    fn xdot_jacobian(&self, x: &[f64], u: &[f64], a: &mut DMatrix<f64>) {
        self.matrix(1, x, u, self.n, a)
    }
    fn meas(&self, x: &[f64], y: &mut [f64]) {
        self.call(2, x, &[], y)
    }
    fn meas_jacobian(&self, x: &[f64], h: &mut DMatrix<f64>) {
        self.matrix(3, x, &[], self.m, h)
    }
}
