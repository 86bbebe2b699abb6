//! The plant's own time scale, for default outer-loop crossovers: how fast the plant moves by itself at its operating point.
//!
//! A 1 rad/s loop on a reactor whose rates are 100 per hour or a motor whose currents settle in milliseconds is far slower than the
//! plant, so the outer loop fights dynamics it could have cancelled. The default crossover of an output the spec does not name in
//! `[scenario.crossover]` is therefore
//!
//!   w = clamp(rho / [`DECADE`], 1, [`MAX_PER_DT`] / dt) to three significant digits, rho = max |lambda_i(A)|, A = d(f + G u*)/dx at (x*, u*),
//!
//! a decade below the spectral radius of the open-loop linearisation at the default scenario's operating point (the equilibrium
//! that holds its reference where one is found, else its start with u = alpha(x0)), at the default parameters: inside the plant's
//! own bandwidth, so a default step does not ask for more than the plant can give (a levitated ball cannot be pulled down faster
//! than gravity: at its fastest mode, 46 rad/s, the default step drives the coil current through zero, into the singular set). With actuators it is at most a third
//! of the actuators' slowest rate (the smallest nonzero |lambda| of d f_a / d x_a at their trim), so the outer loop stays below the
//! actuator bandwidth the two-stage law's inner loop must beat. A plant whose fastest mode is below 1 rad/s (integrators, slow
//! pendula) keeps 1 rad/s; the cap keeps fixed-step RK4 at the default step well inside its stability region.

use super::{scenario, Case, Config};
use crate::eval::call;
use feedlin_model::{Args, Function, Model, System};
use nalgebra::DMatrix;

/// The default crossover is the plant's fastest rate over this.
pub const DECADE: f64 = 10.0;
/// The crossover is at most this over the integration step (50 rad/s at the default 1 ms).
pub const MAX_PER_DT: f64 = 0.05;
/// The crossover is at most this fraction of the actuators' slowest rate.
pub const ACTUATOR_FRACTION: f64 = 1.0 / 3.0;

/// What the rule found for one model: the plant's rate, the actuators' slowest rate, and the resulting default crossover.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeScale {
    /// Spectral radius of the plant's linearisation at the operating point [rad/s]; None where it could not be formed.
    pub plant_rate: Option<f64>,
    /// Smallest nonzero |eigenvalue| of the actuators' linearisation at their trim [rad/s] (models with actuators).
    pub actuator_rate: Option<f64>,
    /// The default crossover for every output the spec does not name.
    pub crossover: f64,
}

/// The default crossover of the module doc, for a model at its default parameters and default scenario.
pub fn of_model(model: &dyn Model) -> TimeScale {
    let cfg = Config::new(model, Case::PlantOnly);
    let p = &cfg.plant_params;
    let sc = scenario::scenario(model, &cfg).ok();
    let plant_rate = sc.as_ref().and_then(|sc| {
        let (x, u) = match &sc.equilibrium {
            Some(e) => (e.x.clone(), e.u.clone()),
            None => {
                let a = Args {
                    x: &sc.x0,
                    p,
                    ..Default::default()
                };
                (
                    sc.x0.clone(),
                    call(model, Function::Alpha(System::Plant), &a).ok()?,
                )
            }
        };
        let a = jacobian(&x, x.len(), |x| {
            call(
                model,
                Function::Xdot,
                &Args {
                    x,
                    u: &u,
                    p,
                    ..Default::default()
                },
            )
            .ok()
        })?;
        moduli(&a)?.into_iter().reduce(f64::max)
    });
    let actuator_rate = sc
        .as_ref()
        .filter(|_| model.info().has_actuators)
        .and_then(|sc| {
            let xa = sc.xa_eq.clone().unwrap_or_else(|| sc.xa0.clone());
            let a = jacobian(&xa, xa.len(), |xa| {
                call(
                    model,
                    Function::Fa,
                    &Args {
                        xa,
                        p,
                        ..Default::default()
                    },
                )
                .ok()
            })?;
            moduli(&a)?
                .into_iter()
                .filter(|&r| r > 1e-9)
                .reduce(f64::min)
        });
    let mut w = (plant_rate.unwrap_or(1.0) / DECADE).clamp(1.0, MAX_PER_DT / cfg.dt);
    if let Some(a) = actuator_rate {
        w = w.min((ACTUATOR_FRACTION * a).max(1.0));
    }
    TimeScale {
        plant_rate,
        actuator_rate,
        crossover: three_digits(w),
    }
}

/// Rounded to three significant digits: the rate comes from finite differences (25 reads 24.9987), and a design parameter that
/// prints as typed is easier to quote and to repeat with `--wc`.
fn three_digits(w: f64) -> f64 {
    let e = w.abs().log10().floor() as i32 - 2;
    // Dividing by an exact power of ten (rather than multiplying by an inexact 0.01) gives the decimal that prints as 4.66.
    if e < 0 {
        let s = 10f64.powi(-e);
        (w * s).round() / s
    } else {
        let s = 10f64.powi(e);
        (w / s).round() * s
    }
}

/// Central-difference Jacobian (`rows` x len(x)) of `f` at `x`, where `f` can be evaluated around it with `rows` values and every
/// entry is finite.
pub(super) fn jacobian(
    x: &[f64],
    rows: usize,
    f: impl Fn(&[f64]) -> Option<Vec<f64>>,
) -> Option<DMatrix<f64>> {
    let n = x.len();
    let mut j = DMatrix::zeros(rows, n);
    for c in 0..n {
        let h = 1e-6 * (1.0 + x[c].abs());
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[c] += h;
        b[c] -= h;
        let (fa, fb) = (f(&a)?, f(&b)?);
        if fa.len() != rows || fb.len() != rows {
            return None;
        }
        for r in 0..rows {
            j[(r, c)] = (fa[r] - fb[r]) / (2.0 * h);
        }
    }
    j.iter().all(|v| v.is_finite()).then_some(j)
}

/// |lambda| of every eigenvalue of a square matrix (None for an empty one or where the Schur iteration fails).
fn moduli(a: &DMatrix<f64>) -> Option<Vec<f64>> {
    if a.nrows() == 0 {
        return None;
    }
    let schur = nalgebra::linalg::Schur::try_new(a.clone(), 1e-14, 10_000)?;
    Some(
        schur
            .complex_eigenvalues()
            .iter()
            .map(|c| c.norm())
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chain_of_integrators_keeps_one_radian_per_second() {
        // The PVTOL at hover: positions and angle integrate rates, gravity is balanced; every eigenvalue of A is 0.
        let ts = of_model(crate::find("pvtol").unwrap());
        assert!(ts.plant_rate.is_some_and(|r| r < 1.0), "{ts:?}");
        assert_eq!(ts.crossover, 1.0);
    }

    #[test]
    fn an_unstable_levitated_ball_gets_a_crossover_at_its_own_rate() {
        // maglev: the ball's open-loop pole and the coil's R / L set rho (about 46 rad/s); the default is a decade below it.
        let ts = of_model(crate::find("maglev").unwrap());
        let rho = ts
            .plant_rate
            .expect("linearisation at the levitation point");
        assert!(rho > 20.0, "{ts:?}");
        assert_eq!(
            ts.crossover,
            three_digits((rho / DECADE).clamp(1.0, MAX_PER_DT / Config::DEFAULT_DT))
        );
        assert!(ts.crossover > 1.0);
    }
}
