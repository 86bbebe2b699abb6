//! Classical fourth-order Runge-Kutta with a fixed largest step, landing exactly on every output sample.

use super::{check_initial, eval, new_recorder, output_times, state_violation};
use super::{Event, IntegrateError, RhsFn, SampleFn, Span, Trajectory};

/// Classical fourth-order Runge-Kutta with step at most `dt`, stepping to each output sample.
///
/// Returns `Err` only when the run cannot start; a run that stops early returns `Ok` with
/// [`Trajectory::event`] set and the samples before it.
pub fn rk4(
    rhs: &mut RhsFn,
    x0: &[f64],
    span: &Span,
    dt: f64,
    on_sample: Option<&mut SampleFn>,
) -> Result<Trajectory, IntegrateError> {
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(IntegrateError::InvalidConfig(
            "dt must be positive and finite".into(),
        ));
    }
    let times = output_times(span)?;
    check_initial(x0)?;
    let n = x0.len();
    let mut rec = new_recorder(on_sample, times.len());
    let mut x = x0.to_vec();
    let (mut k1, mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut tmp = vec![0.0; n];

    if let Some(ev) = rec.push(span.t0, &x, span.max_abs) {
        return Ok(rec.finish(Some(ev)));
    }
    for pair in times.windows(2) {
        let (ta, tb) = (pair[0], pair[1]);
        let substeps = (((tb - ta) / dt) - 1e-9).ceil().max(1.0) as usize;
        let h = (tb - ta) / substeps as f64;
        for j in 0..substeps {
            let t = ta + j as f64 * h;
            let stats = &mut rec.traj.stats;
            let step = (|| {
                // Elementwise over zipped slices (no bounds checks, so the loops vectorise), the same expressions.
                eval(rhs, t, &x, &mut k1, stats)?;
                for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k1) {
                    *s = x + 0.5 * h * k;
                }
                eval(rhs, t + 0.5 * h, &tmp, &mut k2, stats)?;
                for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k2) {
                    *s = x + 0.5 * h * k;
                }
                eval(rhs, t + 0.5 * h, &tmp, &mut k3, stats)?;
                for ((s, x), k) in tmp.iter_mut().zip(&x).zip(&k3) {
                    *s = x + h * k;
                }
                eval(rhs, t + h, &tmp, &mut k4, stats)?;
                Ok(())
            })();
            if let Err(ev) = step {
                return Ok(rec.finish(Some(ev)));
            }
            for ((((x, a), b), c), d) in x.iter_mut().zip(&k1).zip(&k2).zip(&k3).zip(&k4) {
                *x += h / 6.0 * (a + 2.0 * b + 2.0 * c + d);
            }
            rec.traj.stats.steps += 1;
            let t_next = if j + 1 == substeps { tb } else { t + h };
            if let Some(kind) = state_violation(&x, span.max_abs) {
                return Ok(rec.finish(Some(Event { kind, t: t_next })));
            }
        }
        if let Some(ev) = rec.push(tb, &x, span.max_abs) {
            return Ok(rec.finish(Some(ev)));
        }
    }
    Ok(rec.finish(None))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::test_odes::{decay, oscillator, oscillator_error, span};

    #[test]
    fn rk4_exponential_decay_matches_closed_form() {
        let tr = rk4(&mut decay, &[1.0], &span(2.0, 0.1), 0.01, None).unwrap();
        assert!(tr.event.is_none());
        assert_eq!(tr.t.len(), 21);
        for (t, x) in tr.t.iter().zip(&tr.x) {
            assert!((x[0] - (-t).exp()).abs() < 1e-9, "t={t}");
        }
    }

    #[test]
    fn rk4_harmonic_oscillator_matches_closed_form() {
        let tr = rk4(&mut oscillator, &[1.0, 0.0], &span(10.0, 0.5), 0.01, None).unwrap();
        assert!(tr.event.is_none());
        assert!(oscillator_error(&tr) < 1e-8);
    }

    #[test]
    fn rk4_error_falls_sixteenfold_when_dt_halves() {
        let e1 = oscillator_error(
            &rk4(&mut oscillator, &[1.0, 0.0], &span(5.0, 0.5), 0.1, None).unwrap(),
        );
        let e2 = oscillator_error(
            &rk4(&mut oscillator, &[1.0, 0.0], &span(5.0, 0.5), 0.05, None).unwrap(),
        );
        let ratio = e1 / e2;
        assert!((14.0..18.0).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn rk4_hits_samples_when_dt_does_not_divide_the_output_interval() {
        let tr = rk4(&mut decay, &[1.0], &span(1.05, 0.1), 0.03, None).unwrap();
        let last = tr.last().unwrap();
        assert_eq!(last.0, 1.05);
        assert!((tr.t[3] - 0.3).abs() < 1e-15);
        assert!((last.1[0] - (-1.05f64).exp()).abs() < 1e-7);
    }
}
