//! Continuous algebraic Riccati equations (control and filter forms), solved with the matrix sign function of the Hamiltonian.
//!
//! Control form: A'X + XA - X B R^-1 B' X + Q = 0, stabilising solution (A - B R^-1 B' X Hurwitz).
//! Filter form, by duality: A Z + Z A' - Z C' V^-1 C Z + W = 0 (A - Z C' V^-1 C Hurwitz).
//!
//! Method: the stabilising solution spans the stable invariant subspace of the Hamiltonian
//! H = [A, -G; -Q, -A'] with G = B R^-1 B', as the columns of [I; X]. The matrix sign function
//! S = sign(H) is -I on that subspace, so (S + I) [I; X] = 0, an overdetermined linear system
//! for X that needs no eigenvectors (Roberts 1980, "Linear model reduction and solution of the
//! algebraic Riccati equation by use of the sign function", Int. J. Control 32; Byers 1987,
//! "Solving the algebraic Riccati equation with the matrix sign function", Linear Algebra Appl.
//! 85). S comes from the Newton iteration Z <- (c Z + (c Z)^-1) / 2 with determinant scaling
//! c = |det Z|^(-1/2n) (Byers 1987), which converges globally when H has no eigenvalue on the
//! imaginary axis. Picking eigenvectors of H directly is avoided: it is fragile for repeated
//! or close eigenvalues, which integrator chains produce.
//!
//! Scale invariance: before the iteration the equation is rescaled by powers of two (so the
//! rescaling is exact): X = alpha Xs makes ||G|| and ||Q|| equal, and a diagonal change of state
//! units balances H, so weights or states in mixed units do not inflate ||H|| and with it the
//! rounding errors and the imaginary-axis tolerance. Afterwards Newton (Kleinman) steps, each
//! a Lyapunov equation, bring the residual to rounding level; the residual is measured relative
//! to the norms of A, G, Q and X.
//!
//! Refusals: up front only for an eigenvalue of H within rounding of the axis (100 (2n) eps ||H||);
//! H's eigenvalues near the axis can be far less accurate than that, so the verdict is taken on
//! the answer: a rounding-level residual and a closed loop certified stable with a margin above
//! rounding (a positive definite Lyapunov solution P, distance to instability >= 1/(2 ||P||)).
//! Where the sign function's answer fails that, Newton steps from the stabilising solution of a
//! shifted equation (A + sigma I) are tried before refusing.

use super::statespace::{eigenvalues, spectral_abscissa};
use nalgebra::{Complex, DMatrix};
use std::fmt;

/// Why no stabilising solution was returned.
#[derive(Debug, Clone, PartialEq)]
pub enum RiccatiError {
    /// Matrix sizes do not fit; the message says which.
    Dimension(String),
    /// R (or V) is not symmetric positive definite.
    WeightNotPositiveDefinite,
    /// The Hamiltonian has this eigenvalue on (or within rounding of) the imaginary axis: a mode
    /// on the axis is unobservable through Q or uncontrollable through B, and no stabilising
    /// solution exists.
    ImaginaryAxisEigenvalue(Complex<f64>),
    /// The stable subspace of H is not the graph of a matrix: some unstable mode of A is not
    /// stabilisable (control form) or not detectable (filter form).
    NoStabilisingSolution(String),
    /// The sign iteration did not converge in this many steps.
    NoConvergence(usize),
    /// The solution's closed loop has this spectral abscissa: not negative, or closer to the axis
    /// than rounding can tell apart from it.
    NotStabilising(f64),
    /// The relative residual is this large; the problem is too ill-conditioned for this method.
    Residual(f64),
    /// An eigenvalue computation failed.
    Eigen,
}

impl fmt::Display for RiccatiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RiccatiError::Dimension(m) => write!(f, "dimension mismatch: {m}"),
            RiccatiError::WeightNotPositiveDefinite => {
                write!(f, "input (or measurement) weight is not symmetric positive definite")
            }
            RiccatiError::ImaginaryAxisEigenvalue(e) => write!(
                f,
                "hamiltonian has eigenvalue {e} on the imaginary axis: a mode there is not stabilisable or not detectable"
            ),
            RiccatiError::NoStabilisingSolution(m) => write!(f, "no stabilising solution: {m}"),
            RiccatiError::NoConvergence(k) => write!(f, "sign iteration did not converge in {k} steps"),
            RiccatiError::NotStabilising(a) => {
                write!(f, "solution is not stabilising: closed-loop spectral abscissa {a}")
            }
            RiccatiError::Residual(r) => write!(f, "relative residual {r:e} too large"),
            RiccatiError::Eigen => write!(f, "eigenvalue iteration did not converge"),
        }
    }
}

impl std::error::Error for RiccatiError {}

/// The stabilising solution and how well it satisfies the equation.
#[derive(Debug, Clone, PartialEq)]
pub struct CareSolution {
    /// Symmetric stabilising solution.
    pub x: DMatrix<f64>,
    /// ||A'X + XA - XGX + Q||_F / (2 ||A||_F ||X||_F + ||G||_F ||X||_F^2 + ||Q||_F), G = B R^-1 B':
    /// the residual relative to the problem's own scale, a few eps for a backward stable answer.
    pub residual: f64,
    /// Largest real part of the closed-loop eigenvalues (negative); where the eigenvalue iteration
    /// fails on the closed loop, the stability certificate's upper bound -1/(2 ||P||_2) instead.
    pub closed_loop_abscissa: f64,
    /// Newton steps of the sign iteration.
    pub iterations: usize,
}

/// Larger relative residuals mean the answer is not to be trusted.
const MAX_RESIDUAL: f64 = 1e-8;
const MAX_ITER: usize = 100;

fn symmetrise(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

fn check_square(name: &str, m: &DMatrix<f64>, n: usize) -> Result<(), RiccatiError> {
    if m.nrows() == n && m.ncols() == n {
        Ok(())
    } else {
        Err(RiccatiError::Dimension(format!(
            "{name} is {}x{}, expected {n}x{n}",
            m.nrows(),
            m.ncols()
        )))
    }
}

/// Inverse of a symmetric positive definite weight, via Cholesky.
fn spd_inverse(r: &DMatrix<f64>) -> Result<DMatrix<f64>, RiccatiError> {
    let asym = (r - r.transpose()).norm();
    if asym > 1e-12 * r.norm().max(1.0) {
        return Err(RiccatiError::WeightNotPositiveDefinite);
    }
    let chol = symmetrise(r)
        .cholesky()
        .ok_or(RiccatiError::WeightNotPositiveDefinite)?;
    Ok(chol.inverse())
}

/// Control form with a given B R^-1 B': A'X + XA - X G X + Q = 0.
///
/// G and Q must be symmetric positive semidefinite; only their symmetric parts are used.
pub fn care_with_g(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<CareSolution, RiccatiError> {
    let n = a.nrows();
    check_square("A", a, n)?;
    check_square("G", g, n)?;
    check_square("Q", q, n)?;
    if n == 0 {
        return Ok(CareSolution {
            x: DMatrix::zeros(0, 0),
            residual: 0.0,
            closed_loop_abscissa: f64::NEG_INFINITY,
            iterations: 0,
        });
    }
    if a.iter()
        .chain(g.iter())
        .chain(q.iter())
        .any(|v| !v.is_finite())
    {
        return Err(RiccatiError::Dimension("non-finite entries".into()));
    }
    let (g, q) = (symmetrise(g), symmetrise(q));
    let scaling = Scaling::new(a, &g, &q);
    let (sa, sg, sq) = scaling.apply(a, &g, &q);
    let h = hamiltonian(&sa, &sg, &sq);

    // Eigenvalues exactly on the axis (to rounding) mean no stabilising solution: say so up front, since the sign iteration
    // stalls or wanders there. The band is rounding of ||H|| only: an eigenvalue of H can be computed far less accurately than
    // that (a light mode that Q does not see gives the nearly defective pair d +- i w, -d +- i w, computed to about
    // sqrt(eps ||H||)), so a wider band refused problems whose stabilising solution is well defined. Whether one was found is
    // decided on the computed solution below. Measured on the scaled H, so weights in large or small units do not widen it.
    let axis_tol = AXIS_BAND * (2 * n) as f64 * f64::EPSILON * h.norm();
    // Where the QR iteration gives up, the sign iteration and the checks on its answer still decide.
    if let Ok(eigs) = eigenvalues(&h) {
        if let Some(e) = eigs.iter().find(|e| e.re.abs() <= axis_tol) {
            return Err(RiccatiError::ImaginaryAxisEigenvalue(*e));
        }
    }

    let direct = sign_solution(&sa, &sg, &sq, h);
    let (xs, iterations) = match direct {
        Ok(found) => found,
        // Near the axis (|Re lambda| far below sqrt(eps) ||H||) the sign function's stable subspace is only as accurate as H's
        // nearly defective eigenvalues, and Newton steps from it may converge to a solution that is not the stabilising one.
        Err(first) => match shifted_start(&sa, &sg, &sq) {
            Some(found) => found,
            None => return Err(first),
        },
    };
    let x = scaling.unscale(&xs);
    let residual = relative_residual(a, &g, &q, &x);
    if residual.is_nan() || residual > MAX_RESIDUAL {
        return Err(RiccatiError::Residual(residual));
    }
    let closed_loop_abscissa = stability_certificate(&(&sa - &sg * &xs))?;
    Ok(CareSolution {
        x,
        residual,
        closed_loop_abscissa,
        iterations,
    })
}

/// The stabilising solution of the scaled equation from the sign function of its Hamiltonian `h`, refined by Newton steps and
/// checked (residual, stability certificate); the sign iteration's step count.
fn sign_solution(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    h: DMatrix<f64>,
) -> Result<(DMatrix<f64>, usize), RiccatiError> {
    let (s, iterations) = matrix_sign(h)?;
    let x = refine(a, g, q, graph_of_stable_subspace(&s)?);
    let residual = relative_residual(a, g, q, &x);
    if residual.is_nan() || residual > MAX_RESIDUAL {
        return Err(RiccatiError::Residual(residual));
    }
    stability_certificate(&(a - g * &x))?;
    Ok((x, iterations))
}

/// Shifts tried for the fallback start, as fractions of ||H||_F / sqrt(2n) (the size of a typical eigenvalue of H).
const SHIFTS: [f64; 3] = [1e-2, 1e-1, 1.0];

/// Newton (Kleinman) steps of the fallback: each at least halves the distance to the stabilising solution even where its
/// Lyapunov operator is nearly singular (the convergence is then linear), so 200 steps go from a shift of 1 to below 1e-60.
const MAX_KLEINMAN_STEPS: usize = 200;

/// The fallback: the stabilising solution of the shifted equation (A + sigma I in place of A, whose Hamiltonian has its
/// eigenvalues sigma away from where A's light modes put them) makes A - G X stable with abscissa below -sigma, so it is a
/// stabilising start, and from a stabilising start Newton's method (Kleinman 1968) stays stabilising and converges to the
/// stabilising solution of the original equation, however close to the axis its closed-loop eigenvalues are. The answer is
/// checked like the direct one by the caller.
fn shifted_start(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, usize)> {
    let n = a.nrows();
    let typical = hamiltonian(a, g, q).norm() / ((2 * n) as f64).sqrt();
    SHIFTS.iter().find_map(|&fraction| {
        let shifted = a + DMatrix::<f64>::identity(n, n) * (fraction * typical);
        let (x0, iterations) = sign_solution(&shifted, g, q, hamiltonian(&shifted, g, q)).ok()?;
        stability_certificate(&(a - g * &x0)).ok()?;
        kleinman(a, g, q, x0).map(|x| (x, iterations))
    })
}

/// Newton steps X <- X + D, (A - GX)'D + D(A - GX) = -Res(X), from a stabilising X until the step stops shrinking (rounding
/// level) or is below eps ||X||; None when a Lyapunov solve fails or the steps do not settle.
fn kleinman(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    mut x: DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let mut last_step = f64::INFINITY;
    for _ in 0..MAX_KLEINMAN_STEPS {
        let next = newton_step(a, g, q, &x)?;
        let step = (&next - &x).norm();
        if !step.is_finite() {
            return None;
        }
        x = next;
        if step <= f64::EPSILON * x.norm() || (step >= last_step && step <= 1e-8 * x.norm()) {
            return Some(x);
        }
        last_step = step;
    }
    None
}

/// Width of the band around the imaginary axis, in units of (2n) eps ||H||, where an eigenvalue of H counts as on it.
const AXIS_BAND: f64 = 100.0;

/// The closed loop must stay stable under every perturbation up to this many (n eps ||F||): rounding in forming F = A - G X
/// and in X itself is of that order, so a loop closer to instability is stable only by accident of rounding.
const STABILITY_BAND: f64 = 100.0;

/// The spectral abscissa of the closed loop F, checked to be stable with a margin above rounding: P solving the Lyapunov
/// equation F'P + PF = -I must be positive definite, and 1/(2 ||P||_2), a lower bound on the distance from F to the nearest
/// matrix with an eigenvalue on the axis (if (F + E) v = i w v then |v|^2 = 2 Re v*PEv <= 2 ||P|| ||E|| |v|^2), must exceed
/// STABILITY_BAND n eps ||F||. This is what "stabilising to working precision" means for the answer; eigenvalues alone would
/// accept a loop whose eigenvalue lies within rounding of the axis. Where the QR iteration fails on F, the certificate's
/// bound -1/(2 ||P||_2) (the abscissa is at most minus the distance to instability) is reported instead.
fn stability_certificate(f: &DMatrix<f64>) -> Result<f64, RiccatiError> {
    let n = f.nrows();
    let rhs = -DMatrix::<f64>::identity(n, n);
    let p = if n <= MAX_KRONECKER_ORDER {
        lyapunov_kronecker(f, &rhs)
    } else {
        lyapunov_schur(f, &rhs)
    };
    let abscissa = spectral_abscissa(f).ok();
    let not_stabilising = |margin: f64| {
        RiccatiError::NotStabilising(abscissa.unwrap_or(if margin.is_finite() {
            -margin
        } else {
            f64::NAN
        }))
    };
    let Some(p) = p.map(|p| symmetrise(&p)) else {
        return Err(not_stabilising(f64::NAN));
    };
    if p.iter().any(|v| !v.is_finite()) {
        return Err(not_stabilising(f64::NAN));
    }
    let eig = p.symmetric_eigenvalues();
    let (pmin, pmax) = (eig.min(), eig.max());
    let margin = 0.5 / pmax;
    if pmin.is_nan() || pmin <= 0.0 {
        return Err(not_stabilising(f64::NAN));
    }
    if margin.is_nan() || margin <= STABILITY_BAND * n as f64 * f64::EPSILON * f.norm() {
        return Err(not_stabilising(margin));
    }
    match abscissa {
        Some(a) if a.is_nan() || a >= 0.0 => Err(RiccatiError::NotStabilising(a)),
        Some(a) => Ok(a),
        None => Ok(-margin),
    }
}

fn hamiltonian(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    h
}

/// Scaling by powers of two (exact in floating point, so undoing it adds no rounding): the
/// state change x = D z with D = diag(d), and X = alpha Xs, give the equivalent equation
///   As'Xs + Xs As - Xs Gs Xs + Qs = 0,  As = D^-1 A D,  Gs = alpha D^-1 G D^-1,  Qs = D Q D / alpha,
/// with X = alpha D^-1 Xs D^-1. Its Hamiltonian is similar to the original one (same
/// eigenvalues), but alpha makes ||Gs|| = ||Qs|| and D balances the rows and columns of the
/// Hamiltonian, so its norm, which sets every rounding error of the sign iteration, is as small
/// as the problem allows whatever units the states and weights are in.
struct Scaling {
    d: Vec<f64>,
    alpha: f64,
}

/// Balancing sweeps; each one only accepts changes that shrink ||H||_F, so this is a cap.
const MAX_BALANCE_SWEEPS: usize = 40;

fn power_of_two(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        2f64.powi(v.log2().round().clamp(-500.0, 500.0) as i32)
    } else {
        1.0
    }
}

impl Scaling {
    fn new(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Self {
        let n = a.nrows();
        let mut s = Scaling {
            d: vec![1.0; n],
            alpha: 1.0,
        };
        s.alpha = Self::norm_ratio(g, q);
        // Balance with the weights already matched, so D fixes the states' units rather than
        // the weights' overall size; then match the weights again for the balanced D.
        let (gs, qs) = (g * s.alpha, q / s.alpha);
        for _ in 0..MAX_BALANCE_SWEEPS {
            let mut changed = false;
            for i in 0..n {
                let sq = |v: f64| v * v;
                // Multiplying d_i by f scales column i of As and of Qs, and row i of Qs, by f, and
                // row i of As and row and column i of Gs by 1/f (the diagonal entries twice). Both
                // A blocks of H move alike, so each term below counts A once.
                let (mut grow, mut shrink) = (0.0, 0.0);
                for j in (0..n).filter(|&j| j != i) {
                    let (di, dj) = (s.d[i], s.d[j]);
                    grow += sq(a[(j, i)] * di / dj) + 2.0 * sq(qs[(i, j)] * di * dj);
                    shrink += sq(a[(i, j)] * dj / di) + 2.0 * sq(gs[(i, j)] / (di * dj));
                }
                let qd = sq(qs[(i, i)] * s.d[i] * s.d[i]);
                let gd = sq(gs[(i, i)] / (s.d[i] * s.d[i]));
                let cost = |f: f64| {
                    let f2 = f * f;
                    grow * f2 + qd * f2 * f2 + (shrink + gd / f2) / f2
                };
                let before = cost(1.0);
                if before == 0.0 || !before.is_finite() {
                    continue;
                }
                let (up, down) = (grow + 2.0 * qd, shrink + 2.0 * gd);
                if up == 0.0 || down == 0.0 {
                    continue;
                }
                let f = power_of_two((down / up).powf(0.25));
                if f != 1.0 && cost(f) < 0.95 * before {
                    s.d[i] *= f;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let (_, gd, qd) = s.congruence(a, g, q);
        s.alpha = Self::norm_ratio(&gd, &qd);
        s
    }

    /// The power of two nearest sqrt(||Q|| / ||G||), 1 when either is zero.
    fn norm_ratio(g: &DMatrix<f64>, q: &DMatrix<f64>) -> f64 {
        let (gn, qn) = (g.norm(), q.norm());
        if gn > 0.0 && qn > 0.0 {
            power_of_two((qn / gn).sqrt())
        } else {
            1.0
        }
    }

    /// D^-1 A D, D^-1 G D^-1 and D Q D.
    fn congruence(
        &self,
        a: &DMatrix<f64>,
        g: &DMatrix<f64>,
        q: &DMatrix<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let d = &self.d;
        let n = a.nrows();
        (
            DMatrix::from_fn(n, n, |i, j| a[(i, j)] * d[j] / d[i]),
            DMatrix::from_fn(n, n, |i, j| g[(i, j)] / (d[i] * d[j])),
            DMatrix::from_fn(n, n, |i, j| q[(i, j)] * d[i] * d[j]),
        )
    }

    fn apply(
        &self,
        a: &DMatrix<f64>,
        g: &DMatrix<f64>,
        q: &DMatrix<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let (a, g, q) = self.congruence(a, g, q);
        (a, g * self.alpha, q / self.alpha)
    }

    fn unscale(&self, xs: &DMatrix<f64>) -> DMatrix<f64> {
        let d = &self.d;
        DMatrix::from_fn(xs.nrows(), xs.ncols(), |i, j| {
            xs[(i, j)] * self.alpha / (d[i] * d[j])
        })
    }
}

/// X from S = sign(H): (S + I) [I; X] = 0, i.e. [S12; S22 + I] X = -[S11 + I; S21], solved in
/// the least-squares sense.
fn graph_of_stable_subspace(s: &DMatrix<f64>) -> Result<DMatrix<f64>, RiccatiError> {
    let n = s.nrows() / 2;
    let mut m = DMatrix::zeros(2 * n, n);
    m.view_mut((0, 0), (n, n))
        .copy_from(&s.view((0, n), (n, n)));
    m.view_mut((n, 0), (n, n))
        .copy_from(&(s.view((n, n), (n, n)) + DMatrix::identity(n, n)));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(s.view((0, 0), (n, n)) + DMatrix::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-s.view((n, 0), (n, n))));
    let svd = m.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-10 * smax {
        return Err(RiccatiError::NoStabilisingSolution(
            "an unstable mode is not stabilisable (or not detectable, for the filter form)".into(),
        ));
    }
    let x = svd
        .solve(&rhs, 0.0)
        .map_err(|m| RiccatiError::NoStabilisingSolution(m.to_string()))?;
    Ok(symmetrise(&x))
}

fn riccati_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let ax = a.transpose() * x;
    let res = &ax + ax.transpose() - x * g * x + q;
    // Norms of the factors, not of the products: a product like A'X can be small by
    // cancellation while its rounding error is still of order eps ||A|| ||X||, so scaling by
    // the products would put a floor far above eps under the residual of an exact solution.
    let xn = x.norm();
    let scale = 2.0 * a.norm() * xn + g.norm() * xn * xn + q.norm();
    (res, scale)
}

fn relative_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let (res, scale) = riccati_residual(a, g, q, x);
    if scale > 0.0 {
        res.norm() / scale
    } else {
        res.norm()
    }
}

/// Up to this order the Newton step's Lyapunov equation is solved as one n^2 x n^2 system;
/// above it, by Bartels-Stewart on a complex Schur form.
const MAX_KRONECKER_ORDER: usize = 20;

/// Newton steps after the sign function. Each step at least squares the error, so from the sign
/// function's answer two or three reach rounding level even on ill-conditioned problems; the cap
/// is for safety.
const MAX_NEWTON_STEPS: usize = 8;

/// Newton (Kleinman) refinement: the sign function's answer is accurate to about
/// eps * cond(H), which on ill-conditioned problems leaves residuals far above rounding level;
/// Newton steps from it converge quadratically. A step is kept only if it lowers the residual,
/// and the steps stop once the decrease stalls (rounding level reached).
fn refine(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    mut x: DMatrix<f64>,
) -> DMatrix<f64> {
    let mut residual = relative_residual(a, g, q, &x);
    for _ in 0..MAX_NEWTON_STEPS {
        if residual.is_nan() || residual == 0.0 {
            break;
        }
        let Some(cand) = newton_step(a, g, q, &x) else {
            break;
        };
        let r = relative_residual(a, g, q, &cand);
        if r.is_nan() || r >= residual {
            break;
        }
        x = cand;
        // Less than a halving means the residual is rounding noise now.
        let stalled = r > 0.5 * residual;
        residual = r;
        if stalled {
            break;
        }
    }
    x
}

/// One Newton step: D solves (A - GX)'D + D(A - GX) = -Res(X) (a Lyapunov equation), and
/// X + D is returned.
fn newton_step(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let f = a - g * x;
    let (res, _) = riccati_residual(a, g, q, x);
    let d = if a.nrows() <= MAX_KRONECKER_ORDER {
        lyapunov_kronecker(&f, &(-res))?
    } else {
        lyapunov_schur(&f, &(-res))?
    };
    Some(symmetrise(&(x + d)))
}

/// F'D + DF = C through the Kronecker form (I kron F' + F' kron I) vec(D) = vec(C).
fn lyapunov_kronecker(f: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = f.nrows();
    let ft = f.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    // Column-major vec: vec(M D N) = (N' kron M) vec(D).
    let op = eye.kronecker(&ft) + ft.kronecker(&eye);
    let rhs = DMatrix::from_column_slice(n * n, 1, c.as_slice());
    let d = op.lu().solve(&rhs)?;
    Some(DMatrix::from_column_slice(n, n, d.as_slice()))
}

/// F'D + DF = C by Bartels-Stewart: with F = U T U^H (complex Schur, T upper triangular) and
/// Y = U^H D U, T^H Y + Y T = U^H C U, whose column j is the lower triangular system
/// (T^H + t_jj I) y_j = c_j - sum_{k<j} t_kj y_k. A complex Schur form avoids the 2 x 2 blocks
/// of the real one; D is real up to rounding.
fn lyapunov_schur(f: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = f.nrows();
    let fc = f.map(|v| Complex::new(v, 0.0));
    let cap = 1000 * n.max(10);
    let (u, t) = nalgebra::linalg::Schur::try_new(fc, f64::EPSILON, cap)?.unpack();
    let ct = u.adjoint() * c.map(|v| Complex::new(v, 0.0)) * &u;
    let th = t.adjoint();
    let mut y = DMatrix::<Complex<f64>>::zeros(n, n);
    for j in 0..n {
        let mut rhs = ct.column(j).into_owned();
        for k in 0..j {
            rhs -= y.column(k) * t[(k, j)];
        }
        let mut lhs = th.clone();
        for i in 0..n {
            lhs[(i, i)] += t[(j, j)];
        }
        let col = lhs.solve_lower_triangular(&rhs)?;
        y.set_column(j, &col);
    }
    let d = &u * y * u.adjoint();
    Some(d.map(|v| v.re))
}

/// Newton iteration for sign(H) with determinant scaling, switched off near convergence so
/// the final steps converge quadratically.
fn matrix_sign(h: DMatrix<f64>) -> Result<(DMatrix<f64>, usize), RiccatiError> {
    let n2 = h.nrows() as f64;
    let mut z = h;
    let mut scaling = true;
    let mut last_delta = f64::INFINITY;
    for k in 1..=MAX_ITER {
        let lu = z.clone().lu();
        let zinv = lu.try_inverse().ok_or_else(|| {
            RiccatiError::NoStabilisingSolution("singular iterate in sign iteration".into())
        })?;
        let c = if scaling {
            let log_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
            (-log_det / n2).exp()
        } else {
            1.0
        };
        let next = (&z * c + zinv / c) * 0.5;
        let delta = (&next - &z).norm() / next.norm();
        z = next;
        if !delta.is_finite() {
            return Err(RiccatiError::NoConvergence(k));
        }
        if delta < 1e-2 {
            scaling = false;
        }
        // Converged, or stalled at rounding level after converging.
        if delta < 1e-13 || (delta < 1e-8 && delta >= last_delta) {
            return Ok((z, k));
        }
        last_delta = delta;
    }
    Err(RiccatiError::NoConvergence(MAX_ITER))
}

/// Control form: A'X + XA - X B R^-1 B' X + Q = 0, with R symmetric positive definite and Q
/// symmetric positive semidefinite.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<CareSolution, RiccatiError> {
    let n = a.nrows();
    if b.nrows() != n {
        return Err(RiccatiError::Dimension(format!(
            "B has {} rows, A has {n}",
            b.nrows()
        )));
    }
    check_square("R", r, b.ncols())?;
    let rinv = spd_inverse(r)?;
    care_with_g(a, &(b * rinv * b.transpose()), q)
}

/// Filter form: A Z + Z A' - Z C' V^-1 C Z + W = 0, with V symmetric positive definite and W
/// symmetric positive semidefinite. The reported closed loop is A - Z C' V^-1 C.
pub fn care_filter(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    v: &DMatrix<f64>,
) -> Result<CareSolution, RiccatiError> {
    if c.ncols() != a.nrows() {
        return Err(RiccatiError::Dimension(format!(
            "C has {} columns, A has {} rows",
            c.ncols(),
            a.nrows()
        )));
    }
    // A - Z C'V^-1 C is the transpose of the dual closed loop, so the abscissa carries over.
    care(&a.transpose(), &c.transpose(), w, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// Deterministic uniform numbers in [-1, 1) (64-bit LCG, Knuth's MMIX constants).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn scalar_equation_matches_quadratic_root() {
        // 2 a x - (b^2 / r) x^2 + q = 0 has the stabilising root x = r (a + sqrt(a^2 + b^2 q / r)) / b^2,
        // the one for which a - b^2 x / r = -sqrt(a^2 + b^2 q / r) < 0.
        let (b, q, r) = (1.5, 2.0, 0.7);
        for a in [-1.0, 0.0, 0.5, 2.0] {
            let sol = care(
                &m(1, 1, &[a]),
                &m(1, 1, &[b]),
                &m(1, 1, &[q]),
                &m(1, 1, &[r]),
            )
            .unwrap();
            let want = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert!((sol.x[(0, 0)] - want).abs() < 1e-12 * want, "a={a}");
            let pole = -(a * a + b * b * q / r).sqrt();
            assert!((sol.closed_loop_abscissa - pole).abs() < 1e-10);
        }
    }

    #[test]
    fn double_integrator_lqr_matches_closed_form() {
        // A = [0 1; 0 0], B = [0; 1], Q = I, R = 1. Writing X = [p1 p2; p2 p3], the equation's
        // entries give 1 - p2^2 = 0, p1 - p2 p3 = 0, 2 p2 - p3^2 + 1 = 0, so the positive
        // definite root is p2 = 1, p1 = p3 = sqrt(3).
        let a = m(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        let sol = care(&a, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).unwrap();
        let s3 = 3f64.sqrt();
        let want = m(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&sol.x - &want).norm() < 1e-12, "{}", sol.x);
        assert!(sol.residual < 1e-14);
    }

    #[test]
    fn random_stabilisable_4x4_has_small_residual_and_stable_closed_loop() {
        let mut seed = 7u64;
        let a = DMatrix::from_fn(4, 4, |_, _| 2.0 * lcg(&mut seed));
        let b = DMatrix::from_fn(4, 2, |_, _| lcg(&mut seed));
        let cq = DMatrix::from_fn(2, 4, |_, _| lcg(&mut seed));
        let q = cq.transpose() * &cq;
        let r = m(2, 2, &[2.0, 0.3, 0.3, 1.0]);
        assert!(
            spectral_abscissa(&a).unwrap() > 0.0,
            "test wants an unstable A"
        );
        let sol = care(&a, &b, &q, &r).unwrap();
        assert!(sol.residual < 1e-14, "residual {}", sol.residual);
        assert!(sol.closed_loop_abscissa < 0.0);
        assert_eq!(sol.x, sol.x.transpose());

        let sol = care_filter(&a, &b.transpose(), &q, &r).unwrap();
        let z = &sol.x;
        let rinv = r.clone().try_inverse().unwrap();
        let g = &b * &rinv * b.transpose();
        let res = &a * z + z * a.transpose() - z * g * z + &q;
        assert!(
            res.norm() < 1e-10 * z.norm(),
            "filter residual {}",
            res.norm()
        );
        let cl = &a - z * &b * &rinv * b.transpose();
        assert!(spectral_abscissa(&cl).unwrap() < 0.0);
    }

    #[test]
    fn bartels_stewart_and_kronecker_lyapunov_solutions_agree() {
        let mut seed = 11u64;
        for n in [1, 3, 7, 12] {
            // A shift to the left keeps F Hurwitz, so the Lyapunov equation is nonsingular.
            let f = DMatrix::from_fn(n, n, |i, j| lcg(&mut seed) - if i == j { 2.0 } else { 0.0 });
            let c = DMatrix::from_fn(n, n, |_, _| lcg(&mut seed));
            let c = &c + c.transpose();
            let k = lyapunov_kronecker(&f, &c).unwrap();
            let s = lyapunov_schur(&f, &c).unwrap();
            assert!((&k - &s).norm() < 1e-12 * k.norm(), "n={n}");
            let res = f.transpose() * &s + &s * &f - &c;
            assert!(res.norm() < 1e-12 * c.norm(), "n={n}");
        }
    }

    #[test]
    fn order_above_the_kronecker_limit_is_refined_to_rounding_level() {
        let mut seed = 5u64;
        let n = MAX_KRONECKER_ORDER + 6;
        let a = DMatrix::from_fn(n, n, |_, _| lcg(&mut seed) * 2.0 / (n as f64).sqrt());
        let b = DMatrix::from_fn(n, n / 2, |_, _| lcg(&mut seed));
        let c = DMatrix::from_fn(n / 2, n, |_, _| lcg(&mut seed));
        let sol = care(
            &a,
            &b,
            &(c.transpose() * c),
            &DMatrix::identity(n / 2, n / 2),
        )
        .unwrap();
        assert!(sol.residual < 1e-15, "residual {}", sol.residual);
        assert!(sol.closed_loop_abscissa < 0.0);
    }

    #[test]
    fn undetectable_mode_on_the_imaginary_axis_is_an_error() {
        // An undamped oscillator that Q does not see: its modes +-i stay on the axis in H.
        let a = m(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        let err = care(&a, &b, &DMatrix::zeros(2, 2), &m(1, 1, &[1.0])).unwrap_err();
        assert!(
            matches!(err, RiccatiError::ImaginaryAxisEigenvalue(_)),
            "{err}"
        );
        // A bare integrator with Q = 0.
        let err = care(
            &m(1, 1, &[0.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[1.0]),
        )
        .unwrap_err();
        assert!(
            matches!(err, RiccatiError::ImaginaryAxisEigenvalue(_)),
            "{err}"
        );
    }

    #[test]
    fn unstabilisable_unstable_mode_is_an_error() {
        let a = m(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        let err = care(&a, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).unwrap_err();
        assert!(
            matches!(err, RiccatiError::NoStabilisingSolution(_)),
            "{err}"
        );
    }

    #[test]
    fn indefinite_weight_is_an_error() {
        let err = care(
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[-1.0]),
        )
        .unwrap_err();
        assert_eq!(err, RiccatiError::WeightNotPositiveDefinite);
    }
}
