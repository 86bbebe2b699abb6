//! The extended Kalman filter's generated functions, differentiated symbolically: `meas` y_m = h_m(x), `meas_jacobian` H = dh_m/dx
//! and `xdot_jacobian` A = d(f + G u)/dx.

use crate::error::{Failure, Problem};
use crate::expr::Expr;
use crate::front::model::Model;
use crate::symbolic::derive::{Ctx, Term};

/// The symbolic pieces of the filter's functions.
#[derive(Clone, Debug)]
pub struct Derived {
    /// h_m, one per measurement.
    pub meas: Vec<Term>,
    /// `meas_jacobian[i][k]` = d h_i / d x_k.
    pub meas_jacobian: Vec<Vec<Term>>,
    /// `xdot_jacobian[i][k]` = d (f + G u)_i / d x_k, with u the input symbols.
    pub xdot_jacobian: Vec<Vec<Term>>,
}

/// Differentiates the measurements and x' = f + G u by every plant state (with an implicit M^-1, through W's own derivative, as b and
/// beta are); None for a model without measurements.
pub(crate) fn derive(
    c: &Ctx,
    m: &Model,
    f: &[Term],
    g: &[Vec<Term>],
) -> Result<Option<Derived>, Failure> {
    let Some(est) = &m.estimation else {
        return Ok(None);
    };
    let at = |offset: usize| {
        move |problem: Problem| Failure {
            offset,
            problem,
            notes: vec![],
        }
    };
    let meas = est
        .measurements
        .iter()
        .map(|s| c.term_of(&s.expr).map_err(at(s.offset)))
        .collect::<Result<Vec<_>, _>>()?;
    let jac = |rows: &[Term], offsets: &[usize]| -> Result<Vec<Vec<Term>>, Failure> {
        rows.iter()
            .zip(offsets)
            .map(|(r, &o)| {
                m.states
                    .iter()
                    .map(|&k| c.diff(r, k).map_err(at(o)))
                    .collect()
            })
            .collect()
    };
    let offsets: Vec<usize> = est.measurements.iter().map(|s| s.offset).collect();
    let meas_jacobian = jac(&meas, &offsets)?;
    let u: Vec<Term> = m
        .inputs
        .iter()
        .map(|&k| c.term_of(&Expr::Sym(k)).map_err(at(0)))
        .collect::<Result<_, _>>()?;
    let xdot: Vec<Term> = (0..m.states.len())
        .map(|i| {
            let mut acc = f[i].atom.clone();
            for (j, uj) in u.iter().enumerate() {
                if !g[j][i].atom.is_zero() {
                    acc += &g[j][i].atom * &uj.atom;
                }
            }
            c.term_of(&c.cas.expr(&acc)?)
        })
        .collect::<Result<_, _>>()
        .map_err(at(0))?;
    let row_offsets: Vec<usize> = m.dynamics.iter().map(|d| d.offset).collect();
    let xdot_jacobian = jac(&xdot, &row_offsets)?;
    Ok(Some(Derived {
        meas,
        meas_jacobian,
        xdot_jacobian,
    }))
}
