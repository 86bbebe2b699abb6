//! The runtime's two equation solvers: one dense linear solve ([`lu_solve`], nalgebra's partial-pivoting LU) and one Newton iteration ([`Newton`], central-difference Jacobian; [`Newton::solve_damped`] is its Levenberg-Marquardt form for equations that may have no root or a family of them), both without allocation for the sizes models have, so the closed loop can use them.
//!
//! The generated laws do not use these: they carry their own guarded solve (`feedlin_model::solve`), which
//! row-equilibrates and refuses a numerically singular decoupling matrix. Here the callers have
//! already evaluated a law at the same point (u' in Case 3 solves with the beta the law just
//! accepted) or want plain Newton steps (scenario set-up, Case 2's actuator command).

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use std::fmt;

/// Why [`lu_solve`] gave no solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveError {
    /// A zero pivot: the matrix is singular.
    Singular,
    /// The solution has a NaN or infinite entry.
    NonFinite,
}

impl fmt::Display for SolveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SolveError::Singular => write!(f, "matrix is singular"),
            SolveError::NonFinite => write!(f, "solution is not finite"),
        }
    }
}

impl std::error::Error for SolveError {}

/// Solves a x = b for x (into `b`), with `a` row-major and b.len() x b.len().
///
/// nalgebra's LU with partial pivoting, on the stack for up to 12 unknowns (every bundled model's
/// inputs and actuator states) and on the heap beyond; the same operations in the same order
/// either way, so the results do not depend on the size class.
pub fn lu_solve(a: &[f64], b: &mut [f64]) -> Result<(), SolveError> {
    let n = b.len();
    assert_eq!(a.len(), n * n, "lu_solve: matrix is not {n} x {n}");
    // Concrete sizes, so each arm is nalgebra's stack LU of that size.
    macro_rules! by_size {
        ($($k:literal)*) => {
            match n {
                0 => true,
                $($k => {
                    let lu = SMatrix::<f64, $k, $k>::from_row_slice(a).lu();
                    let mut x = SVector::<f64, $k>::from_column_slice(b);
                    let ok = lu.solve_mut(&mut x);
                    b.copy_from_slice(x.as_slice());
                    ok
                })*
                _ => {
                    let lu = DMatrix::from_row_slice(n, n, a).lu();
                    let mut x = DVector::from_column_slice(b);
                    let ok = lu.solve_mut(&mut x);
                    b.copy_from_slice(x.as_slice());
                    ok
                }
            }
        };
    }
    if !by_size!(1 2 3 4 5 6 7 8 9 10 11 12) {
        return Err(SolveError::Singular);
    }
    if b.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SolveError::NonFinite)
    }
}

/// The determinant of the row-major n x n matrix `a`, from the same LU factorisation (0 when a pivot is zero).
pub fn determinant(a: &[f64], n: usize) -> f64 {
    DMatrix::from_row_slice(n, n, a).lu().determinant()
}

/// Why [`Newton::solve`] stopped without a solution.
#[derive(Clone, Debug, PartialEq)]
pub enum NewtonError<E> {
    /// The function could not be evaluated.
    Eval(E),
    /// The Jacobian is singular at an iterate.
    Singular,
    /// No convergence within [`Newton::MAX_ITER`] steps.
    NotConverged,
    /// The solution has a NaN or infinite entry.
    NonFinite,
}

impl<E: fmt::Display> fmt::Display for NewtonError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NewtonError::Eval(e) => write!(f, "{e}"),
            NewtonError::Singular => write!(f, "Jacobian is singular"),
            NewtonError::NotConverged => {
                write!(f, "no convergence in {} steps", Newton::MAX_ITER)
            }
            NewtonError::NonFinite => write!(f, "solution is not finite"),
        }
    }
}

/// Newton's method for f(x) = target (n equations in n unknowns) with a central-difference Jacobian; holds its work space, so repeated solves do not allocate.
#[derive(Clone, Debug, Default)]
pub struct Newton {
    f0: Vec<f64>,
    fp: Vec<f64>,
    fm: Vec<f64>,
    xp: Vec<f64>,
    jac: Vec<f64>,
    step: Vec<f64>,
    /// Levenberg-Marquardt work space: J^T J, J^T J + lambda I, f at the trial point and its residual.
    normal: Vec<f64>,
    damped: Vec<f64>,
    trial: Vec<f64>,
    r_trial: Vec<f64>,
}

impl Newton {
    pub const MAX_ITER: usize = 50;
    /// Converged when every |f(x) - target| is at most this times the largest of 1, |target| and |f(x)|.
    pub const TOL: f64 = 1e-12;

    /// Work space for n unknowns.
    pub fn new(n: usize) -> Newton {
        let z = || vec![0.0; n];
        Newton {
            f0: z(),
            fp: z(),
            fm: z(),
            xp: z(),
            jac: vec![0.0; n * n],
            step: z(),
            normal: vec![0.0; n * n],
            damped: vec![0.0; n * n],
            trial: z(),
            r_trial: z(),
        }
    }

    /// Iterates from `x` (overwritten by the solution); `f` writes f(x) into its second argument.
    pub fn solve<E>(
        &mut self,
        mut f: impl FnMut(&[f64], &mut [f64]) -> Result<(), E>,
        target: &[f64],
        x: &mut [f64],
    ) -> Result<(), NewtonError<E>> {
        let n = x.len();
        assert!(
            self.f0.len() == n && target.len() == n,
            "Newton: work space, target and x sizes differ"
        );
        for _ in 0..Self::MAX_ITER {
            f(x, &mut self.f0).map_err(NewtonError::Eval)?;
            let scale = target
                .iter()
                .chain(&self.f0)
                .fold(1.0f64, |m, v| m.max(v.abs()));
            for ((r, a), b) in self.step.iter_mut().zip(&self.f0).zip(target) {
                *r = a - b;
            }
            if self.step.iter().all(|r| r.abs() <= Self::TOL * scale) {
                return if x.iter().all(|v| v.is_finite()) {
                    Ok(())
                } else {
                    Err(NewtonError::NonFinite)
                };
            }
            self.jacobian(&mut f, x)?;
            lu_solve(&self.jac, &mut self.step).map_err(|_| NewtonError::Singular)?;
            x.iter_mut().zip(&self.step).for_each(|(xi, d)| *xi -= d);
        }
        Err(NewtonError::NotConverged)
    }

    /// Most Levenberg-Marquardt steps (accepted or not) of [`Newton::solve_damped`].
    pub const MAX_DAMPED_ITER: usize = 200;

    /// Damped Newton (Levenberg-Marquardt) for f(x) = target from `x` (overwritten by the last accepted iterate).
    ///
    /// Each step solves (J^T J + lambda I) d = -J^T r with the same central-difference Jacobian as [`Newton::solve`];
    /// a step that lowers |r| is taken and lambda shrinks by 3, otherwise lambda doubles (Nielsen's schedule without the memory).
    /// The damping keeps directions the equations do not see (a free cart position) at their start, so a family of roots gives
    /// the one near `x`, and where there is no root it stops at a least-squares point with [`NewtonError::NotConverged`].
    /// A point where f cannot be evaluated is treated as a rejected step. Converged as [`Newton::solve`] (tolerance [`Newton::TOL`]).
    pub fn solve_damped<E>(
        &mut self,
        mut f: impl FnMut(&[f64], &mut [f64]) -> Result<(), E>,
        target: &[f64],
        x: &mut [f64],
    ) -> Result<(), NewtonError<E>> {
        let n = x.len();
        assert!(
            self.f0.len() == n && target.len() == n,
            "Newton: work space, target and x sizes differ"
        );
        f(x, &mut self.f0).map_err(NewtonError::Eval)?;
        residual(&self.f0, target, &mut self.step);
        let mut lambda = None;
        for _ in 0..Self::MAX_DAMPED_ITER {
            if converged(&self.step, &self.f0, target) {
                return finite(x);
            }
            self.jacobian(&mut f, x)?;
            normal_equations(&self.jac, &self.step, &mut self.normal, &mut self.fp);
            // The first damping is relative to J^T J, so the schedule does not depend on the equations' units.
            let top = (0..n).map(|i| self.normal[i * n + i]).fold(0.0, f64::max);
            let l = lambda.unwrap_or(1e-3 * top.max(f64::MIN_POSITIVE));
            lambda = Some(self.damped_step(&mut f, target, x, l)?);
        }
        Err(NewtonError::NotConverged)
    }

    /// Tries damped steps from `x` with growing lambda until one lowers |f - target|; takes it and returns the next lambda.
    fn damped_step<E>(
        &mut self,
        f: &mut impl FnMut(&[f64], &mut [f64]) -> Result<(), E>,
        target: &[f64],
        x: &mut [f64],
        mut lambda: f64,
    ) -> Result<f64, NewtonError<E>> {
        let n = x.len();
        let cost = norm2(&self.step);
        while lambda.is_finite() && lambda < 1e30 {
            self.damped.copy_from_slice(&self.normal);
            (0..n).for_each(|i| self.damped[i * n + i] += lambda);
            self.fm.copy_from_slice(&self.fp);
            if lu_solve(&self.damped, &mut self.fm).is_ok() {
                for ((t, xi), d) in self.xp.iter_mut().zip(x.iter()).zip(&self.fm) {
                    *t = xi + d;
                }
                if f(&self.xp, &mut self.trial).is_ok() {
                    residual(&self.trial, target, &mut self.r_trial);
                    let c = norm2(&self.r_trial);
                    if c < cost {
                        x.copy_from_slice(&self.xp);
                        self.f0.copy_from_slice(&self.trial);
                        self.step.copy_from_slice(&self.r_trial);
                        return Ok(lambda / 3.0);
                    }
                }
            }
            lambda *= 2.0;
        }
        // No step lowers the residual: a least-squares point that is not a root.
        Err(NewtonError::NotConverged)
    }

    /// The Jacobian of f at x by central differences (step 1e-6 max(|x_j|, 1)), row-major into `jac`.
    fn jacobian<E>(
        &mut self,
        f: &mut impl FnMut(&[f64], &mut [f64]) -> Result<(), E>,
        x: &[f64],
    ) -> Result<(), NewtonError<E>> {
        let n = x.len();
        for j in 0..n {
            let h = 1e-6 * x[j].abs().max(1.0);
            self.xp.copy_from_slice(x);
            self.xp[j] += h;
            f(&self.xp, &mut self.fp).map_err(NewtonError::Eval)?;
            self.xp[j] = x[j] - h;
            f(&self.xp, &mut self.fm).map_err(NewtonError::Eval)?;
            for i in 0..n {
                self.jac[i * n + j] = (self.fp[i] - self.fm[i]) / (2.0 * h);
            }
        }
        Ok(())
    }
}

/// r = f - target.
fn residual(f: &[f64], target: &[f64], r: &mut [f64]) {
    r.iter_mut()
        .zip(f)
        .zip(target)
        .for_each(|((r, a), b)| *r = a - b);
}

fn norm2(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// The convergence test of [`Newton::solve`]: every |r_i| at most TOL times the largest of 1, |target| and |f(x)|.
fn converged(r: &[f64], f: &[f64], target: &[f64]) -> bool {
    let scale = target.iter().chain(f).fold(1.0f64, |m, v| m.max(v.abs()));
    r.iter().all(|r| r.abs() <= Newton::TOL * scale)
}

fn finite<E>(x: &[f64]) -> Result<(), NewtonError<E>> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(NewtonError::NonFinite)
    }
}

/// J^T J into `normal` and -J^T r into `rhs`, for the row-major n x n Jacobian `jac`.
fn normal_equations(jac: &[f64], r: &[f64], normal: &mut [f64], rhs: &mut [f64]) {
    let n = r.len();
    for i in 0..n {
        for j in 0..n {
            normal[i * n + j] = (0..n).map(|k| jac[k * n + i] * jac[k * n + j]).sum();
        }
        rhs[i] = -(0..n).map(|k| jac[k * n + i] * r[k]).sum::<f64>();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use feedlin_model::Rng;

    #[test]
    fn lu_solve_matches_nalgebra_lu_bit_for_bit_in_both_size_classes() {
        let mut rng = Rng(7);
        for n in 1..=14 {
            let a: Vec<f64> = (0..n * n).map(|_| rng.signed(0.1, 3.0)).collect();
            let rhs: Vec<f64> = (0..n).map(|_| rng.signed(0.1, 3.0)).collect();
            let expect = DMatrix::from_row_slice(n, n, &a)
                .lu()
                .solve(&DVector::from_column_slice(&rhs))
                .unwrap();
            let mut b = rhs.clone();
            lu_solve(&a, &mut b).unwrap();
            assert_eq!(&b[..], expect.as_slice(), "n = {n}");
        }
    }

    #[test]
    fn determinant_carries_the_pivoting_sign() {
        // A row swap flips the sign; the product of a triangular matrix's diagonal is its determinant.
        assert_eq!(determinant(&[0.0, 1.0, 1.0, 0.0], 2), -1.0);
        assert_eq!(determinant(&[2.0, 5.0, 0.0, 3.0], 2), 6.0);
        assert_eq!(determinant(&[1.0, 2.0, 2.0, 4.0], 2), 0.0);
    }

    #[test]
    fn singular_matrix_is_an_error() {
        let mut b = [1.0, 1.0];
        assert_eq!(
            lu_solve(&[1.0, 2.0, 2.0, 4.0], &mut b),
            Err(SolveError::Singular)
        );
    }

    #[test]
    fn newton_finds_the_root_of_a_coupled_nonlinear_system() {
        // x0^2 + x1 = 3, x0 - x1^3 = 1 - 8 has the root (1, 2) near (0.5, 1.5).
        let f = |x: &[f64], out: &mut [f64]| -> Result<(), ()> {
            out[0] = x[0] * x[0] + x[1];
            out[1] = x[0] - x[1].powi(3);
            Ok(())
        };
        let mut x = [0.5, 1.5];
        Newton::new(2).solve(f, &[3.0, -7.0], &mut x).unwrap();
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && (x[1] - 2.0).abs() < 1e-12,
            "{x:?}"
        );
    }

    #[test]
    fn newton_reports_a_singular_jacobian_and_evaluation_errors() {
        let flat = |_: &[f64], out: &mut [f64]| -> Result<(), ()> {
            out[0] = 1.0;
            Ok(())
        };
        let r = Newton::new(1).solve(flat, &[2.0], &mut [0.0]);
        assert_eq!(r, Err(NewtonError::Singular));
        let failing = |_: &[f64], _: &mut [f64]| Err("no law here");
        let r = Newton::new(1).solve(failing, &[2.0], &mut [0.0]);
        assert_eq!(r, Err(NewtonError::Eval("no law here")));
    }

    #[test]
    fn damped_newton_keeps_a_free_direction_at_its_start_and_finds_the_root() {
        // x1 does not enter the equations (a family of roots): J is singular, plain Newton refuses, the damped form keeps x1.
        let f = |x: &[f64], out: &mut [f64]| -> Result<(), ()> {
            out[0] = x[0].powi(3) - 8.0;
            out[1] = 0.0;
            Ok(())
        };
        assert_eq!(
            Newton::new(2).solve(f, &[0.0, 0.0], &mut [1.0, 0.7]),
            Err(NewtonError::Singular)
        );
        let mut x = [1.0, 0.7];
        Newton::new(2).solve_damped(f, &[0.0, 0.0], &mut x).unwrap();
        assert!((x[0] - 2.0).abs() < 1e-10 && x[1] == 0.7, "{x:?}");
    }

    #[test]
    fn damped_newton_reports_no_root_where_there_is_none() {
        // x^2 + 1 = 0 has no real root: the iteration stops at the least-squares point x = 0.
        let f = |x: &[f64], out: &mut [f64]| -> Result<(), ()> {
            out[0] = x[0] * x[0] + 1.0;
            Ok(())
        };
        let mut x = [0.8];
        let r = Newton::new(1).solve_damped(f, &[0.0], &mut x);
        assert_eq!(r, Err(NewtonError::NotConverged));
        assert!(x[0].abs() < 0.8, "{x:?}");
    }
}
