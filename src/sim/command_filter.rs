//! Command filters of the limits-aware two-stage law (command-filtered backstepping, Farrell, Polycarpou, Sharma and Dong, IEEE TAC 54(6), 2009): per actuator channel a second-order filter with magnitude and rate saturation that turns the outer law's desired actuator output into a reference the actuators can follow, with its exact derivatives.
//!
//! Per channel, with y_d = reference(u) the desired actuator output, S_M the magnitude saturation
//! and S_R the rate saturation:
//!   x1' = x2,  x2' = 2 zeta wn (S_R(wn / (2 zeta) (S_M(y_d) - x1)) - x2).
//! x1 is the filtered reference y_c, x2 = y_c' and x2' = y_c'' exactly (no differencing), which is
//! all the inner backstepping loop needs for actuators of relative degree 1 or 2. Without
//! saturation the filter is wn^2 / (s^2 + 2 zeta wn s + wn^2). Since x2 is a first-order lag of
//! S_R(...), it never leaves the rate bounds once inside them. The filter starts at the
//! actuators' own outputs (and rates), so the inner loop starts with zero error and the reference
//! leaves from where the actuators are at the rate they can follow.
//!
//! Bounds per channel come from the spec: the magnitude from `[actuators.limits]` and the rate from
//! `[actuators.rate_limits]` on the actuator state that is the channel's output (same name; the
//! tri-rotor's motor speeds and servo angles). A channel whose output is not a bounded state is
//! filtered without that bound.

use super::closed::Limits;
use feedlin_model::ModelInfo;

/// Natural frequency and damping of the command filters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSettings {
    /// Natural frequency wn [rad/s].
    pub wn: f64,
    /// Damping ratio zeta (1: critically damped, no overshoot of a step).
    pub zeta: f64,
}

impl FilterSettings {
    /// The measured choice for the tri-rotor (README, "Actuator limits"): wn = 40 rad/s, zeta = 1.
    pub const DEFAULT: FilterSettings = FilterSettings {
        wn: 40.0,
        zeta: 1.0,
    };
}

impl Default for FilterSettings {
    fn default() -> FilterSettings {
        FilterSettings::DEFAULT
    }
}

/// Magnitude and rate bounds of one channel, (min, max), infinite where the spec has none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelBounds {
    pub magnitude: (f64, f64),
    pub rate: (f64, f64),
}

/// The rates of one channel's filter and whether a bound was active.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterRates {
    /// x1' (= x2).
    pub dx1: f64,
    /// x2' (= y_c'').
    pub dx2: f64,
    /// Whether S_M or S_R clipped its argument.
    pub limited: bool,
}

/// The filter's right-hand side for state (x1, x2) and desired output `yd`, each bound applied on its own channel (S_M and S_R as clips).
pub fn rates(s: FilterSettings, bounds: &ChannelBounds, x1: f64, x2: f64, yd: f64) -> FilterRates {
    let (mlo, mhi) = bounds.magnitude;
    let (rlo, rhi) = bounds.rate;
    let target = yd.clamp(mlo, mhi);
    let want = rate_wanted(s, x1, target);
    let rate = want.clamp(rlo, rhi);
    FilterRates {
        limited: target != yd || rate != want,
        ..rates_for(s, x2, rate)
    }
}

/// The rate the filter asks for before S_R: wn / (2 zeta) (target - x1).
pub fn rate_wanted(s: FilterSettings, x1: f64, target: f64) -> f64 {
    s.wn / (2.0 * s.zeta) * (target - x1)
}

/// The filter's rates for a rate command `rate` that is already within its bounds.
pub fn rates_for(s: FilterSettings, x2: f64, rate: f64) -> FilterRates {
    FilterRates {
        dx1: x2,
        dx2: 2.0 * s.zeta * s.wn * (rate - x2),
        limited: false,
    }
}

/// Work space of [`BoxLeastSquares::solve`].
#[derive(Clone, Debug, Default)]
pub struct BoxLeastSquares {
    r: Vec<f64>,
    j: Vec<f64>,
    h: Vec<f64>,
    g: Vec<f64>,
}

impl BoxLeastSquares {
    /// Most Gauss-Newton steps.
    pub const ITERATIONS: usize = 8;

    /// Work space for `n` unknowns and `m` residuals.
    pub fn new(n: usize, m: usize) -> BoxLeastSquares {
        BoxLeastSquares {
            r: vec![0.0; m],
            j: vec![0.0; m * n],
            h: vec![0.0; n * n],
            g: vec![0.0; n],
        }
    }

    /// min |r(y)|^2 over lo <= y <= hi, from `y` (inside the box), by projected Gauss-Newton: `f(y, r, J)` fills the residual and
    /// its Jacobian (row-major, m x n); an unknown at a bound that the gradient pushes outwards is held there for the step; at most
    /// [`BoxLeastSquares::ITERATIONS`] steps, fewer once no unknown moves by 1e-10 (relative). A singular normal matrix ends the iteration
    /// where it is.
    pub fn solve<E>(
        &mut self,
        y: &mut [f64],
        bounds: impl Fn(usize) -> (f64, f64),
        mut f: impl FnMut(&[f64], &mut [f64], &mut [f64]) -> Result<(), E>,
    ) -> Result<(), E> {
        for _ in 0..Self::ITERATIONS {
            f(y, &mut self.r, &mut self.j)?;
            self.normal_equations(y, &bounds);
            if crate::solve::lu_solve(&self.h, &mut self.g).is_err() {
                break;
            }
            let mut moved = 0.0f64;
            for (k, (yk, dk)) in y.iter_mut().zip(&self.g).enumerate() {
                let (lo, hi) = bounds(k);
                let v = (*yk + dk).clamp(lo, hi);
                moved = moved.max((v - *yk).abs() / (1.0 + v.abs()));
                *yk = v;
            }
            if moved < 1e-10 {
                break;
            }
        }
        Ok(())
    }

    /// The Gauss-Newton system J^T J d = -J^T r on the free unknowns, an identity row and a zero right-hand side for the held ones.
    fn normal_equations(&mut self, y: &[f64], bounds: &impl Fn(usize) -> (f64, f64)) {
        let (n, m) = (y.len(), self.r.len());
        for (k, yk) in y.iter().enumerate() {
            let g: f64 = (0..m).map(|i| self.j[i * n + k] * self.r[i]).sum();
            let (lo, hi) = bounds(k);
            let held = (*yk <= lo && g > 0.0) || (*yk >= hi && g < 0.0);
            self.g[k] = if held { 0.0 } else { -g };
            for l in 0..n {
                self.h[k * n + l] = if held {
                    f64::from(u8::from(k == l))
                } else {
                    (0..m).map(|i| self.j[i * n + k] * self.j[i * n + l]).sum()
                };
            }
        }
    }
}

/// Per tracked actuator output, its bounds from the spec (see the module doc).
pub fn channel_bounds(info: &ModelInfo, limits: &Limits) -> Vec<ChannelBounds> {
    info.actuator_output_names
        .iter()
        .map(|name| {
            let free = (f64::NEG_INFINITY, f64::INFINITY);
            match info.actuator_state_names.iter().position(|s| s == name) {
                Some(j) => ChannelBounds {
                    magnitude: limits.state[j],
                    rate: limits.rate[j],
                },
                None => ChannelBounds {
                    magnitude: free,
                    rate: free,
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsaturated_filter_is_the_linear_second_order_filter() {
        let s = FilterSettings {
            wn: 10.0,
            zeta: 0.7,
        };
        let free = ChannelBounds {
            magnitude: (f64::NEG_INFINITY, f64::INFINITY),
            rate: (f64::NEG_INFINITY, f64::INFINITY),
        };
        let r = rates(s, &free, 0.2, -0.3, 1.0);
        // x2' = wn^2 (yd - x1) - 2 zeta wn x2.
        let lin = 100.0 * 0.8 - 2.0 * 0.7 * 10.0 * -0.3;
        assert!((r.dx2 - lin).abs() < 1e-12, "{} vs {lin}", r.dx2);
        assert!(!r.limited);
    }
}
