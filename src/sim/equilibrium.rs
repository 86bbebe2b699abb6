//! Equilibria for an output reference: a state and input (x*, u*) with f(x*) + G(x*) u* = 0 and h(x*) = y_ref, found by damped Newton ([`Newton::solve_damped`]) on the n + m equations from several starts ([`search`]); a search that finds none says what it tried ([`NotFound`]), never that none exists.
//!
//! A feedback-linearising loop can hold its outputs at y_ref only if such a point exists: otherwise
//! the outputs may be held while the zero dynamics run off (the cart-pole's cart when its pole is
//! held off upright). The search starts at the initial state with the input alpha(x0) (the law at
//! v = 0); damping keeps coordinates the equations do not fix (a free cart position) at their
//! start, so among a family of equilibria the one near the start is found.

use crate::eval::call;
use crate::solve::Newton;
use feedlin_model::{Args, Function, LawError, Model, System};

/// A rest point of the plant.
#[derive(Clone, Debug, PartialEq)]
pub struct Equilibrium {
    /// The state x*.
    pub x: Vec<f64>,
    /// The input u* that holds it.
    pub u: Vec<f64>,
}

/// What a search that found no equilibrium tried: "none found", which is not "none exists".
#[derive(Clone, Debug, PartialEq)]
pub struct NotFound {
    /// The number of starts damped Newton ran from.
    pub starts: usize,
    /// The smallest max |f + G u|, |h - y_ref| any start reached.
    pub residual: f64,
}

impl NotFound {
    /// For messages: what was tried, and how close it came.
    pub fn describe(&self) -> String {
        format!(
            "none found from {} starts (smallest residual {:.1e})",
            self.starts, self.residual
        )
    }
}

/// Probe starts tried when neither the start nor the start with its outputs at the reference converges.
pub const PROBE_STARTS: usize = 12;

/// The equilibrium with outputs `y_ref` nearest `x_start`, or `None` when the search found none ([`search`]).
pub fn find(model: &dyn Model, p: &[f64], x_start: &[f64], y_ref: &[f64]) -> Option<Equilibrium> {
    search(model, p, x_start, y_ref).ok()
}

/// The equilibrium with outputs `y_ref` nearest `x_start` in scaled distance (each state's difference over 1 + |its start|; a state
/// that integrates an output is at rest modulo its own drift: its equation is left out), by
/// damped Newton from: the start; the start with every output that is a state put at its reference (so that a search for i_d = 40
/// does not start on the far side of a singular set at i_d = 33); and, only where neither converges, [`PROBE_STARTS`] probe starts
/// around the latter (+-[0.3, 1.5] times the state's size, a fixed seed). Among the roots found the nearest to the start is returned.
pub fn search(
    model: &dyn Model,
    p: &[f64],
    x_start: &[f64],
    y_ref: &[f64],
) -> Result<Equilibrium, NotFound> {
    search_near(model, p, x_start, y_ref, None)
}

/// [`search`], with the root nearest `trim` where the spec declares one (as the generator's report chooses): the trim is tried as
/// a start of its own, before the others.
pub fn search_near(
    model: &dyn Model,
    p: &[f64],
    x_start: &[f64],
    y_ref: &[f64],
    trim: Option<&[f64]>,
) -> Result<Equilibrium, NotFound> {
    let near = trim.unwrap_or(x_start);
    let mut base = x_start.to_vec();
    for (j, i) in super::internal::output_states(model, p)
        .into_iter()
        .enumerate()
    {
        if let Some(i) = i {
            base[i] = y_ref[j];
        }
    }
    let mut starts: Vec<Vec<f64>> = trim.map(|t| t.to_vec()).into_iter().collect();
    starts.push(x_start.to_vec());
    if base != x_start {
        starts.push(base.clone());
    }
    // A state that integrates an output (a motor's angle under a speed output) cannot be at rest while that output is not zero:
    // its equation is left out, so a steady speed is a steady state (the angle kept where it starts).
    let free: Vec<bool> = super::internal::roles(model, p, x_start)
        .iter()
        .map(|r| matches!(r, super::internal::Role::Integrates { .. }))
        .collect();
    let mut tried = 0;
    let mut residual = f64::INFINITY;
    let mut roots: Vec<Equilibrium> = vec![];
    let mut run = |starts: &[Vec<f64>], roots: &mut Vec<Equilibrium>| {
        for x in starts {
            tried += 1;
            match from_start(model, p, x, y_ref, &free) {
                Ok(e) => roots.push(e),
                Err(r) => residual = residual.min(r),
            }
        }
    };
    run(&starts, &mut roots);
    if roots.is_empty() {
        let mut rng = feedlin_model::Rng(0x0E9A_11B1);
        let probes: Vec<Vec<f64>> = (0..PROBE_STARTS)
            .map(|_| {
                base.iter()
                    .map(|&b| b + rng.signed(0.3, 1.5) * b.abs().max(1.0))
                    .collect()
            })
            .collect();
        run(&probes, &mut roots);
    }
    let dist = |e: &Equilibrium| {
        e.x.iter()
            .zip(near)
            .map(|(a, b)| ((a - b) / (1.0 + b.abs())).powi(2))
            .sum::<f64>()
    };
    roots
        .into_iter()
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
        .ok_or(NotFound {
            starts: tried,
            residual,
        })
}

/// Damped Newton from one start with the input alpha(x) (the law at v = 0; 0 where it cannot be evaluated); the root, or the
/// largest residual component where it stopped.
fn from_start(
    model: &dyn Model,
    p: &[f64],
    x_start: &[f64],
    y_ref: &[f64],
    free: &[bool],
) -> Result<Equilibrium, f64> {
    let info = model.info();
    let (n, m) = (info.state_names.len(), info.input_names.len());
    let at_x = Args {
        x: x_start,
        p,
        ..Default::default()
    };
    let u_start =
        call(model, Function::Alpha(System::Plant), &at_x).unwrap_or_else(|_| vec![0.0; m]);
    let mut z: Vec<f64> = x_start.iter().chain(&u_start).copied().collect();
    let mut target = vec![0.0; n + m];
    target[n..].copy_from_slice(y_ref);
    let (Some(ix), Some(ih)) = (info.index(Function::Xdot), info.index(Function::H)) else {
        return Err(f64::INFINITY);
    };
    let residual = |z: &[f64], out: &mut [f64]| -> Result<(), LawError> {
        let a = Args {
            x: &z[..n],
            u: &z[n..],
            p,
            ..Default::default()
        };
        let (xdot, y) = out.split_at_mut(n);
        model.call(ix, &a, xdot)?;
        for (d, &f) in xdot.iter_mut().zip(free) {
            if f {
                *d = 0.0;
            }
        }
        model.call(ih, &a, y)
    };
    if Newton::new(n + m)
        .solve_damped(residual, &target, &mut z)
        .is_ok()
    {
        return Ok(Equilibrium {
            u: z.split_off(n),
            x: z,
        });
    }
    // Where it stopped: the residual's largest component, for "none found ... (smallest residual r)".
    let mut r = vec![0.0; n + m];
    let worst = match residual(&z, &mut r) {
        Ok(()) => r
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max),
        Err(_) => f64::INFINITY,
    };
    Err(if worst.is_nan() { f64::INFINITY } else { worst })
}

/// Whether the plant's law cannot be evaluated at an equilibrium (singular there, or beta not finite), so feedback linearisation cannot hold it (e.g. the ball and beam at rest).
pub fn singular_at(model: &dyn Model, p: &[f64], eq: &Equilibrium) -> bool {
    let v = vec![0.0; model.info().output_names.len()];
    let a = Args {
        x: &eq.x,
        v: &v,
        p,
        ..Default::default()
    };
    let mut u = vec![0.0; eq.u.len()];
    matches!(
        model.call_fn(Function::Law(System::Plant), &a, &mut u),
        Err(LawError::Singular { .. } | LawError::NonFinite)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pvtol_sidestep_has_an_upright_hover_equilibrium() {
        let m = crate::find("pvtol").unwrap();
        let p = m.info().param_defaults;
        let eq = find(m, p, &[0.0; 6], &[1.0, 0.0]).expect("hover at x = 1");
        let a = Args {
            x: &eq.x,
            u: &eq.u,
            p,
            ..Default::default()
        };
        let xdot = call(m, Function::Xdot, &a).unwrap();
        assert!(xdot.iter().all(|v| v.abs() < 1e-9), "{xdot:?}");
        assert!((eq.x[0] - 1.0).abs() < 1e-9 && eq.x[2].abs() < 1e-9);
    }

    #[test]
    fn reactor_equilibrium_is_the_one_nearest_the_start_or_the_declared_trim() {
        // c_B = 1.25: steady states at c_A = 4 and c_A = 5 (q(c_A) = -50 (c_A - 4)(c_A - 5)).
        let m = crate::find("van_de_vusse").unwrap();
        let p = m.info().param_defaults;
        let near =
            |x: &[f64], trim: Option<&[f64]>| search_near(m, p, x, &[1.25], trim).unwrap().x[0];
        assert!((near(&[5.1, 1.2], None) - 5.0).abs() < 1e-8);
        assert!((near(&[3.9, 1.2], None) - 4.0).abs() < 1e-8);
        assert!(
            (near(&[5.1, 1.2], Some(&[4.0, 1.2])) - 4.0).abs() < 1e-8,
            "the trim decides"
        );
    }

    #[test]
    fn cart_pole_has_no_equilibrium_with_the_pole_held_off_upright() {
        let m = crate::find("cart_pole").unwrap();
        let p = m.info().param_defaults;
        let none = search(m, p, &[0.0; 4], &[0.2]).expect_err("no equilibrium");
        // Every start was tried (the start, the start with the angle at 0.2, the probes) and none got the residual to zero.
        assert_eq!(none.starts, 2 + PROBE_STARTS);
        assert!(none.residual > 1e-3, "{none:?}");
        let upright = find(m, p, &[0.3, 0.0, 0.0, 0.0], &[0.0]).expect("upright");
        // The cart's position is free: the search keeps it where it started.
        assert!((upright.x[0] - 0.3).abs() < 1e-9, "{:?}", upright.x);
    }
}
