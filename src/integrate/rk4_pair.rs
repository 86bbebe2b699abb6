//! [`rk4`] for two runs at once on [`F2`] lanes, for campaigns ([`crate::sim::simulate_pair`]).

#[cfg(doc)]
use super::rk4;
use super::{check_initial, output_times, state_violation, Span};
use feedlin_model::F2;

/// The right-hand side of two runs at once on lanes ([`rk4_pair`]): false where it failed for either.
pub type PairRhsFn<'a> = dyn FnMut(f64, &[F2], &mut [F2]) -> bool + 'a;

/// [`rk4`] for two runs at once: lane k of `x0`'s F2 state is run k's `x0[k]`, `rhs` evaluates both runs' right-hand sides together,
/// and `on_sample(k, t, x)` sees run k's samples. Every step is [`rk4`]'s arithmetic, so each lane's states are that run's bits.
/// At each sample the right-hand side is evaluated before `on_sample` (which may read what it computed there) and its result is the
/// next step's first stage, so a sample costs no evaluation of its own.
///
/// Returns false as soon as either run would have ended before `t_end` (its right-hand side failed, a state broke a rule, a sample was
/// rejected) or the run could not start: the caller then runs each one alone, which reports how it ended.
pub fn rk4_pair(
    rhs: &mut PairRhsFn,
    x0: [&[f64]; 2],
    span: &Span,
    dt: f64,
    on_sample: &mut dyn FnMut(usize, f64, &[f64]) -> bool,
) -> bool {
    let Ok(times) = output_times(span) else {
        return false;
    };
    let n = x0[0].len();
    if !(dt > 0.0 && dt.is_finite())
        || x0[1].len() != n
        || x0.iter().any(|x| check_initial(x).is_err())
    {
        return false;
    }
    let mut x: Vec<F2> = x0[0]
        .iter()
        .zip(x0[1])
        .map(|(&a, &b)| F2::new(a, b))
        .collect();
    let z = || vec![F2::ZERO; n];
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (z(), z(), z(), z(), z());
    let mut lanes = [vec![0.0; n], vec![0.0; n]];
    let max_abs = span.max_abs;
    let mut push = |t: f64, x: &[F2]| {
        (0..2).all(|k| {
            for (o, v) in lanes[k].iter_mut().zip(x) {
                *o = v.lane(k);
            }
            state_violation(&lanes[k], max_abs).is_none() && on_sample(k, t, &lanes[k])
        })
    };
    if !(rhs(span.t0, &x, &mut k1) && push(span.t0, &x)) {
        return false;
    }
    for pair in times.windows(2) {
        let (ta, tb) = (pair[0], pair[1]);
        let substeps = (((tb - ta) / dt) - 1e-9).ceil().max(1.0) as usize;
        let h = (tb - ta) / substeps as f64;
        for j in 0..substeps {
            let t = ta + j as f64 * h;
            // At j = 0, k1 is the sample's evaluation at (ta, x).
            if j > 0 && !rhs(t, &x, &mut k1) {
                return false;
            }
            for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k1) {
                *s = *x + 0.5 * h * *k;
            }
            if !rhs(t + 0.5 * h, &tmp, &mut k2) {
                return false;
            }
            for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k2) {
                *s = *x + 0.5 * h * *k;
            }
            if !rhs(t + 0.5 * h, &tmp, &mut k3) {
                return false;
            }
            for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k3) {
                *s = *x + h * *k;
            }
            if !rhs(t + h, &tmp, &mut k4) {
                return false;
            }
            for ((((x, a), b), c), d) in x.iter_mut().zip(&k1).zip(&k2).zip(&k3).zip(&k4) {
                *x += h / 6.0 * (*a + 2.0 * *b + 2.0 * *c + *d);
            }
            // The step's state breaks a rule in a lane: that run ends here.
            let mut bad = false;
            for v in &x {
                let [a, b] = v.abs().to_array();
                // NaN fails the comparisons too.
                bad |= !(a <= max_abs && b <= max_abs && a.is_finite() && b.is_finite());
            }
            if bad {
                return false;
            }
        }
        if !(rhs(tb, &x, &mut k1) && push(tb, &x)) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;
    use crate::integrate::test_odes::span;

    /// x'' = -w^2 x with each run's own w (its lane of `w`), as a first-order system.
    fn oscillator(w: F2) -> impl FnMut(f64, &[F2], &mut [F2]) -> bool {
        move |_t, x, dx| {
            dx[0] = x[1];
            dx[1] = -(w * w) * x[0];
            true
        }
    }

    #[test]
    fn each_lane_samples_what_rk4_samples_for_that_run_alone() {
        let (w, x0) = ([1.0, 2.5], [[1.0, 0.0], [0.3, -2.0]]);
        let sp = span(3.0, 0.1);
        let mut seen: [Vec<(f64, Vec<f64>)>; 2] = [vec![], vec![]];
        let ok = rk4_pair(
            &mut oscillator(F2::new(w[0], w[1])),
            [&x0[0], &x0[1]],
            &sp,
            0.013,
            &mut |k, t, x| {
                seen[k].push((t, x.to_vec()));
                true
            },
        );
        assert!(ok);
        for k in 0..2 {
            let mut alone = |_t: f64, x: &[f64], dx: &mut [f64]| -> Result<(), String> {
                dx[0] = x[1];
                dx[1] = -(w[k] * w[k]) * x[0];
                Ok(())
            };
            let tr = rk4(&mut alone, &x0[k], &sp, 0.013, None).unwrap();
            assert_eq!(tr.t.len(), seen[k].len());
            for ((t, x), (ts, xs)) in tr.t.iter().zip(&tr.x).zip(&seen[k]) {
                assert_eq!(t.to_bits(), ts.to_bits());
                assert_eq!(
                    x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    xs.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                );
            }
        }
    }

    #[test]
    fn a_failing_lane_or_rejected_sample_ends_the_pair() {
        let sp = span(1.0, 0.1);
        let x0 = [1.0, 1.0];
        // The right-hand side fails at t > 0.5; a sample is rejected at t = 0.3 (lane 1 only).
        let mut failing = |t: f64, x: &[F2], dx: &mut [F2]| {
            dx[0] = -x[0];
            dx[1] = x[0];
            t <= 0.5
        };
        assert!(!rk4_pair(
            &mut failing,
            [&x0, &x0],
            &sp,
            0.01,
            &mut |_, _, _| true
        ));
        let mut fine = |_t: f64, x: &[F2], dx: &mut [F2]| {
            dx[0] = -x[0];
            dx[1] = x[0];
            true
        };
        assert!(!rk4_pair(
            &mut fine,
            [&x0, &x0],
            &sp,
            0.01,
            &mut |k, t, _| !(k == 1 && t > 0.25)
        ));
        assert!(rk4_pair(
            &mut fine,
            [&x0, &x0],
            &sp,
            0.01,
            &mut |_, _, _| true
        ));
        // A lane that overflows the bound.
        let mut blow_up = |_t: f64, x: &[F2], dx: &mut [F2]| {
            dx[0] = x[0] * x[0];
            dx[1] = F2::ZERO;
            true
        };
        let mut bounded = sp.clone();
        bounded.max_abs = 1e6;
        assert!(!rk4_pair(
            &mut blow_up,
            [&[2.0, 0.0], &[0.0, 0.0]],
            &bounded,
            0.01,
            &mut |_, _, _| true
        ));
    }
}
