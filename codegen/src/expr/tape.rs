//! Numeric evaluation of a set of expressions with their common subexpressions shared: the expressions are hash-consed into one tape
//! (a structurally equal subtree is one node), evaluated once per point, values and, on request, the full Jacobian with respect to
//! chosen variables by forward mode with one tangent per variable (issue 34).
//!
//! [`Expr::eval`] and [`Expr::eval_tangent`] walk a tree: a Jacobian costs one walk per entry, and a mechanics plant's velocity rows
//! W (Q - h) repeat every Q_j - h_j in every row, so the n-link pendulum's zero-dynamics search evaluated each of them 2n times per
//! entry. The tape performs, node by node, the same floating-point operations in the same order as those walks (sums and products
//! folded left from 0 and 1, the same tangent rules, W = M^-1 from the same Cholesky factorisation and its tangent -W M' W), so every
//! value and every partial is the one the walks give, bit for bit.

use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, Func, SymId};
use std::cell::RefCell;
use std::collections::HashMap;
use std::marker::PhantomData;
use std::rc::Rc;

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Op {
    Num(u64),
    Sym(SymId),
    Add(Vec<usize>),
    Mul(Vec<usize>),
    Neg(usize),
    Div(usize, usize),
    Pow(usize, usize),
    Call(Func, usize),
}

/// The expressions of one system on one tape.
#[derive(Clone, Debug, Default)]
pub struct Tape {
    ops: Vec<Op>,
    index: HashMap<Op, usize>,
    /// The node of each expression added, in order.
    roots: Vec<usize>,
}

/// Values of every node at one point and, when asked for, their partials with respect to the chosen variables
/// (`grad[node * vars + j]` = d node / d vars[j]).
pub struct Values {
    pub value: Vec<f64>,
    pub grad: Option<Vec<f64>>,
    vars: usize,
}

impl Values {
    /// d node / d vars[j] (the gradients must have been computed).
    pub fn partial(&self, node: usize, j: usize) -> f64 {
        self.grad
            .as_ref()
            .map_or(f64::NAN, |g| g[node * self.vars + j])
    }
}

impl Tape {
    /// Adds an expression; returns the index of its root (for [`Tape::root`]).
    pub fn push(&mut self, e: &Expr) -> usize {
        let node = self.node(e);
        self.roots.push(node);
        self.roots.len() - 1
    }

    /// The node of the k-th expression pushed.
    pub fn root(&self, k: usize) -> usize {
        self.roots[k]
    }

    /// Number of distinct nodes.
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    fn intern(&mut self, op: Op) -> usize {
        if let Some(&i) = self.index.get(&op) {
            return i;
        }
        self.ops.push(op.clone());
        self.index.insert(op, self.ops.len() - 1);
        self.ops.len() - 1
    }

    fn node(&mut self, e: &Expr) -> usize {
        let op = match e {
            Expr::Num(v, _) => Op::Num(v.to_bits()),
            Expr::Sym(k) => Op::Sym(*k),
            Expr::Add(ts) => Op::Add(ts.iter().map(|t| self.node(t)).collect()),
            Expr::Mul(ts) => Op::Mul(ts.iter().map(|t| self.node(t)).collect()),
            Expr::Neg(a) => Op::Neg(self.node(a)),
            Expr::Div(a, b) => {
                let a = self.node(a);
                Op::Div(a, self.node(b))
            }
            Expr::Pow(a, b) => {
                let a = self.node(a);
                Op::Pow(a, self.node(b))
            }
            Expr::Call(f, a) => Op::Call(*f, self.node(a)),
        };
        self.intern(op)
    }

    /// Every node's value at `vals` (and, with `vars`, its partials with respect to those symbols), the symbols of `w` standing for
    /// W = M^-1 and det M computed from M at the point (NaN where M is not positive definite there), as [`Expr::eval_tangent`] has them.
    pub fn eval(&self, vals: &[f64], vars: Option<&[SymId]>, w: Option<&InverseMass>) -> Values {
        let nv = vars.map_or(0, |v| v.len());
        let slot: HashMap<SymId, usize> = vars
            .unwrap_or(&[])
            .iter()
            .enumerate()
            .map(|(j, &k)| (k, j))
            .collect();
        let inverse = w.map(|w| Inverse::at(w, vals, vars));
        let mut value = vec![0.0; self.ops.len()];
        let mut grad = vars.map(|_| vec![0.0; self.ops.len() * nv]);
        for (i, op) in self.ops.iter().enumerate() {
            let head = &value[..i];
            let x = match &mut grad {
                Some(g) => {
                    let (done, rest) = g.split_at_mut(i * nv);
                    step(
                        op,
                        head,
                        Some((done, &mut rest[..nv])),
                        nv,
                        &slot,
                        vals,
                        inverse.as_ref(),
                        w,
                    )
                }
                None => step(op, head, None, nv, &slot, vals, inverse.as_ref(), w),
            };
            value[i] = x;
        }
        Values {
            value,
            grad,
            vars: nv,
        }
    }
}

/// W and det M at one point (row n of `w` holds det M in column 0, as [`InverseMass`] keeps them), with their partials
/// `dw[j]` with respect to each variable.
struct Inverse {
    w: Option<nalgebra::DMatrix<f64>>,
    dw: Vec<nalgebra::DMatrix<f64>>,
}

impl Inverse {
    fn at(im: &InverseMass, vals: &[f64], vars: Option<&[SymId]>) -> Inverse {
        let n = im.mass.len();
        let mut tape = Tape::default();
        for row in &im.mass {
            for e in row {
                tape.push(e);
            }
        }
        let ev = tape.eval(vals, vars, None);
        let m = nalgebra::DMatrix::from_fn(n, n, |i, j| ev.value[tape.root(i * n + j)]);
        let Some(ch) = m.cholesky() else {
            return Inverse {
                w: None,
                dw: vec![],
            };
        };
        let det = crate::expr::inverse_mass::cholesky_det(&ch);
        let w = ch.inverse();
        let dw = (0..vars.map_or(0, |v| v.len()))
            .map(|j| {
                let dm =
                    nalgebra::DMatrix::from_fn(n, n, |a, b| ev.partial(tape.root(a * n + b), j));
                let ddet = det * (&w * &dm).trace();
                let mut d = (-&w * &dm * &w).resize(n + 1, n, 0.0);
                d[(n, 0)] = ddet;
                d
            })
            .collect();
        let mut wx = w.resize(n + 1, n, 0.0);
        wx[(n, 0)] = det;
        Inverse { w: Some(wx), dw }
    }
}

/// One node's value; its partials written to `g`'s second part from the earlier nodes' in its first.
#[allow(clippy::too_many_arguments)]
fn step(
    op: &Op,
    v: &[f64],
    g: Option<(&[f64], &mut [f64])>,
    nv: usize,
    slot: &HashMap<SymId, usize>,
    vals: &[f64],
    inverse: Option<&Inverse>,
    w: Option<&InverseMass>,
) -> f64 {
    let gr = |done: &[f64], i: usize, j: usize| done[i * nv + j];
    match op {
        Op::Num(bits) => f64::from_bits(*bits),
        Op::Sym(k) => symbol(*k, g, slot, vals, inverse, w),
        Op::Add(ts) => {
            let mut x = 0.0;
            for &t in ts {
                x += v[t];
            }
            if let Some((done, out)) = g {
                for (j, o) in out.iter_mut().enumerate() {
                    let mut d = 0.0;
                    for &t in ts {
                        d += gr(done, t, j);
                    }
                    *o = d;
                }
            }
            x
        }
        Op::Mul(ts) => {
            if let Some((done, out)) = g {
                for (j, o) in out.iter_mut().enumerate() {
                    let (mut x, mut d) = (1.0, 0.0);
                    for &t in ts {
                        d = d * v[t] + x * gr(done, t, j);
                        x *= v[t];
                    }
                    *o = d;
                }
            }
            let mut x = 1.0;
            for &t in ts {
                x *= v[t];
            }
            x
        }
        Op::Neg(a) => {
            if let Some((done, out)) = g {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = -gr(done, *a, j);
                }
            }
            -v[*a]
        }
        Op::Div(a, b) => {
            let (av, bv) = (v[*a], v[*b]);
            if let Some((done, out)) = g {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = (gr(done, *a, j) * bv - av * gr(done, *b, j)) / (bv * bv);
                }
            }
            av / bv
        }
        Op::Pow(a, b) => {
            let (av, bv) = (v[*a], v[*b]);
            let x = crate::expr::powf(av, bv);
            if let Some((done, out)) = g {
                for (j, o) in out.iter_mut().enumerate() {
                    let (ad, bd) = (gr(done, *a, j), gr(done, *b, j));
                    *o = if bd == 0.0 {
                        if ad == 0.0 {
                            0.0
                        } else {
                            bv * crate::expr::powf(av, bv - 1.0) * ad
                        }
                    } else {
                        x * (bd * av.ln() + bv * ad / av)
                    };
                }
            }
            x
        }
        Op::Call(f, a) => {
            let av = v[*a];
            if let Some((done, out)) = g {
                let s = f.slope(av);
                for (j, o) in out.iter_mut().enumerate() {
                    *o = s * gr(done, *a, j);
                }
            }
            f.apply(av)
        }
    }
}

/// A symbol's value and partials: an entry of W (or det M) from the point's inverse and its tangents, else the input itself (partial
/// 1 along its own variable).
fn symbol(
    k: SymId,
    g: Option<(&[f64], &mut [f64])>,
    slot: &HashMap<SymId, usize>,
    vals: &[f64],
    inverse: Option<&Inverse>,
    w: Option<&InverseMass>,
) -> f64 {
    if let (Some(inv), Some((a, b))) = (inverse, w.and_then(|w| w.slot(k))) {
        let Some(wx) = &inv.w else {
            if let Some((_, out)) = g {
                out.fill(f64::NAN);
            }
            return f64::NAN;
        };
        if let Some((_, out)) = g {
            for (j, o) in out.iter_mut().enumerate() {
                *o = inv.dw[j][(a, b)];
            }
        }
        return wx[(a, b)];
    }
    if let (Some((_, out)), Some(&j)) = (g, slot.get(&k)) {
        out[j] = 1.0;
    }
    vals[k.index()]
}

/// The tape of a borrowed set of expressions, found again by address: a caller holding the same `&Expr` gets its shared node, anything
/// else is evaluated as a tree. The borrow keeps every address valid (and the expression unchanged) while this exists.
pub(crate) struct Shared<'a> {
    tape: Tape,
    node: HashMap<*const Expr, usize>,
    /// The values at the current point, with gradients once asked for; cleared by [`Shared::moved`].
    at: RefCell<Option<Rc<Values>>>,
    _borrow: PhantomData<&'a Expr>,
}

impl<'a> Shared<'a> {
    pub fn of(exprs: impl IntoIterator<Item = &'a Expr>) -> Shared<'a> {
        let mut tape = Tape::default();
        let mut node = HashMap::new();
        for e in exprs {
            let k = tape.push(e);
            node.insert(e as *const Expr, tape.root(k));
        }
        Shared {
            tape,
            node,
            at: RefCell::new(None),
            _borrow: PhantomData,
        }
    }

    /// The point changed: the next request evaluates the tape again.
    pub fn moved(&self) {
        *self.at.borrow_mut() = None;
    }

    fn values(
        &self,
        grad: bool,
        vals: &[f64],
        vars: &[SymId],
        w: Option<&InverseMass>,
    ) -> Rc<Values> {
        if let Some(v) = self
            .at
            .borrow()
            .as_ref()
            .filter(|v| !grad || v.grad.is_some())
        {
            return v.clone();
        }
        let v = Rc::new(self.tape.eval(vals, grad.then_some(vars), w));
        *self.at.borrow_mut() = Some(v.clone());
        v
    }

    /// The value of `e` at `vals` (as [`Expr::eval`]).
    pub fn value(&self, e: &Expr, vals: &[f64], vars: &[SymId], w: Option<&InverseMass>) -> f64 {
        match self.node.get(&(e as *const Expr)) {
            Some(&i) => self.values(false, vals, vars, w).value[i],
            None => e.eval(vals, w),
        }
    }

    /// d e / d vars[j] at `vals` (as [`Expr::eval_tangent`] along that variable).
    pub fn partial(
        &self,
        e: &Expr,
        j: usize,
        vals: &[f64],
        vars: &[SymId],
        w: Option<&InverseMass>,
    ) -> f64 {
        match self.node.get(&(e as *const Expr)) {
            Some(&i) => self.values(true, vals, vars, w).partial(i, j),
            None => {
                let mut dv = vec![0.0; vals.len()];
                dv[vars[j].index()] = 1.0;
                e.eval_tangent(vals, &dv, w).1
            }
        }
    }
}

/// True when d e / d symbol k, exact by forward mode, is above rounding (1e-10 of e's magnitude scale, [`Expr::eval_scaled`]) at one of
/// the points: e depends on k. The finite difference of [`crate::symbolic::derive`]'s pruning misses a dependence that is small beside a large
/// scale (the pendulum on a cart's acceleration along its far links: 1e-5 of the sum of its terms' sizes), and each miss cost a symbolic
/// derivative through W's chain rule that the probes then found nonzero anyway.
pub(crate) fn depends_on(e: &Expr, k: SymId, points: &[Vec<f64>], w: Option<&InverseMass>) -> bool {
    let mut tape = Tape::default();
    let root = tape.push(e);
    points.iter().any(|p| {
        let (_, scale) = e.eval_scaled(p, w);
        let d = tape.eval(p, Some(&[k]), w).partial(tape.root(root), 0);
        d.is_finite() && scale.is_finite() && d.abs() > 1e-10 * scale
    })
}
