//! Equilibria for an output reference: a state and input (x*, u*) with f(x*) + G(x*) u* = 0 and h(x*) = y_ref, found by damped Newton ([`Newton::solve_damped`]) on the n + m equations.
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

/// The equilibrium with outputs `y_ref` nearest `x_start`, or `None` when damped Newton finds no root (there is none near, or none at all).
pub fn find(model: &dyn Model, p: &[f64], x_start: &[f64], y_ref: &[f64]) -> Option<Equilibrium> {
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
    let (ix, ih) = (info.index(Function::Xdot)?, info.index(Function::H)?);
    let residual = |z: &[f64], out: &mut [f64]| -> Result<(), LawError> {
        let a = Args {
            x: &z[..n],
            u: &z[n..],
            p,
            ..Default::default()
        };
        let (xdot, y) = out.split_at_mut(n);
        model.call(ix, &a, xdot)?;
        model.call(ih, &a, y)
    };
    Newton::new(n + m)
        .solve_damped(residual, &target, &mut z)
        .ok()?;
    Some(Equilibrium {
        u: z.split_off(n),
        x: z,
    })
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
    fn cart_pole_has_no_equilibrium_with_the_pole_held_off_upright() {
        let m = crate::find("cart_pole").unwrap();
        let p = m.info().param_defaults;
        assert!(find(m, p, &[0.0; 4], &[0.2]).is_none());
        let upright = find(m, p, &[0.3, 0.0, 0.0, 0.0], &[0.0]).expect("upright");
        // The cart's position is free: the search keeps it where it started.
        assert!((upright.x[0] - 0.3).abs() < 1e-9, "{:?}", upright.x);
    }
}
