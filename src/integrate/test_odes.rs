//! Test equations with closed-form solutions, shared by the integrators' tests.

use super::{Span, Trajectory};

pub fn span(t_end: f64, output_dt: f64) -> Span {
    Span {
        t0: 0.0,
        t_end,
        output_dt,
        max_abs: f64::INFINITY,
    }
}

pub fn decay(_t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), String> {
    dx[0] = -x[0];
    Ok(())
}

pub fn oscillator(_t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), String> {
    dx[0] = x[1];
    dx[1] = -x[0];
    Ok(())
}

/// Largest error against x(t) = (cos t, -sin t), the solution from (1, 0).
pub fn oscillator_error(tr: &Trajectory) -> f64 {
    tr.t.iter()
        .zip(&tr.x)
        .map(|(t, x)| (x[0] - t.cos()).abs().max((x[1] + t.sin()).abs()))
        .fold(0.0, f64::max)
}
