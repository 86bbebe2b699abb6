//! The implicit inverse mass matrix of a mechanics model: symbols W_ab standing for the entries of M(q)^-1, never inverted symbolically.
//!
//! With more coordinates than the explicit adjugate affords, q'' = W (Q - h) is written over the symbols W_ab (W symmetric, one symbol per
//! a <= b). Each consumer gives them their meaning: the derivation differentiates them by dW/dq_k = -W (dM/dq_k) W ([`InverseMass::rates`]),
//! numeric evaluation computes W from M at the point (Cholesky, [`InverseMass::value`] and [`InverseMass::tangent`]), and the DAG lowers
//! them to an LDL^T factorisation of M evaluated in straight-line code. Every consumer is handed the model's `InverseMass` explicitly
//! (a model without one has none, and every symbol is an ordinary one).

use crate::expr::{Expr, SymId};
use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

/// The inverse mass matrix of one model.
#[derive(Clone, Debug, PartialEq)]
pub struct InverseMass {
    /// M(q) over ordinary symbols (coordinates and parameters), n x n.
    pub mass: Vec<Vec<Expr>>,
    /// W_ab for a <= b: `symbols[k]` stands for entry `pairs[k]` (and its mirror).
    pub symbols: Vec<SymId>,
    pub pairs: Vec<(usize, usize)>,
    /// The coordinates (the only states W depends on).
    pub coordinates: Vec<SymId>,
    /// The symbol standing for det M (positive: M is positive definite), lowered as the product of the LDL^T pivots.
    pub det: SymId,
    /// Numeric W at the points it was evaluated at.
    pub cache: EvalCache,
}

impl InverseMass {
    /// The symbol of entry (a, b) of W (either order); None where the entry is structurally zero (a and b in different diagonal blocks
    /// of M: the inverse of a block-diagonal matrix is block-diagonal, so such an entry is 0 exactly, not a symbol to be probed).
    pub fn symbol(&self, a: usize, b: usize) -> Option<SymId> {
        let (a, b) = (a.min(b), a.max(b));
        let k = self.pairs.iter().position(|&p| p == (a, b))?;
        Some(self.symbols[k])
    }

    /// True for the symbol of det M.
    pub(crate) fn is_det(&self, k: SymId) -> bool {
        k == self.det
    }

    /// The entry (a, b) a symbol stands for, if it is one of W's.
    pub fn entry(&self, k: SymId) -> Option<(usize, usize)> {
        self.symbols
            .iter()
            .position(|&s| s == k)
            .map(|i| self.pairs[i])
    }

    /// dW/dq_k = -W (dM/dq_k) W as expressions over W's symbols and the given derivatives of M (`dm[c][d]` = dM_cd/dq_k), entry by entry
    /// in `pairs` order.
    pub fn rates(&self, dm: &[Vec<Expr>]) -> Vec<Expr> {
        self.pairs
            .iter()
            .map(|&(a, b)| {
                let mut terms = vec![];
                for (c, row) in dm.iter().enumerate() {
                    for (d, e) in row.iter().enumerate() {
                        let (Some(wac), Some(wdb)) = (self.symbol(a, c), self.symbol(d, b)) else {
                            continue;
                        };
                        if e.is_zero_literal() {
                            continue;
                        }
                        terms.push(Expr::Mul(vec![
                            Expr::int(-1),
                            Expr::Sym(wac),
                            e.clone(),
                            Expr::Sym(wdb),
                        ]));
                    }
                }
                if terms.is_empty() {
                    Expr::int(0)
                } else {
                    Expr::Add(terms)
                }
            })
            .collect()
    }

    /// d det M / dq_k = det M tr(W dM/dq_k), over the symbols.
    pub(crate) fn det_rate(&self, dm: &[Vec<Expr>]) -> Expr {
        let mut terms = vec![];
        for (c, row) in dm.iter().enumerate() {
            for (d, e) in row.iter().enumerate() {
                if let (false, Some(wdc)) = (e.is_zero_literal(), self.symbol(d, c)) {
                    terms.push(Expr::Mul(vec![
                        Expr::Sym(self.det),
                        Expr::Sym(wdc),
                        e.clone(),
                    ]));
                }
            }
        }
        if terms.is_empty() {
            Expr::int(0)
        } else {
            Expr::Add(terms)
        }
    }

    /// W and its tangent -W M' W at a point (`dvals` the tangents of the symbols, or none); None where M is not positive definite there.
    fn evaluate(
        &self,
        vals: &[f64],
        dvals: Option<&[f64]>,
    ) -> Option<(nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>)> {
        let n = self.mass.len();
        let mut m = nalgebra::DMatrix::zeros(n, n);
        let mut dm = nalgebra::DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                match dvals {
                    Some(d) => {
                        let (v, t) = self.mass[i][j].eval_tangent(vals, d, None);
                        m[(i, j)] = v;
                        dm[(i, j)] = t;
                    }
                    None => m[(i, j)] = self.mass[i][j].eval(vals, None),
                }
            }
        }
        let ch = m.cholesky()?;
        let det = cholesky_det(&ch);
        let w = ch.inverse();
        let dw = -&w * &dm * &w;
        // det M and its tangent ride along as a 1 x 2 block appended after W's rows.
        let ddet = det * (&w * &dm).trace();
        let mut wx = w.clone().resize(n + 1, n, 0.0);
        let mut dwx = dw.resize(n + 1, n, 0.0);
        wx[(n, 0)] = det;
        dwx[(n, 0)] = ddet;
        Some((wx, dwx))
    }
}

/// W = M^-1 at a point, with det M appended as row n (column 0); and the same for their tangents.
type Evaluated = (nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>);

/// W (and its tangent) by the bits of the values it was computed at: an expression evaluates W_ab once per occurrence, so the
/// factorisation is shared by every entry at the same point. A cache only: clones start empty and equality ignores it.
#[derive(Default)]
pub struct EvalCache(RefCell<HashMap<Vec<u64>, Rc<Evaluated>>>);

impl Clone for EvalCache {
    fn clone(&self) -> Self {
        EvalCache::default()
    }
}

impl PartialEq for EvalCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for EvalCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("EvalCache")
    }
}

impl InverseMass {
    fn cached(&self, vals: &[f64], dvals: Option<&[f64]>) -> Option<Rc<Evaluated>> {
        let mut key: Vec<u64> = vals.iter().map(|v| v.to_bits()).collect();
        if let Some(d) = dvals {
            key.push(u64::MAX);
            key.extend(d.iter().map(|v| v.to_bits()));
        }
        if let Some(hit) = self.cache.0.borrow().get(&key).cloned() {
            return Some(hit);
        }
        let r = Rc::new(self.evaluate(vals, dvals)?);
        let mut c = self.cache.0.borrow_mut();
        if c.len() > 4096 {
            c.clear();
        }
        c.insert(key, r.clone());
        Some(r)
    }

    /// Where symbol k stands in [`Evaluated`], if it is W's or det M's.
    pub(crate) fn slot(&self, k: SymId) -> Option<(usize, usize)> {
        if self.is_det(k) {
            Some((self.mass.len(), 0))
        } else {
            self.entry(k)
        }
    }

    /// The value of symbol k at a point if it is an entry of W or det M (NaN where M is not positive definite).
    pub fn value(&self, k: SymId, vals: &[f64]) -> Option<f64> {
        let (a, b) = self.slot(k)?;
        Some(self.cached(vals, None).map_or(f64::NAN, |r| r.0[(a, b)]))
    }

    /// Value and tangent of symbol k if it is an entry of W or det M.
    pub fn tangent(&self, k: SymId, vals: &[f64], dvals: &[f64]) -> Option<(f64, f64)> {
        let (a, b) = self.slot(k)?;
        Some(
            self.cached(vals, Some(dvals))
                .map_or((f64::NAN, f64::NAN), |r| (r.0[(a, b)], r.1[(a, b)])),
        )
    }
}

/// det M from M's Cholesky factor L (M = L L^T): the product of L's squared diagonal, in order (the tape computes it the same way,
/// so both give the same bits).
pub(crate) fn cholesky_det(ch: &nalgebra::Cholesky<f64, nalgebra::Dyn>) -> f64 {
    ch.l_dirty()
        .diagonal()
        .iter()
        .map(|v| v * v)
        .product::<f64>()
}
