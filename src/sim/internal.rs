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
    /// The states that integrate an output (exempt from the bound and the growth test), with what they integrate.
    pub integrating: Vec<(String, String)>,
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

/// What a plant state is to the loop, read from the normal-form coordinates T(x) = (y_j, y_j', ..., y_j^(r_j - 1)) of the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Role {
    /// Derivative `d` (0: the output itself) of output `j`: a normal-form coordinate, which the loop drives.
    Coordinate { output: usize, derivative: usize },
    /// Not a coordinate, but fixed by them: e_i lies in the row space of dT/dx (with no zero dynamics, every state).
    Determined,
    /// A coordinate nothing depends on (f, G and h do not change with it) whose rate is a normal-form coordinate: it integrates a
    /// tracked output (a motor's angle under a speed output), so it drifts exactly as the reference asks, like a clock.
    Integrates { output: usize, derivative: usize },
    /// An internal state: the zero dynamics decide where it goes.
    Internal,
}

impl Role {
    /// What the state is, for messages: "output y_speed", "the first derivative of output x", "an internal state (zero dynamics)".
    pub fn describe(self, outputs: &[&str]) -> String {
        let nth = |d: usize| match d {
            1 => "first".to_string(),
            2 => "second".to_string(),
            3 => "third".to_string(),
            d => format!("{d}th"),
        };
        match self {
            Role::Coordinate {
                output,
                derivative: 0,
            } => format!("output {}", outputs[output]),
            Role::Coordinate { output, derivative } => {
                format!(
                    "the {} derivative of output {}",
                    nth(derivative),
                    outputs[output]
                )
            }
            Role::Determined => "fixed by the outputs and their derivatives".into(),
            Role::Integrates {
                output,
                derivative: 0,
            } => format!("the integral of output {}", outputs[output]),
            Role::Integrates { output, derivative } => format!(
                "the integral of the {} derivative of output {}",
                nth(derivative),
                outputs[output]
            ),
            Role::Internal => "an internal state (zero dynamics)".into(),
        }
    }

    /// Whether the loop (the outputs' tracking) decides this state, rather than the zero dynamics.
    pub fn loop_decides(self) -> bool {
        matches!(self, Role::Coordinate { .. } | Role::Determined)
    }
}

/// The role of every plant state (see [`Role`]): coordinates and integrators by comparing values at three random states (and
/// inputs), determined or internal by the rank of dT/dx (central differences) at `at`.
pub fn roles(model: &dyn Model, p: &[f64], at: &[f64]) -> Vec<Role> {
    let info = model.info();
    let (n, m) = (info.state_names.len(), info.input_names.len());
    let degrees = info.relative_degrees;
    let which: Vec<(usize, usize)> = degrees
        .iter()
        .enumerate()
        .flat_map(|(j, &r)| (0..r).map(move |d| (j, d)))
        .collect();
    let t_at = |x: &[f64]| {
        call(
            model,
            Function::T(feedlin_model::System::Plant),
            &Args {
                x,
                p,
                ..Default::default()
            },
        )
        .ok()
        .filter(|t| t.len() == which.len())
    };
    let xdot_h = |x: &[f64], u: &[f64]| -> Option<Vec<f64>> {
        let a = Args {
            x,
            u,
            p,
            ..Default::default()
        };
        let mut v = call(model, Function::Xdot, &a).ok()?;
        v.extend(call(model, Function::H, &a).ok()?);
        Some(v)
    };
    let mut rng = Rng(0x5eed);
    let points: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = (0..3)
        .filter_map(|_| {
            let x: Vec<f64> = (0..n).map(|_| rng.signed(0.1, 1.0)).collect();
            let u: Vec<f64> = (0..m).map(|_| rng.signed(0.1, 1.0)).collect();
            Some((t_at(&x)?, x, u))
        })
        .collect();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()));
    let complete = points.len() == 3;
    let coordinate = |i: usize| {
        (0..which.len()).find(|&k| complete && points.iter().all(|(t, x, _)| close(t[k], x[i])))
    };
    // x_i integrates coordinate k when nothing depends on x_i and x_i' = T_k(x) whatever u is.
    let integrates = |i: usize| -> Option<usize> {
        if !complete {
            return None;
        }
        let cyclic = points.iter().all(|(_, x, u)| {
            let Some(base) = xdot_h(x, u) else {
                return false;
            };
            [0.37, -1.1].iter().all(|&dx| {
                let mut y = x.clone();
                y[i] += dx;
                xdot_h(&y, u).is_some_and(|v| v.iter().zip(&base).all(|(a, b)| close(*a, *b)))
            })
        });
        if !cyclic {
            return None;
        }
        (0..which.len()).find(|&k| {
            points.iter().all(|(t, x, u)| {
                let u2: Vec<f64> = u.iter().map(|v| 2.0 * v + 0.5).collect();
                match (xdot_h(x, u), xdot_h(x, &u2)) {
                    (Some(a), Some(b)) => close(a[i], t[k]) && close(b[i], t[k]),
                    _ => false,
                }
            })
        })
    };
    let jt = super::timescale::jacobian(at, which.len(), &t_at);
    (0..n)
        .map(|i| {
            if let Some(k) = coordinate(i) {
                let (output, derivative) = which[k];
                return Role::Coordinate { output, derivative };
            }
            if let Some(k) = integrates(i) {
                let (output, derivative) = which[k];
                return Role::Integrates { output, derivative };
            }
            match &jt {
                _ if which.len() == n => Role::Determined,
                Some(j) if in_row_space(j, i) => Role::Determined,
                _ => Role::Internal,
            }
        })
        .collect()
}

/// Whether the unit vector e_i lies in the row space of `j` (to 1e-6 of its largest singular value).
fn in_row_space(j: &nalgebra::DMatrix<f64>, i: usize) -> bool {
    let rank = |a: &nalgebra::DMatrix<f64>| {
        let s = a.clone().svd(false, false).singular_values;
        let top = s.max().max(1e-300);
        s.iter().filter(|&&v| v > 1e-6 * top).count()
    };
    let mut with = j.clone().insert_row(j.nrows(), 0.0);
    with[(j.nrows(), i)] = 1.0;
    rank(&with) == rank(j)
}

/// One group of watched states: names, samples, start, centre (equilibrium or start) and whether the growth test applies.
struct Group<'a> {
    names: &'a [&'a str],
    rows: &'a [Vec<f64>],
    x0: &'a [f64],
    centre: &'a [f64],
    growth: Vec<bool>,
    /// Per state: exempt from the bound (a state that integrates an output drifts as far as the reference asks).
    exempt: Vec<bool>,
    /// Per state, what it is to the loop (plant states; empty for actuator states).
    roles: Vec<Role>,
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
                .find(|&i| {
                    r[i].is_nan()
                        || (!self.exempt.get(i).copied().unwrap_or(false)
                            && r[i].abs() > self.bound(i))
                })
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
    let centre = sc
        .equilibrium
        .as_ref()
        .map_or(&sc.x0, |e: &equilibrium::Equilibrium| &e.x);
    let roles = roles(model, p, centre);
    let plant = Group {
        names: info.state_names,
        rows: &run.x,
        x0: &sc.x0,
        centre,
        // Outputs are judged by their tracking error; a state that integrates one drifts as the reference asks.
        growth: roles
            .iter()
            .map(|r| {
                !matches!(
                    r,
                    Role::Coordinate { derivative: 0, .. } | Role::Integrates { .. }
                )
            })
            .collect(),
        exempt: roles
            .iter()
            .map(|r| matches!(r, Role::Integrates { .. }))
            .collect(),
        roles: roles.clone(),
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
        exempt: vec![],
        roles: vec![],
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
        let blame = match g.roles.get(i) {
            None => "it is an actuator state".to_string(),
            Some(r) if r.loop_decides() => format!(
                "it is {}, so the outer loop did not track (crossover, gains, or a start far from the reference), not the zero dynamics",
                r.describe(info.output_names)
            ),
            Some(r) => format!("it is {}: the internal dynamics are unstable", r.describe(info.output_names)),
        };
        let msg = format!(
            "state {} = {:.3e} left its bound {:.3e} ({how}) at t = {:.3} s; {blame}",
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
    let integrating = roles
        .iter()
        .enumerate()
        .filter(|(_, r)| matches!(r, Role::Integrates { .. }))
        .map(|(i, r)| {
            (
                info.state_names[i].to_string(),
                r.describe(info.output_names),
            )
        })
        .collect();
    Internal {
        state_max_abs: plant.max_abs(),
        actuator_state_max_abs: if acts { act.max_abs() } else { vec![] },
        escaped,
        growing,
        integrating,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pmsm_roles_are_outputs_a_determined_current_and_the_angle_integrating_the_speed() {
        let m = crate::find("pmsm").unwrap();
        let p = m.info().param_defaults;
        let r = roles(m, p, &[0.0, 0.1667, 0.0, 0.0]);
        assert_eq!(
            r,
            vec![
                Role::Coordinate {
                    output: 0,
                    derivative: 0
                },
                Role::Determined,
                Role::Coordinate {
                    output: 1,
                    derivative: 0
                },
                Role::Integrates {
                    output: 1,
                    derivative: 0
                },
            ]
        );
        let outs = m.info().output_names;
        assert_eq!(r[2].describe(outs), "output y_speed");
        assert!(r[2].loop_decides() && r[1].loop_decides() && !r[3].loop_decides());
        // The PVTOL's roll angle and rate are the zero dynamics.
        let pv = crate::find("pvtol").unwrap();
        let r = roles(
            pv,
            pv.info().param_defaults,
            &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r[4], Role::Internal);
        assert_eq!(
            r[1],
            Role::Coordinate {
                output: 0,
                derivative: 1
            }
        );
    }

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
            exempt: vec![],
            roles: vec![],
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
