//! Inner loop of the two-stage method (paper eqs. 23-29): backstepping on one linearised actuator channel xi^(r_a) = v_a, tracking a reference y_d with known derivatives.
//!
//! With e_1 = xi_1 - y_d and, for k >= 2, e_k = xi_k - z_(k-1) - y_d^(k-1) (eqs. 23-26), the
//! virtual laws z_k = -e_(k-1) - c_k e_k + z_(k-1)' (eq. 27) and v_a = z_r + y_d^(r) (eq. 28) give
//! the error system (29), e' = M e with M tridiagonal (-c_k on the diagonal, +1 above, -1 below).
//! Every z_k is linear in e_1..e_k, and z_(k-1)' involves only e_1'..e_(k-1)', which are rows of
//! (29) that hold whatever v_a is. So z_k is kept as a coefficient vector over e, and
//! z_(k-1)' = coef(z_(k-1)) M e exactly, for any relative degree.
//!
//! The reference derivatives y_d', ..., y_d^(r_a) are the caller's business: the simulation gives
//! y_d' exactly and, for r_a = 2, y_d'' from a first-order command filter (see `super`).

use feedlin_model::F2;

/// v_a for one channel: `xi` = (y_a, y_a', ..., y_a^(r-1)), `yd` = (y_d, y_d', ..., y_d^(r)), `c` = (c_1, ..., c_r).
pub fn backstep(xi: &[f64], yd: &[f64], c: &[f64]) -> f64 {
    let mut work = vec![0.0; 3 * xi.len()];
    backstep_in(xi, yd, c, &mut work)
}

/// [`backstep`] with caller-provided scratch of length at least 3 r, so the closed loop's right-hand side does not allocate.
#[inline]
pub fn backstep_in(xi: &[f64], yd: &[f64], c: &[f64], work: &mut [f64]) -> f64 {
    let r = xi.len();
    debug_assert!(yd.len() == r + 1 && c.len() == r && work.len() >= 3 * r);
    if r == 1 {
        // The loop below at r = 1, operation for operation (so the same bits), without its scratch: e_1 = xi_1 - 0 - y_d,
        // z_1 = (0 - c_1) e_1 summed as the loop sums it.
        let e = xi[0] - 0.0 - yd[0];
        let z: f64 = std::iter::once((0.0 - c[0]) * e).sum();
        return z + yd[1];
    }
    let (e, rest) = work.split_at_mut(r);
    // Coefficients of z_(k-1) over e (z_0 = 0), and of z_(k-1)' while z_k is formed.
    let (z_prev, rest) = rest.split_at_mut(r);
    let z = &mut rest[..r];
    e.fill(0.0);
    z_prev.fill(0.0);
    let mut z_val = 0.0;
    for k in 0..r {
        e[k] = xi[k] - z_val - yd[k];
        // z_(k-1)' = sum_j coef_j e_j' with e_j' = -e_(j-1) - c_j e_j + e_(j+1) (eq. 29 rows j < k).
        z.fill(0.0);
        for j in 0..k {
            let a = z_prev[j];
            if j > 0 {
                z[j - 1] -= a;
            }
            z[j] -= a * c[j];
            z[j + 1] += a;
        }
        if k > 0 {
            z[k - 1] -= 1.0;
        }
        z[k] -= c[k];
        // Only e_1..e_k are known at this point, and z_k uses no later ones.
        z_val = (0..=k).map(|j| z[j] * e[j]).sum();
        z_prev.copy_from_slice(z);
    }
    z_val + yd[r]
}

/// [`backstep_in`] for channels of order 1 or 2 on two lanes (lane k of run k, both with the gains `c`): [`backstep_in`]'s loop unrolled
/// for these orders, operation for operation (its sums start at -0.0, as std's `f64` sums do), so each lane is the f64 function's bits.
/// The coefficients of z_k over e depend on the gains only and stay f64.
#[inline]
pub fn backstep_in2(xi: &[F2], yd: &[F2], c: &[f64]) -> F2 {
    let e0 = xi[0] - 0.0 - yd[0];
    let a = 0.0 - c[0];
    let z_val = F2::splat(-0.0) + a * e0;
    if xi.len() == 1 {
        return z_val + yd[1];
    }
    debug_assert!(xi.len() == 2 && yd.len() == 3 && c.len() == 2);
    let e1 = xi[1] - z_val - yd[1];
    // z_1' over (e_1, e_2): the loop's z[0] -= a c_1, z[1] += a, then z[0] -= 1, z[1] -= c_2.
    let z0 = (0.0 - a * c[0]) - 1.0;
    let z1 = (0.0 + a) - c[1];
    let z_val = (F2::splat(-0.0) + z0 * e0) + z1 * e1;
    z_val + yd[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_lane_backstepping_is_the_f64_loop_bit_for_bit() {
        let mut rng = feedlin_model::Rng(5);
        let mut work = vec![0.0; 6];
        for r in 1..=2 {
            for _ in 0..10_000 {
                let c: Vec<f64> = (0..r).map(|_| rng.range(0.5, 200.0)).collect();
                let mut draw = |n: usize| -> Vec<f64> {
                    (0..n)
                        .map(|_| {
                            if rng.range(0.0, 1.0) < 0.05 {
                                0.0
                            } else {
                                rng.range(-50.0, 50.0)
                            }
                        })
                        .collect()
                };
                let (xa, xb, da, db) = (draw(r), draw(r), draw(r + 1), draw(r + 1));
                let lanes = |a: &[f64], b: &[f64]| -> Vec<F2> {
                    a.iter().zip(b).map(|(&a, &b)| F2::new(a, b)).collect()
                };
                let v = backstep_in2(&lanes(&xa, &xb), &lanes(&da, &db), &c);
                let want = [
                    backstep_in(&xa, &da, &c, &mut work),
                    backstep_in(&xb, &db, &c, &mut work),
                ];
                assert_eq!(
                    v.to_array().map(f64::to_bits),
                    want.map(f64::to_bits),
                    "r = {r}"
                );
            }
        }
    }

    #[test]
    fn first_order_channel_is_eq_41() {
        // r = 1: v_a = y_d' - c (y_a - y_d), the paper's eq. 41 in linearised coordinates.
        assert_eq!(backstep(&[2.0], &[1.5, 0.3], &[100.0]), 0.3 - 100.0 * 0.5);
    }

    #[test]
    fn error_dynamics_follow_eq_29_for_r_3() {
        // Simulate the chain xi''' = v_a tracking y_d = sin t and check that e obeys e' = M e:
        // the Lyapunov function e'e/2 must decrease at rate -sum c_k e_k^2 exactly.
        let c = [3.0, 4.0, 5.0];
        let yd = |t: f64| [t.sin(), t.cos(), -t.sin(), -t.cos()];
        let errs = |xi: &[f64; 3], t: f64| {
            let d = yd(t);
            let e1 = xi[0] - d[0];
            let z1 = -c[0] * e1;
            let e2 = xi[1] - z1 - d[1];
            let z1d = -c[0] * (-c[0] * e1 + e2);
            let z2 = -e1 - c[1] * e2 + z1d;
            let e3 = xi[2] - z2 - d[2];
            [e1, e2, e3]
        };
        let mut xi = [0.5, -0.2, 0.1];
        let (dt, mut t) = (1e-5, 0.0);
        let v0: f64 = errs(&xi, 0.0).iter().map(|e| e * e / 2.0).sum();
        let mut predicted = 0.0;
        for _ in 0..200_000 {
            let e = errs(&xi, t);
            predicted -= dt * (0..3).map(|k| c[k] * e[k] * e[k]).sum::<f64>();
            let va = backstep(&xi, &yd(t), &c);
            xi = [xi[0] + dt * xi[1], xi[1] + dt * xi[2], xi[2] + dt * va];
            t += dt;
        }
        let v1: f64 = errs(&xi, t).iter().map(|e| e * e / 2.0).sum();
        assert!(
            ((v1 - v0) - predicted).abs() < 1e-3 * v0,
            "{} vs {predicted}",
            v1 - v0
        );
        assert!(v1 < 1e-3 * v0);
    }
}
