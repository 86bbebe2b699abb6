//! The guarded solve of the laws: LU with partial pivoting of the row-equilibrated decoupling matrix, refusing (never NaN) where it is numerically singular.
//!
//! Hand-written rather than nalgebra's LU because the laws need the pivot ratio of the *equilibrated* matrix as a scale-free singularity
//! measure (the tri-rotor's det beta is about 1e-26 in SI units), on the stack, in `core` only.

use crate::LawError;
use nalgebra::{SMatrix, SVector};

/// Laws refuse to evaluate when beta's LU pivot ratio (smallest over largest pivot magnitude, after row equilibration) is below this.
pub const SINGULARITY_TOLERANCE: f64 = 1e-12;

fn abs(v: f64) -> f64 {
    if v < 0.0 {
        -v
    } else {
        v
    }
}

#[allow(
    clippy::needless_range_loop,
    reason = "row operations read two rows of the same array"
)]
/// LU factorisation with partial pivoting of a row-equilibrated copy of `a`, on the stack; returns the factors, the row permutation, the row scales and the pivot ratio.
fn lu<const N: usize>(a: &SMatrix<f64, N, N>) -> ([[f64; N]; N], [usize; N], [f64; N], f64) {
    let mut m = [[0.0; N]; N];
    let mut scale = [1.0; N];
    for i in 0..N {
        let amax = (0..N).map(|j| abs(a[(i, j)])).fold(0.0, f64::max);
        scale[i] = if amax > 0.0 { 1.0 / amax } else { 1.0 };
        for j in 0..N {
            m[i][j] = a[(i, j)] * scale[i];
        }
    }
    let mut perm = [0usize; N];
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    let (mut pmin, mut pmax) = (f64::INFINITY, 0.0f64);
    for k in 0..N {
        let piv = (k..N)
            .max_by(|&i, &j| abs(m[i][k]).total_cmp(&abs(m[j][k])))
            .unwrap_or(k);
        m.swap(k, piv);
        perm.swap(k, piv);
        let d = m[k][k];
        pmin = pmin.min(abs(d));
        pmax = pmax.max(abs(d));
        if d == 0.0 {
            continue;
        }
        for i in k + 1..N {
            let l = m[i][k] / d;
            m[i][k] = l;
            for j in k + 1..N {
                m[i][j] -= l * m[k][j];
            }
        }
    }
    let ratio = if pmax > 0.0 { pmin / pmax } else { 0.0 };
    (m, perm, scale, ratio)
}

/// Scale-free singularity measure of a square matrix: smallest over largest pivot magnitude of the LU factorisation (with partial pivoting) of its row-equilibrated copy; 0 when singular or not finite.
pub fn margin<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    if !a.iter().all(|v| v.is_finite()) {
        return 0.0;
    }
    as_margin(lu(a).3)
}

/// The pivot ratio as a margin in [0, 1]: a NaN (a row whose largest entry is subnormal, so its reciprocal overflows) is a
/// singular matrix, 0, never a NaN reported with OK.
fn as_margin(ratio: f64) -> f64 {
    if ratio.is_nan() {
        0.0
    } else {
        ratio
    }
}

/// Solves a u = rhs, refusing when a is numerically singular or not finite.
pub fn solve<const N: usize>(
    a: &SMatrix<f64, N, N>,
    rhs: &SVector<f64, N>,
) -> Result<SVector<f64, N>, LawError> {
    if !a.iter().chain(rhs.iter()).all(|v| v.is_finite()) {
        return Err(LawError::NonFinite);
    }
    let (m, perm, scale, ratio) = lu(a);
    let ratio = as_margin(ratio);
    if ratio < SINGULARITY_TOLERANCE {
        return Err(LawError::Singular { margin: ratio });
    }
    let mut y = [0.0; N];
    for i in 0..N {
        let mut s = rhs[perm[i]] * scale[perm[i]];
        for j in 0..i {
            s -= m[i][j] * y[j];
        }
        y[i] = s;
    }
    let mut u = SVector::<f64, N>::zeros();
    for i in (0..N).rev() {
        let mut s = y[i];
        for j in i + 1..N {
            s -= m[i][j] * u[j];
        }
        u[i] = s / m[i][i];
    }
    if u.iter().all(|v| v.is_finite()) {
        Ok(u)
    } else {
        Err(LawError::NonFinite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subnormal_row_is_singular_with_margin_zero_not_nan() {
        // 1 / 1e-310 overflows: the equilibrated row is inf and the pivot ratio NaN without the guard.
        let a = nalgebra::Matrix2::new(1e-310, 2e-310, 1.0, 0.5);
        let m = margin(&a);
        assert!(m == 0.0, "margin {m}");
        let r = solve(&a, &nalgebra::Vector2::new(1.0, 1.0));
        assert!(
            matches!(r, Err(LawError::Singular { margin }) if margin == 0.0),
            "{r:?}"
        );
    }
}
