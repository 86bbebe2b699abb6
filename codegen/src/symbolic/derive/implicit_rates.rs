//! The derivatives of an implicit inverse mass matrix's symbols along the coordinates, dW/dq_k = -W (dM/dq_k) W and
//! d det M / dq_k = det M tr(W dM/dq_k), formed on first use (issue 34).
//!
//! The derivation needs them only where it differentiates an expression that holds W's symbols along a coordinate; formed eagerly for
//! every coordinate and entry, they were n^4 / 2 terms handed to symbolica three times per spec (the extension probe, the split and the
//! derivation each build a context), 30 s of the 32-link pendulum on a cart's generation, none of which its derivation used.

use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, SymId};
use crate::symbolic::cas::{Cas, Sym};
use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

/// The rates of one model's W, per coordinate, as far as they were asked for.
#[derive(Default)]
pub struct Rates {
    inverse: Option<Rc<InverseMass>>,
    /// Per coordinate: the expressions of every W entry's rate (`pairs` order, then det M's), and their atoms once formed.
    along: RefCell<HashMap<SymId, Rc<Along>>>,
}

struct Along {
    exprs: Vec<Expr>,
    atoms: RefCell<HashMap<usize, Option<Sym>>>,
}

impl Rates {
    pub fn new(inverse: Option<Rc<InverseMass>>) -> Rates {
        Rates {
            inverse,
            along: RefCell::default(),
        }
    }

    /// Adds to `r` (d a / d q_k with W's symbols held fixed) what W's dependence on coordinate k contributes: the sum over W's symbols w
    /// (entries in order, then det M) of (d a / d w) (d w / d q_k). Nothing for a symbol that is not a coordinate or a model without W.
    pub fn chain(&self, cas: &Cas, a: &Sym, k: SymId, r: &mut Sym) {
        let Some(inv) = self.inverse.as_deref() else {
            return;
        };
        if !inv.coordinates.contains(&k) {
            return;
        }
        let symbols = inv.symbols.iter().chain(std::iter::once(&inv.det));
        for (i, &w) in symbols.enumerate() {
            let p = cas.derivative(a, w);
            if p.is_zero() {
                continue;
            }
            if let Some(rate) = self.rate(cas, inv, k, i) {
                *r += p * &rate;
            }
        }
    }

    /// The atom of the rate of W's i-th symbol (det M's after the entries) along coordinate k; None where symbolica cannot read it.
    fn rate(&self, cas: &Cas, inv: &InverseMass, k: SymId, i: usize) -> Option<Sym> {
        let along = self
            .along
            .borrow_mut()
            .entry(k)
            .or_insert_with(|| Rc::new(Along::of(cas, inv, k)))
            .clone();
        let mut atoms = along.atoms.borrow_mut();
        atoms
            .entry(i)
            .or_insert_with(|| cas.atom(&along.exprs[i]).ok())
            .clone()
    }
}

impl Along {
    fn of(cas: &Cas, inv: &InverseMass, k: SymId) -> Along {
        let dm: Vec<Vec<Expr>> = inv
            .mass
            .iter()
            .map(|row| {
                row.iter()
                    .map(|e| {
                        cas.atom(e)
                            .ok()
                            .and_then(|a| cas.expr(&cas.derivative(&a, k)).ok())
                            .unwrap_or(Expr::int(0))
                    })
                    .collect()
            })
            .collect();
        let mut exprs = inv.rates(&dm);
        exprs.push(inv.det_rate(&dm));
        Along {
            exprs,
            atoms: RefCell::default(),
        }
    }
}
