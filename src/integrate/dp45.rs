//! Adaptive Dormand-Prince 5(4) with local extrapolation, error control per step and fourth-order dense output on the sample grid.

use super::tableau::*;
use super::{check_initial, eval, new_recorder, output_times, state_violation, Recorder};
use super::{Event, EventKind, IntegrateError, RhsFn, SampleFn, Span, Stats, Trajectory};

/// Error control of [`dp45`].
#[derive(Debug, Clone, PartialEq)]
pub struct Dp45Options {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// First step to try; 0 picks one from the local behaviour of the right-hand side.
    pub h_init: f64,
    /// Smallest step allowed before the run ends as [`EventKind::StepTooSmall`].
    pub h_min: f64,
    /// Largest step allowed.
    pub h_max: f64,
    /// Accepted plus rejected step attempts allowed before [`EventKind::MaxSteps`].
    pub max_steps: usize,
}

impl Default for Dp45Options {
    fn default() -> Self {
        Dp45Options {
            rtol: 1e-6,
            atol: 1e-9,
            h_init: 0.0,
            h_min: 1e-12,
            h_max: f64::INFINITY,
            max_steps: 1_000_000,
        }
    }
}

/// Scaled RMS norm used by the error control and the initial step guess.
fn scaled_norm(v: &[f64], x_a: &[f64], x_b: &[f64], o: &Dp45Options) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let s: f64 = v
        .iter()
        .zip(x_a.iter().zip(x_b))
        .map(|(e, (a, b))| {
            let sc = o.atol + o.rtol * a.abs().max(b.abs());
            (e / sc).powi(2)
        })
        .sum();
    (s / v.len() as f64).sqrt()
}

fn check_dp45_options(o: &Dp45Options) -> Result<(), IntegrateError> {
    let bad = |m: &str| Err(IntegrateError::InvalidConfig(m.to_string()));
    if !(o.rtol >= 0.0 && o.atol >= 0.0 && o.rtol.is_finite() && o.atol.is_finite()) {
        return bad("rtol and atol must be finite and non-negative");
    }
    if o.rtol == 0.0 && o.atol == 0.0 {
        return bad("rtol and atol must not both be zero");
    }
    if !(o.h_min >= 0.0 && o.h_min.is_finite()) {
        return bad("h_min must be finite and non-negative");
    }
    if o.h_max.is_nan() || o.h_max <= o.h_min || o.h_max <= 0.0 {
        return bad("h_max must be positive and above h_min");
    }
    if !(o.h_init >= 0.0 && o.h_init.is_finite()) {
        return bad("h_init must be finite and non-negative");
    }
    if o.max_steps == 0 {
        return bad("max_steps must be positive");
    }
    Ok(())
}

/// Initial step from the size of x, x' and an estimate of x'' (Hairer, Norsett and Wanner, II.4).
fn initial_step(
    rhs: &mut RhsFn,
    t0: f64,
    x0: &[f64],
    f0: &[f64],
    o: &Dp45Options,
    stats: &mut Stats,
) -> Result<f64, Event> {
    let d0 = scaled_norm(x0, x0, x0, o);
    let d1 = scaled_norm(f0, x0, x0, o);
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    let x1: Vec<f64> = x0.iter().zip(f0).map(|(x, f)| x + h0 * f).collect();
    let mut f1 = vec![0.0; x0.len()];
    eval(rhs, t0 + h0, &x1, &mut f1, stats)?;
    let diff: Vec<f64> = f1.iter().zip(f0).map(|(a, b)| a - b).collect();
    let d2 = scaled_norm(&diff, x0, x0, o) / h0;
    let dmax = d1.max(d2);
    let h1 = if dmax.is_finite() && dmax > 1e-15 {
        (0.01 / dmax).powf(0.2)
    } else {
        (h0 * 1e-3).max(1e-6)
    };
    Ok((100.0 * h0).min(h1))
}

/// Adaptive Dormand-Prince 5(4) with local extrapolation, dense output on the sample grid.
///
/// A step is accepted when the scaled RMS error estimate is at most 1, with scale
/// `atol + rtol * max(|x_old|, |x_new|)` per component. Returns `Err` only when the run cannot
/// start; a run that stops early returns `Ok` with [`Trajectory::event`] set.
pub fn dp45(
    rhs: &mut RhsFn,
    x0: &[f64],
    span: &Span,
    opts: &Dp45Options,
    on_sample: Option<&mut SampleFn>,
) -> Result<Trajectory, IntegrateError> {
    check_dp45_options(opts)?;
    let times = output_times(span)?;
    check_initial(x0)?;
    let mut rec = new_recorder(on_sample, times.len());
    if let Some(ev) = rec.push(span.t0, x0, span.max_abs) {
        return Ok(rec.finish(Some(ev)));
    }
    if times.len() == 1 {
        return Ok(rec.finish(None));
    }
    let event = match Stepper::start(rhs, x0, span.t0, opts, &mut rec.traj.stats) {
        Ok(mut st) => st.run(rhs, span, &times, &mut rec).err(),
        Err(ev) => Some(ev),
    };
    Ok(rec.finish(event))
}

/// The state of a Dormand-Prince run between steps, and the buffers of one step.
struct Stepper<'o> {
    opts: &'o Dp45Options,
    t: f64,
    x: Vec<f64>,
    /// The step to try next.
    h: f64,
    /// The seven stage derivatives; k[0] is x' at (t, x) (first same as last: k[6] of the previous step).
    k: Vec<Vec<f64>>,
    xs: Vec<f64>,
    x_new: Vec<f64>,
    err: Vec<f64>,
    sample: Vec<f64>,
    rejected_last: bool,
}

/// x_i + h sum_j coefs_j k_j[i] into `xs`: the state at which a stage is evaluated.
fn stage(xs: &mut [f64], x: &[f64], h: f64, k: &[Vec<f64>], coefs: &[f64]) {
    for i in 0..x.len() {
        let mut acc = 0.0;
        for (kk, c) in k.iter().zip(coefs) {
            acc += c * kk[i];
        }
        xs[i] = x[i] + h * acc;
    }
}

impl<'o> Stepper<'o> {
    /// Evaluates x' at the start and picks the first step.
    fn start(
        rhs: &mut RhsFn,
        x0: &[f64],
        t: f64,
        opts: &'o Dp45Options,
        stats: &mut Stats,
    ) -> Result<Stepper<'o>, Event> {
        let n = x0.len();
        let mut k: Vec<Vec<f64>> = vec![vec![0.0; n]; 7];
        eval(rhs, t, x0, &mut k[0], stats)?;
        if k[0].iter().any(|v| !v.is_finite()) {
            return Err(Event {
                kind: EventKind::Nonfinite,
                t,
            });
        }
        let h = if opts.h_init > 0.0 {
            opts.h_init
        } else {
            initial_step(rhs, t, x0, &k[0].clone(), opts, stats)?
        };
        Ok(Stepper {
            opts,
            t,
            x: x0.to_vec(),
            h: h.clamp(opts.h_min, opts.h_max),
            k,
            xs: vec![0.0; n],
            x_new: vec![0.0; n],
            err: vec![0.0; n],
            sample: vec![0.0; n],
            rejected_last: false,
        })
    }

    /// Steps to `span.t_end`, recording every sample of `times` after the first; the event that ended the run early, if any.
    fn run(
        &mut self,
        rhs: &mut RhsFn,
        span: &Span,
        times: &[f64],
        rec: &mut Recorder<'_, '_>,
    ) -> Result<(), Event> {
        let mut next_sample = 1;
        let mut attempts = 0usize;
        while self.t < span.t_end {
            attempts += 1;
            if attempts > self.opts.max_steps {
                return Err(self.event(EventKind::MaxSteps));
            }
            // Land exactly on t_end, and avoid leaving a sliver that would need a tiny last step.
            let remaining = span.t_end - self.t;
            if self.h >= remaining || remaining - self.h < 1e-3 * self.h {
                self.h = remaining;
            }
            // A step that does not advance t (h_min = 0 and repeated rejections) would loop forever.
            if self.t + self.h <= self.t {
                return Err(self.event(EventKind::StepTooSmall));
            }
            self.stages(rhs, &mut rec.traj.stats)?;
            let Some(factor) = self.judge(&mut rec.traj.stats)? else {
                continue;
            };
            rec.traj.stats.steps += 1;
            let t_new = if self.h == remaining {
                span.t_end
            } else {
                self.t + self.h
            };
            if let Some(kind) = state_violation(&self.x_new, span.max_abs) {
                return Err(Event { kind, t: t_new });
            }
            while next_sample < times.len() && times[next_sample] <= t_new {
                let ts = times[next_sample];
                self.dense(ts, t_new);
                if let Some(ev) = rec.push(ts, &self.sample, span.max_abs) {
                    return Err(ev);
                }
                next_sample += 1;
            }
            self.advance(t_new, factor);
        }
        Ok(())
    }

    fn event(&self, kind: EventKind) -> Event {
        Event { kind, t: self.t }
    }

    /// The six new stages of a trial step of size h, the candidate x_new and the error estimate.
    fn stages(&mut self, rhs: &mut RhsFn, stats: &mut Stats) -> Result<(), Event> {
        let (t, h) = (self.t, self.h);
        stage(&mut self.xs, &self.x, h, &self.k, &[A21]);
        eval(rhs, t + C2 * h, &self.xs, &mut self.k[1], stats)?;
        stage(&mut self.xs, &self.x, h, &self.k, &[A31, A32]);
        eval(rhs, t + C3 * h, &self.xs, &mut self.k[2], stats)?;
        stage(&mut self.xs, &self.x, h, &self.k, &[A41, A42, A43]);
        eval(rhs, t + C4 * h, &self.xs, &mut self.k[3], stats)?;
        stage(&mut self.xs, &self.x, h, &self.k, &[A51, A52, A53, A54]);
        eval(rhs, t + C5 * h, &self.xs, &mut self.k[4], stats)?;
        stage(
            &mut self.xs,
            &self.x,
            h,
            &self.k,
            &[A61, A62, A63, A64, A65],
        );
        eval(rhs, t + h, &self.xs, &mut self.k[5], stats)?;
        let coefs = [A71, 0.0, A73, A74, A75, A76];
        stage(&mut self.x_new, &self.x, h, &self.k, &coefs);
        eval(rhs, t + h, &self.x_new, &mut self.k[6], stats)?;
        let k = &self.k;
        for (i, e) in self.err.iter_mut().enumerate() {
            *e = h
                * (E1 * k[0][i]
                    + E3 * k[2][i]
                    + E4 * k[3][i]
                    + E5 * k[4][i]
                    + E6 * k[5][i]
                    + E7 * k[6][i]);
        }
        Ok(())
    }

    /// Accepts the trial step (`Some(growth factor)`) or rejects it and shrinks h (`None`); an event when h falls below h_min.
    fn judge(&mut self, stats: &mut Stats) -> Result<Option<f64>, Event> {
        let opts = self.opts;
        let e = scaled_norm(&self.err, &self.x, &self.x_new, opts);
        if !e.is_finite() || self.x_new.iter().any(|v| !v.is_finite()) {
            // A trial step that overflowed says nothing about the solution; retry much smaller.
            stats.rejected += 1;
            self.rejected_last = true;
            self.h *= 0.2;
            if self.h < opts.h_min {
                return Err(self.event(EventKind::Nonfinite));
            }
            return Ok(None);
        }
        // Safety factor 0.9 and growth limits 0.2..10 as in Hairer's DOPRI5.
        let factor = if e == 0.0 {
            10.0
        } else {
            (0.9 * e.powf(-0.2)).clamp(0.2, 10.0)
        };
        if e > 1.0 {
            stats.rejected += 1;
            self.rejected_last = true;
            self.h *= factor.min(1.0);
            if self.h < opts.h_min {
                return Err(self.event(EventKind::StepTooSmall));
            }
            return Ok(None);
        }
        Ok(Some(factor))
    }

    /// The dense-output state at `ts` within the accepted step ending at `t_new`, into `sample`:
    /// x(t + s h) = r1 + s (r2 + (1-s)(r3 + s (r4 + (1-s) r5))).
    fn dense(&mut self, ts: f64, t_new: f64) {
        if ts == t_new {
            self.sample.copy_from_slice(&self.x_new);
            return;
        }
        let (x, k, h) = (&self.x, &self.k, self.h);
        let s = (ts - self.t) / h;
        let s1 = 1.0 - s;
        let n = x.len();
        for i in 0..n {
            let ydiff = self.x_new[i] - x[i];
            let bspl = h * k[0][i] - ydiff;
            let r4 = ydiff - h * k[6][i] - bspl;
            let r5 = h
                * (D1 * k[0][i]
                    + D3 * k[2][i]
                    + D4 * k[3][i]
                    + D5 * k[4][i]
                    + D6 * k[5][i]
                    + D7 * k[6][i]);
            self.sample[i] = x[i] + s * (ydiff + s1 * (bspl + s * (r4 + s1 * r5)));
        }
    }

    /// Moves to the end of an accepted step and sizes the next one.
    fn advance(&mut self, t_new: f64, factor: f64) {
        self.x.copy_from_slice(&self.x_new);
        self.k.swap(0, 6);
        self.t = t_new;
        // No growth right after a rejection: the rejected size was just shown to be too big.
        let grow = if self.rejected_last {
            factor.min(1.0)
        } else {
            factor
        };
        self.rejected_last = false;
        self.h = (self.h * grow).clamp(self.opts.h_min, self.opts.h_max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::test_odes::{decay, oscillator, oscillator_error, span};

    #[test]
    fn dp45_global_error_tracks_tolerance() {
        let mut errs = Vec::new();
        for tol in [1e-5, 1e-9] {
            let o = Dp45Options {
                rtol: tol,
                atol: tol,
                ..Default::default()
            };
            let tr = dp45(&mut oscillator, &[1.0, 0.0], &span(10.0, 0.01), &o, None).unwrap();
            assert!(tr.event.is_none());
            assert_eq!(tr.t.len(), 1001);
            let e = oscillator_error(&tr);
            // Global error accumulates over about 1.6 periods; a small multiple of tol is the bound.
            assert!(e < 20.0 * tol, "tol {tol}: error {e}");
            errs.push(e);
        }
        assert!(errs[1] < errs[0] / 100.0, "{errs:?}");
    }

    #[test]
    fn dp45_dense_output_is_accurate_between_steps() {
        // A coarse tolerance gives long steps, so most samples come from the interpolant.
        let o = Dp45Options {
            rtol: 1e-7,
            atol: 1e-9,
            ..Default::default()
        };
        let tr = dp45(&mut decay, &[1.0], &span(5.0, 0.001), &o, None).unwrap();
        assert!(tr.stats.steps * 20 < tr.t.len(), "steps {}", tr.stats.steps);
        for (t, x) in tr.t.iter().zip(&tr.x) {
            assert!((x[0] - (-t).exp()).abs() < 1e-6, "t={t}");
        }
    }
}
