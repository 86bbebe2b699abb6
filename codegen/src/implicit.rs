//! The implicit inverse mass matrix of a mechanics model: symbols W_ab standing for the entries of M(q)^-1, never inverted symbolically.
//!
//! With more coordinates than the explicit adjugate affords, q'' = W (Q - h) is written over the symbols W_ab (W symmetric, one symbol per
//! a <= b). Each consumer gives them their meaning: the derivation differentiates them by dW/dq_k = -W (dM/dq_k) W ([`InverseMass::rates`]),
//! numeric evaluation computes W from M at the point (Cholesky, [`value`] and [`tangent`]), and the DAG lowers them to an LDL^T factorisation
//! of M evaluated in straight-line code ([`crate::optimize::Dag::add_expr`]). The model being generated is installed for the thread with
//! [`install`]; a model without one leaves every symbol an ordinary one.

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
}

impl InverseMass {
    /// The symbol of entry (a, b) of W (either order); None where the entry is structurally zero (a and b in different diagonal blocks
    /// of M: the inverse of a block-diagonal matrix is block-diagonal, so such an entry is 0 exactly, not a symbol to be probed).
    pub fn symbol(&self, a: usize, b: usize) -> Option<SymId> {
        let (a, b) = (a.min(b), a.max(b));
        let k = self.pairs.iter().position(|&p| p == (a, b))?;
        Some(self.symbols[k])
    }

    /// Entry (a, b) of W as an expression: its symbol, or 0 where it is structurally zero.
    pub fn entry_expr(&self, a: usize, b: usize) -> Expr {
        self.symbol(a, b).map_or_else(|| Expr::int(0), Expr::Sym)
    }

    /// True for the symbol of det M.
    pub fn is_det(&self, k: SymId) -> bool {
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
    pub fn det_rate(&self, dm: &[Vec<Expr>]) -> Expr {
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
                        let (v, t) = self.mass[i][j].eval_tangent(vals, d);
                        m[(i, j)] = v;
                        dm[(i, j)] = t;
                    }
                    None => m[(i, j)] = self.mass[i][j].eval(vals),
                }
            }
        }
        let ch = m.cholesky()?;
        let det = ch
            .l_dirty()
            .diagonal()
            .iter()
            .map(|v| v * v)
            .product::<f64>();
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

thread_local! {
    static CURRENT: RefCell<Option<Rc<InverseMass>>> = const { RefCell::new(None) };
    /// W (and its tangent) by the bits of the values it was computed at: expressions evaluate W_ab once per occurrence.
    static CACHE: RefCell<HashMap<Vec<u64>, Rc<Evaluated>>> = RefCell::new(HashMap::new());
}

/// Uninstalls the model's inverse mass matrix when dropped.
pub struct Installed(());

impl Drop for Installed {
    fn drop(&mut self) {
        CURRENT.with(|c| *c.borrow_mut() = None);
        CACHE.with(|c| c.borrow_mut().clear());
    }
}

/// Gives W's symbols their meaning on this thread until the guard drops (`None`: a model without one).
pub fn install(inv: Option<InverseMass>) -> Installed {
    CURRENT.with(|c| *c.borrow_mut() = inv.map(Rc::new));
    CACHE.with(|c| c.borrow_mut().clear());
    Installed(())
}

/// The installed inverse mass matrix, if any.
pub fn current() -> Option<Rc<InverseMass>> {
    CURRENT.with(|c| c.borrow().clone())
}

fn cached(
    inv: &InverseMass,
    vals: &[f64],
    dvals: Option<&[f64]>,
) -> Option<Rc<(nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>)>> {
    let mut key: Vec<u64> = vals.iter().map(|v| v.to_bits()).collect();
    if let Some(d) = dvals {
        key.push(u64::MAX);
        key.extend(d.iter().map(|v| v.to_bits()));
    }
    if let Some(hit) = CACHE.with(|c| c.borrow().get(&key).cloned()) {
        return Some(hit);
    }
    let r = Rc::new(inv.evaluate(vals, dvals)?);
    CACHE.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() > 4096 {
            c.clear();
        }
        c.insert(key, r.clone());
    });
    Some(r)
}

/// The value of symbol k at a point if it is an entry of the installed W (NaN where M is not positive definite).
pub fn value(k: SymId, vals: &[f64]) -> Option<f64> {
    let inv = current()?;
    let (a, b) = if inv.is_det(k) {
        (inv.mass.len(), 0)
    } else {
        inv.entry(k)?
    };
    Some(cached(&inv, vals, None).map_or(f64::NAN, |r| r.0[(a, b)]))
}

/// Value and tangent of symbol k if it is an entry of the installed W.
pub fn tangent(k: SymId, vals: &[f64], dvals: &[f64]) -> Option<(f64, f64)> {
    let inv = current()?;
    let (a, b) = if inv.is_det(k) {
        (inv.mass.len(), 0)
    } else {
        inv.entry(k)?
    };
    Some(
        cached(&inv, vals, Some(dvals))
            .map_or((f64::NAN, f64::NAN), |r| (r.0[(a, b)], r.1[(a, b)])),
    )
}
