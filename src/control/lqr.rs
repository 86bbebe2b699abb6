//! State-feedback gains for the linearised channels: LQR from the Riccati solution, and pole placement for integrator chains and single-input systems.
//!
//! Convention throughout: u = -K x, closed loop A - B K.
//! After feedback linearisation each channel is y^(r) = v (a Brunovsky chain), where placing
//! poles needs no matrix algebra: the gains are the coefficients of the desired characteristic
//! polynomial.

use super::riccati::{care, CareSolution, RiccatiError};
use super::statespace::StateSpace;
use nalgebra::{Complex, DMatrix};
use std::fmt;

/// Why no gain was returned.
#[derive(Debug, Clone, PartialEq)]
pub enum LqrError {
    /// The Riccati equation has no stabilising solution.
    Riccati(RiccatiError),
    /// Complex poles must come in conjugate pairs, and all must be finite.
    PolesNotConjugate,
    /// The number of poles does not match the system order; or the system is not single-input.
    Dimension(String),
    /// (A, b) is not controllable, so its poles cannot all be placed.
    Uncontrollable,
}

impl fmt::Display for LqrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LqrError::Riccati(e) => write!(f, "riccati: {e}"),
            LqrError::PolesNotConjugate => {
                write!(f, "poles must be finite and closed under conjugation")
            }
            LqrError::Dimension(m) => write!(f, "dimension mismatch: {m}"),
            LqrError::Uncontrollable => write!(f, "system is not controllable"),
        }
    }
}

impl std::error::Error for LqrError {}

impl From<RiccatiError> for LqrError {
    fn from(e: RiccatiError) -> Self {
        LqrError::Riccati(e)
    }
}

/// An LQR design.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// Gain, u = -K x.
    pub k: DMatrix<f64>,
    /// The Riccati solution behind it.
    pub riccati: CareSolution,
}

/// Minimises the integral of x'Qx + u'Ru subject to x' = Ax + Bu: K = R^-1 B' X.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, LqrError> {
    let sol = care(a, b, q, r)?;
    // R was accepted as SPD by care, so the Cholesky solve cannot fail here unless R changed.
    let k = r
        .clone()
        .cholesky()
        .map(|ch| ch.solve(&(b.transpose() * &sol.x)))
        .ok_or(LqrError::Riccati(RiccatiError::WeightNotPositiveDefinite))?;
    Ok(Lqr { k, riccati: sol })
}

/// Real coefficients of prod (s - p_i), ascending: [c_0, c_1, ..., c_{r-1}, 1].
pub fn poly_from_roots(roots: &[Complex<f64>]) -> Result<Vec<f64>, LqrError> {
    if roots
        .iter()
        .any(|p| !(p.re.is_finite() && p.im.is_finite()))
    {
        return Err(LqrError::PolesNotConjugate);
    }
    // Every root needs a partner with the conjugate value (real roots are their own partner).
    let mut used = vec![false; roots.len()];
    let tol = |p: &Complex<f64>| 1e-9 * p.norm().max(1.0);
    for i in 0..roots.len() {
        if used[i] || roots[i].im.abs() <= tol(&roots[i]) {
            continue;
        }
        let partner = (0..roots.len())
            .find(|&j| j != i && !used[j] && (roots[j] - roots[i].conj()).norm() <= tol(&roots[i]));
        match partner {
            Some(j) => {
                used[i] = true;
                used[j] = true;
            }
            None => return Err(LqrError::PolesNotConjugate),
        }
    }
    let mut c = vec![Complex::new(1.0, 0.0)];
    for p in roots {
        // Multiply by (s - p).
        let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
        for (k, ck) in c.iter().enumerate() {
            next[k + 1] += ck;
            next[k] -= ck * p;
        }
        c = next;
    }
    Ok(c.iter().map(|z| z.re).collect())
}

/// Gains k for y^(r) = v with v = -(k_0 y + k_1 y' + ... + k_{r-1} y^(r-1)), placing the closed
/// loop poles at `poles` (r = poles.len()).
///
/// The closed loop of a Brunovsky chain is the companion matrix of s^r + k_{r-1} s^(r-1) + ...
/// + k_0, so the gains are that polynomial's coefficients (Ackermann's formula in this basis).
pub fn chain_gains(poles: &[Complex<f64>]) -> Result<Vec<f64>, LqrError> {
    let mut c = poly_from_roots(poles)?;
    c.pop();
    Ok(c)
}

/// [`chain_gains`] with all r poles at -w: k_i = binomial(r, i) w^(r-i), from (s + w)^r.
pub fn chain_gains_repeated(r: usize, w: f64) -> Vec<f64> {
    let mut binom = 1.0;
    (0..r)
        .map(|i| {
            let k = binom * w.powi((r - i) as i32);
            binom = binom * (r - i) as f64 / (i + 1) as f64;
            k
        })
        .collect()
}

/// The chain gains as a 1 x r matrix K, for use with [`StateSpace::integrator_chain`].
pub fn chain_gain_matrix(gains: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(1, gains.len(), gains)
}

/// Ackermann's formula for a single-input system: K = e_n' Ctrb^-1 p(A), placing the
/// eigenvalues of A - b K at `poles`.
pub fn place_siso(sys: &StateSpace, poles: &[Complex<f64>]) -> Result<DMatrix<f64>, LqrError> {
    sys.validate()
        .map_err(|e| LqrError::Dimension(e.to_string()))?;
    let n = sys.nx();
    if sys.nu() != 1 {
        return Err(LqrError::Dimension(format!(
            "{} inputs, expected 1",
            sys.nu()
        )));
    }
    if poles.len() != n {
        return Err(LqrError::Dimension(format!(
            "{} poles for {n} states",
            poles.len()
        )));
    }
    let coef = poly_from_roots(poles)?;
    let mut ctrb = DMatrix::zeros(n, n);
    let mut col = sys.b.clone();
    for j in 0..n {
        ctrb.set_column(j, &col.column(0));
        col = &sys.a * col;
    }
    // p(A) by Horner, highest coefficient first.
    let mut p_a = DMatrix::zeros(n, n);
    for c in coef.iter().rev() {
        p_a = &p_a * &sys.a + DMatrix::identity(n, n) * *c;
    }
    let lu = ctrb.transpose().lu();
    // Rank test relative to the columns' own size, since A's powers can differ by many orders.
    let u = lu.u();
    let dmax = u.diagonal().amax();
    if u.diagonal().iter().any(|d| d.abs() <= 1e-12 * dmax) || dmax == 0.0 {
        return Err(LqrError::Uncontrollable);
    }
    let mut en = DMatrix::zeros(n, 1);
    en[(n - 1, 0)] = 1.0;
    // Solve Ctrb' w = e_n, then K = w' p(A).
    let w = lu.solve(&en).ok_or(LqrError::Uncontrollable)?;
    Ok(w.transpose() * p_a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::statespace::eigenvalues;

    /// Every wanted pole has a distinct computed eigenvalue within tol.
    fn same_set(got: &[Complex<f64>], want: &[Complex<f64>], tol: f64) -> bool {
        let mut used = vec![false; got.len()];
        got.len() == want.len()
            && want.iter().all(|w| {
                match (0..got.len()).find(|&j| !used[j] && (got[j] - w).norm() < tol) {
                    Some(j) => {
                        used[j] = true;
                        true
                    }
                    None => false,
                }
            })
    }

    fn c(re: f64, im: f64) -> Complex<f64> {
        Complex::new(re, im)
    }

    #[test]
    fn chain_gains_put_closed_loop_eigenvalues_at_requested_poles() {
        let poles = [c(-1.0, 2.0), c(-1.0, -2.0), c(-3.0, 0.0), c(-0.5, 0.0)];
        let k = chain_gains(&poles).unwrap();
        let chain = StateSpace::integrator_chain(4);
        let cl = &chain.a - &chain.b * chain_gain_matrix(&k);
        assert!(same_set(&eigenvalues(&cl).unwrap(), &poles, 1e-9));
    }

    #[test]
    fn repeated_pole_gains_are_binomial_and_match_general_formula() {
        // (s + w)^3 = s^3 + 3 w s^2 + 3 w^2 s + w^3.
        let w = 2.5;
        let k = chain_gains_repeated(3, w);
        assert_eq!(k, vec![w * w * w, 3.0 * w * w, 3.0 * w]);
        let general = chain_gains(&[c(-w, 0.0); 3]).unwrap();
        assert!(k.iter().zip(&general).all(|(a, b)| (a - b).abs() < 1e-12));
        // A triple eigenvalue is only computable to about eps^(1/3), hence the loose check.
        let chain = StateSpace::integrator_chain(3);
        let cl = &chain.a - &chain.b * chain_gain_matrix(&k);
        assert!(eigenvalues(&cl)
            .unwrap()
            .iter()
            .all(|e| (e - c(-w, 0.0)).norm() < 1e-4));
    }

    #[test]
    fn non_conjugate_poles_are_rejected() {
        assert_eq!(
            chain_gains(&[c(-1.0, 1.0), c(-2.0, 0.0)]),
            Err(LqrError::PolesNotConjugate)
        );
    }

    #[test]
    fn ackermann_places_poles_of_a_general_siso_system() {
        let sys = StateSpace::from_transfer_function(&[1.0, 1.0], &[1.0, -1.0, 2.0, 3.0]).unwrap();
        // Scramble the coordinates so the canonical form is not what is being tested.
        let t = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 0.0, 1.0, -1.0, 1.0, 0.0, 3.0]);
        let ti = t.clone().try_inverse().unwrap();
        let sys =
            StateSpace::new(&t * &sys.a * &ti, &t * &sys.b, &sys.c * &ti, sys.d.clone()).unwrap();
        let poles = [c(-2.0, 1.0), c(-2.0, -1.0), c(-4.0, 0.0)];
        let k = place_siso(&sys, &poles).unwrap();
        let cl = &sys.a - &sys.b * k;
        assert!(same_set(&eigenvalues(&cl).unwrap(), &poles, 1e-8));
    }

    #[test]
    fn ackermann_rejects_uncontrollable_system() {
        let sys = StateSpace::new(
            DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, -2.0]),
            DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
            DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        assert_eq!(
            place_siso(&sys, &[c(-1.0, 0.0), c(-3.0, 0.0)]),
            Err(LqrError::Uncontrollable)
        );
    }

    #[test]
    fn lqr_of_double_integrator_has_closed_form_gain_and_poles() {
        // With X = [sqrt3 1; 1 sqrt3] (see riccati tests), K = B'X = [1, sqrt3], and the closed
        // loop s^2 + sqrt3 s + 1 has poles -sqrt3/2 +- i/2.
        let chain = StateSpace::integrator_chain(2);
        let d = lqr(
            &chain.a,
            &chain.b,
            &DMatrix::identity(2, 2),
            &DMatrix::identity(1, 1),
        )
        .unwrap();
        let s3 = 3f64.sqrt();
        assert!((d.k[(0, 0)] - 1.0).abs() < 1e-12 && (d.k[(0, 1)] - s3).abs() < 1e-12);
        let cl = &chain.a - &chain.b * &d.k;
        assert!(same_set(
            &eigenvalues(&cl).unwrap(),
            &[c(-s3 / 2.0, 0.5), c(-s3 / 2.0, -0.5)],
            1e-10
        ));
    }
}
