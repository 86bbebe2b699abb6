//! Internal stability: what every state did over a run, not only the outputs the law linearises.
//!
//! A feedback-linearising loop makes its outputs track whatever the zero dynamics do, so output
//! metrics alone can call a run settled while a roll angle or a cart runs away. The verdict:
//! - Bound. Plant state i has the bound [`BOUND_FACTOR`] x s_i with
//!   s_i = |x0_i| + |c_i| + 1 + D w^(r-1): x0 the start, c the equilibrium that holds the
//!   reference ([`Scenario::equilibrium`]; the start where there is none), D the reference's
//!   largest distance from the initial outputs over the run, w the largest outer crossover (at
//!   least 1 rad/s) and r the largest plant relative degree, so the (r-1)-th output derivative a
//!   state may carry may reach ten times the travel times the bandwidth to that power. Actuator
//!   states (cases 2-4), which the inner loop drives as fast as its gain asks, have the absolute
//!   bound [`Config::state_bound`] instead. A sample outside a bound makes the run diverged at
//!   that time (the run goes on, so its figure shows where the state went).
//! - Growth. A state that is not itself an output (outputs are judged by their tracking error)
//!   whose distance from c_i at the last sample exceeds [`GROWTH_RATIO`] times its largest
//!   distance over the third quarter of the run plus [`GROWTH_TOL`] x s_i is still growing at the
//!   end (a linear drift gives 4/3, a converging or oscillating state at most about 1). Judged on
//!   runs that reached their end with at least [`MIN_SAMPLES`] samples; for actuator states s_i is
//!   |xa0_i| + |c_i| + 1 with c their trim at the equilibrium's input.
//!
//! `internal_stable` is false when a run diverged (these bounds or the absolute ones of
//! [`Config::state_bound`] and [`Config::error_bound`]), ended singular (not completed), or a state is still growing.

use super::equilibrium;
use super::{Config, Run, Scenario};
use crate::eval::call;
use feedlin_model::{Args, Function, Model, Rng};

/// A state's bound in multiples of its scale s_i.
pub const BOUND_FACTOR: f64 = 10.0;
/// Growth at the end: final distance over the third quarter's largest.
pub const GROWTH_RATIO: f64 = 1.1;
/// Growth at the end must also exceed this fraction of the state's scale.
pub const GROWTH_TOL: f64 = 0.01;
/// Fewest samples for the growth test.
pub const MIN_SAMPLES: usize = 8;

/// The verdict on the states of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Internal {
    /// Largest |x_i| over the samples (the start for a run without samples), per plant state.
    pub state_max_abs: Vec<f64>,
    /// The same per actuator state (cases 2-4; empty otherwise).
    pub actuator_state_max_abs: Vec<f64>,
    /// The first sample at which a state left its bound: its time and what happened.
    pub escaped: Option<(f64, String)>,
    /// The states still growing at the end, by name.
    pub growing: Vec<String>,
}

/// Per output, the plant state it equals (y_j = x_i at three random states), if any.
pub fn output_states(model: &dyn Model, p: &[f64]) -> Vec<Option<usize>> {
    let info = model.info();
    let (n, ny) = (info.state_names.len(), info.output_names.len());
    let mut rng = Rng(0x5eed);
    let points: Vec<(Vec<f64>, Vec<f64>)> = (0..3)
        .filter_map(|_| {
            let x: Vec<f64> = (0..n).map(|_| rng.signed(0.1, 1.0)).collect();
            let a = Args {
                x: &x,
                p,
                ..Default::default()
            };
            Some((call(model, Function::H, &a).ok()?, x))
        })
        .collect();
    (0..ny)
        .map(|j| {
            (0..n).find(|&i| {
                points.len() == 3
                    && points
                        .iter()
                        .all(|(y, x)| (y[j] - x[i]).abs() <= 1e-12 * (1.0 + x[i].abs()))
            })
        })
        .collect()
}

/// One group of watched states: names, samples, start, centre (equilibrium or start) and whether the growth test applies.
struct Group<'a> {
    names: &'a [&'a str],
    rows: &'a [Vec<f64>],
    x0: &'a [f64],
    centre: &'a [f64],
    growth: Vec<bool>,
    /// The travel term of the scale (D w^(r-1) for plant states, 0 for actuator states).
    travel: f64,
    /// An absolute bound instead of the relative one (actuator states).
    absolute: Option<f64>,
}

impl Group<'_> {
    fn scale(&self, i: usize) -> f64 {
        self.x0[i].abs() + self.centre[i].abs() + 1.0 + self.travel
    }

    fn bound(&self, i: usize) -> f64 {
        self.absolute.unwrap_or(BOUND_FACTOR * self.scale(i))
    }

    /// Largest |x_i| over the samples, or |x0_i| without samples.
    fn max_abs(&self) -> Vec<f64> {
        (0..self.x0.len())
            .map(|i| {
                self.rows
                    .iter()
                    .map(|r| r[i].abs())
                    .fold(self.x0[i].abs(), f64::max)
            })
            .collect()
    }

    /// The first (sample, state) outside its bound.
    fn escape(&self) -> Option<(usize, usize)> {
        self.rows.iter().enumerate().find_map(|(k, r)| {
            (0..r.len())
                .find(|&i| r[i].is_nan() || r[i].abs() > self.bound(i))
                .map(|i| (k, i))
        })
    }

    /// The names of the states still growing at the end (module doc), judged over the samples at times `t`.
    fn growing(&self, t: &[f64]) -> Vec<String> {
        let (Some(&t0), Some(&t1)) = (t.first(), t.last()) else {
            return vec![];
        };
        let quarter = |q: f64| t0 + q * (t1 - t0);
        let third: Vec<usize> = (0..t.len())
            .filter(|&k| t[k] >= quarter(0.5) && t[k] < quarter(0.75))
            .collect();
        if t.len() < MIN_SAMPLES || third.is_empty() || self.rows.len() != t.len() {
            return vec![];
        }
        let last = t.len() - 1;
        (0..self.x0.len())
            .filter(|&i| self.growth[i])
            .filter(|&i| {
                let d = |k: usize| (self.rows[k][i] - self.centre[i]).abs();
                let before = third.iter().map(|&k| d(k)).fold(0.0, f64::max);
                d(last) > GROWTH_RATIO * before + GROWTH_TOL * self.scale(i)
            })
            .map(|i| self.names[i].to_string())
            .collect()
    }
}

/// D w^(r-1) of the module doc: the reference's largest distance from the initial outputs over the run, times the largest crossover (at least 1 rad/s) to the largest relative degree less one.
fn travel(model: &dyn Model, cfg: &Config, run: &Run, y0: &[f64]) -> f64 {
    let from = |d: &[f64]| {
        d.iter()
            .zip(y0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let dist = run
        .y_des
        .iter()
        .map(|d| from(d))
        .fold(from(&run.y_ref), f64::max);
    let wc = cfg.wc.clone().unwrap_or_else(|| super::default_wc(model));
    let w = wc.iter().fold(1.0f64, |m, w| m.max(*w));
    let r = model
        .info()
        .relative_degrees
        .iter()
        .max()
        .copied()
        .unwrap_or(1);
    dist * w.powi(r.saturating_sub(1) as i32)
}

/// Judges the states of a finished run (module doc); `complete` says whether it reached its end time.
pub fn judge(
    model: &dyn Model,
    cfg: &Config,
    run: &Run,
    sc: &Scenario,
    complete: bool,
) -> Internal {
    let info = model.info();
    let p = &cfg.plant_params;
    let y0 = match run.y.first() {
        Some(y) => y.clone(),
        None => call(
            model,
            Function::H,
            &Args {
                x: &sc.x0,
                p,
                ..Default::default()
            },
        )
        .unwrap_or_else(|_| run.y_ref.clone()),
    };
    let outputs = output_states(model, p);
    let centre = sc
        .equilibrium
        .as_ref()
        .map_or(&sc.x0, |e: &equilibrium::Equilibrium| &e.x);
    let plant = Group {
        names: info.state_names,
        rows: &run.x,
        x0: &sc.x0,
        centre,
        growth: (0..sc.x0.len())
            .map(|i| !outputs.contains(&Some(i)))
            .collect(),
        travel: travel(model, cfg, run, &y0),
        absolute: None,
    };
    let acts = run.xa.first().is_some_and(|r| !r.is_empty());
    let act = Group {
        names: info.actuator_state_names,
        rows: if acts { &run.xa } else { &[] },
        x0: &sc.xa0,
        centre: sc.xa_eq.as_deref().unwrap_or(&sc.xa0),
        growth: vec![true; sc.xa0.len()],
        travel: 0.0,
        absolute: Some(cfg.state_bound),
    };
    let escaped = [&plant, &act].into_iter().find_map(|g| {
        let (k, i) = g.escape()?;
        let how = if g.absolute.is_some() {
            "the absolute state bound".to_string()
        } else {
            format!("{BOUND_FACTOR} x (|x0| + |x*| + 1 + reference travel x crossover^(r-1))")
        };
        let msg = format!(
            "state {} = {:.3e} left its bound {:.3e} ({how}) at t = {:.3} s: the internal dynamics are unstable",
            g.names[i],
            g.rows[k][i],
            g.bound(i),
            run.t[k]
        );
        Some((run.t[k], msg))
    });
    let growing = if complete {
        let mut g = plant.growing(&run.t);
        g.extend(act.growing(&run.t));
        g
    } else {
        vec![]
    };
    Internal {
        state_max_abs: plant.max_abs(),
        actuator_state_max_abs: if acts { act.max_abs() } else { vec![] },
        escaped,
        growing,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_that_are_states_are_found_and_others_are_not() {
        let m = crate::find("pvtol").unwrap();
        // out_x = x (state 0), out_z = z (state 2).
        assert_eq!(
            output_states(m, m.info().param_defaults),
            vec![Some(0), Some(2)]
        );
    }

    #[test]
    fn a_linear_drift_is_growing_and_a_decay_is_not() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
        let drift: Vec<Vec<f64>> = t.iter().map(|t| vec![2.0 * t, (-t).exp()]).collect();
        let mut g = Group {
            names: &["cart", "pole"],
            rows: &drift,
            x0: &[0.0, 1.0],
            centre: &[0.0, 0.0],
            growth: vec![true, true],
            travel: 0.2,
            absolute: None,
        };
        assert_eq!(g.growing(&t), vec!["cart".to_string()]);
        // The cart's bound is 10 x (0 + 0 + 1 + travel): 12 is crossed after t = 6 s, 20 never (it ends at 20).
        assert_eq!(g.escape(), Some((61, 0)));
        g.travel = 1.0;
        assert_eq!(g.escape(), None);
    }
}
