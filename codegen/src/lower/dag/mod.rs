//! Fourth pipeline stage: turns expression trees into a shared DAG (hash-consed, constants folded, integer powers as multiplications), picks common subexpressions and counts operations before and after.

use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, Func, SymId};
use std::collections::HashMap;
use std::rc::Rc;
mod forward;
mod share;

/// Index of a DAG node.
pub(crate) type Id = usize;

/// Operation counts of one lowered function: of its expression trees as derived, and of its DAG after sharing.
#[derive(Clone, Debug)]
pub struct OpCount {
    pub name: String,
    pub before: usize,
    pub after: usize,
}
/// Two children that occur together in products (true) or sums (false), smaller id first.
type Pair = (bool, Id, Id);

/// A DAG node; children of sums and products are kept in a canonical order (by structural hash), so the same expression gives the same DAG whatever order symbolica printed its terms in.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Node {
    Const(u64),
    Var(SymId),
    Add(Vec<Id>),
    Mul(Vec<Id>),
    Neg(Id),
    Div(Id, Id),
    Powf(Id, Id),
    Call(Func, Id),
}

/// A hash-consed expression DAG.
#[derive(Clone, Default)]
pub struct Dag {
    pub nodes: Vec<Node>,
    index: HashMap<Node, Id, crate::lower::fasthash::Build>,
    /// Structural hash of each node, independent of insertion order.
    pub hash: Vec<u64>,
    /// Symbols that do not change between calls (parameters), if set: products then keep their parameter-only factors together in one shared node (l kf, kt / Ix), computed once per call instead of once per product.
    pub invariant_syms: Vec<bool>,
    /// Per node: depends only on constants and invariant symbols.
    invariant: Vec<bool>,
    /// The implicit inverse mass matrix whose symbols this DAG lowers to a factorisation of M ([`crate::expr::inverse_mass`]), if any.
    implicit: Option<Rc<InverseMass>>,
    /// The entries of M^-1 (row-major) once a symbol of the implicit inverse mass matrix was lowered.
    inverse_mass: Option<Vec<Id>>,
}

fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(a << 6)
        .wrapping_add(a >> 2);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Dag {
    /// A DAG that keeps the parameter-only factors of products together; `invariant_syms[k]` is true for parameter symbols.
    /// `implicit` gives the symbols of a model's implicit inverse mass matrix their meaning (W = M^-1 from M's factors).
    pub(crate) fn with_invariant(
        invariant_syms: Vec<bool>,
        implicit: Option<Rc<InverseMass>>,
    ) -> Dag {
        Dag {
            invariant_syms,
            implicit,
            ..Dag::default()
        }
    }

    /// A DAG for the expressions of a model with the implicit inverse mass matrix `implicit`, if it has one.
    pub(crate) fn with_inverse_mass(implicit: Option<Rc<InverseMass>>) -> Dag {
        Dag {
            implicit,
            ..Dag::default()
        }
    }

    /// The constant value of a node, if it is a constant.
    pub fn constant(&self, id: Id) -> Option<f64> {
        match self.nodes[id] {
            Node::Const(bits) => Some(f64::from_bits(bits)),
            _ => None,
        }
    }

    fn intern(&mut self, mut n: Node) -> Id {
        if let Node::Add(ref mut v) | Node::Mul(ref mut v) = n {
            let hash = &self.hash;
            v.sort_by_key(|&c| hash[c]);
        }
        if let Some(&id) = self.index.get(&n) {
            return id;
        }
        let h = match &n {
            Node::Const(b) => mix(1, *b),
            Node::Var(k) => mix(2, k.index() as u64),
            Node::Add(v) => v.iter().fold(3, |h, &c| mix(h, self.hash[c])),
            Node::Mul(v) => v.iter().fold(4, |h, &c| mix(h, self.hash[c])),
            Node::Neg(a) => mix(5, self.hash[*a]),
            Node::Div(a, b) => mix(mix(6, self.hash[*a]), self.hash[*b]),
            Node::Powf(a, b) => mix(mix(7, self.hash[*a]), self.hash[*b]),
            Node::Call(f, a) => mix(mix(8, *f as u64), self.hash[*a]),
        };
        let inv = match &n {
            Node::Const(_) => true,
            Node::Var(k) => self.invariant_syms.get(k.index()).copied().unwrap_or(false),
            _ => self.children_of(&n).iter().all(|&c| self.invariant[c]),
        };
        self.invariant.push(inv);
        self.nodes.push(n.clone());
        self.hash.push(h);
        self.index.insert(n, self.nodes.len() - 1);
        self.nodes.len() - 1
    }

    /// A constant node.
    pub fn num(&mut self, v: f64) -> Id {
        // Normalise -0.0 so that equal constants share a node.
        let v = if v == 0.0 { 0.0 } else { v };
        self.intern(Node::Const(v.to_bits()))
    }

    pub fn add(&mut self, terms: Vec<Id>) -> Id {
        let mut c = 0.0;
        let mut rest = vec![];
        for t in terms {
            match self.constant(t) {
                Some(v) => c += v,
                None => rest.push(t),
            }
        }
        if c != 0.0 {
            let k = self.num(c);
            rest.push(k);
        }
        match rest.len() {
            0 => self.num(0.0),
            1 => rest[0],
            _ => self.intern(Node::Add(rest)),
        }
    }

    pub fn mul(&mut self, factors: Vec<Id>) -> Id {
        let mut c = 1.0;
        let mut rest = vec![];
        for t in factors {
            match self.constant(t) {
                Some(v) => c *= v,
                None => match self.nodes[t] {
                    Node::Neg(inner) => {
                        c = -c;
                        rest.push(inner)
                    }
                    _ => rest.push(t),
                },
            }
        }
        if c == 0.0 {
            return self.num(0.0);
        }
        // Parameter-only factors (with the constant) as one node, shared by every product that has them.
        let invariant_count = rest.iter().filter(|&&t| self.invariant[t]).count();
        if !self.invariant_syms.is_empty()
            && invariant_count >= 1
            && invariant_count < rest.len()
            && (invariant_count >= 2 || c.abs() != 1.0)
        {
            let (mut inv, var): (Vec<Id>, Vec<Id>) = rest.iter().partition(|&&t| self.invariant[t]);
            if c.abs() != 1.0 {
                inv.push(self.num(c.abs()));
            }
            let k = if inv.len() == 1 {
                inv[0]
            } else {
                self.intern(Node::Mul(inv))
            };
            let mut fs = var;
            fs.push(k);
            let m = self.intern(Node::Mul(fs));
            return if c < 0.0 { self.neg(m) } else { m };
        }
        let body = match rest.len() {
            0 => return self.num(c),
            1 => rest[0],
            _ => self.intern(Node::Mul(rest)),
        };
        if c == 1.0 {
            body
        } else if c == -1.0 {
            self.neg(body)
        } else {
            let k = self.num(c.abs());
            let m = match self.nodes[body].clone() {
                Node::Mul(mut v) => {
                    v.push(k);
                    self.intern(Node::Mul(v))
                }
                _ => self.intern(Node::Mul(vec![body, k])),
            };
            if c < 0.0 {
                self.neg(m)
            } else {
                m
            }
        }
    }

    pub fn neg(&mut self, a: Id) -> Id {
        match self.nodes[a] {
            Node::Const(b) => self.num(-f64::from_bits(b)),
            Node::Neg(inner) => inner,
            _ => self.intern(Node::Neg(a)),
        }
    }

    pub fn div(&mut self, a: Id, b: Id) -> Id {
        match (self.constant(a), self.constant(b)) {
            (Some(x), Some(y)) => self.num(x / y),
            // Division by a constant becomes multiplication by its reciprocal.
            (_, Some(y)) => {
                let r = self.num(1.0 / y);
                self.mul(vec![a, r])
            }
            // a / b = a * (1 / b): one reciprocal per distinct denominator however many numerators share it (the tri-rotor's full b_f had 113 divisions, 16 by cos(theta) alone); a division costs several multiplications.
            _ => {
                let r = self.recip(b);
                if self.constant(a) == Some(1.0) {
                    return r;
                }
                self.mul(vec![a, r])
            }
        }
    }

    /// 1 / b through negations, with 1 / (1 / x) = x. Not distributed over products: 1 / (a b) as (1 / a)(1 / b) costs two divisions where the factors' reciprocals are not shared, and measured on the tri-rotor it gained nothing.
    fn recip(&mut self, b: Id) -> Id {
        match self.nodes[b].clone() {
            Node::Const(bits) => self.num(1.0 / f64::from_bits(bits)),
            Node::Neg(x) => {
                let r = self.recip(x);
                self.neg(r)
            }
            Node::Div(n, x) if self.constant(n) == Some(1.0) => x,
            _ => {
                let one = self.num(1.0);
                self.intern(Node::Div(one, b))
            }
        }
    }

    /// a^n for an integer n, by repeated squaring so that x^2 and x^4 share x*x.
    fn powi(&mut self, a: Id, n: i64) -> Id {
        if n < 0 {
            let one = self.num(1.0);
            let p = self.powi(a, -n);
            return self.div(one, p);
        }
        match n {
            0 => self.num(1.0),
            1 => a,
            _ if n % 2 == 0 => {
                let h = self.powi(a, n / 2);
                self.intern(Node::Mul(vec![h, h]))
            }
            _ => {
                let h = self.powi(a, n - 1);
                self.intern(Node::Mul(vec![h, a]))
            }
        }
    }

    /// a^(k/4) for an integer k that is not a multiple of 4: sqrt(a)^(k div 2) times sqrt(sqrt(a)) for odd k, and a reciprocal for negative k.
    fn quarter_power(&mut self, a: Id, k: i64) -> Id {
        if k < 0 {
            let one = self.num(1.0);
            let p = self.quarter_power(a, -k);
            return self.div(one, p);
        }
        let s = self.call(Func::Sqrt, a);
        let mut fs = vec![];
        if k % 2 == 1 {
            fs.push(self.call(Func::Sqrt, s));
        }
        let half = self.powi(s, k / 2);
        fs.push(half);
        self.mul(fs)
    }

    pub fn call(&mut self, f: Func, a: Id) -> Id {
        if let Some(v) = self.constant(a) {
            return self.num(Expr::Call(f, Box::new(Expr::Num(v, String::new()))).eval(&[], None));
        }
        self.intern(Node::Call(f, a))
    }

    /// Adds an expression; `sym` maps symbol numbers to the node standing for them.
    /// M^-1 in straight-line code, once per DAG: M = L D L^T (unit lower L, no square roots), X = L^-1, W_ab = sum_k X_ka X_kb / d_k;
    /// row-major, followed by det M = prod d_k.
    fn inverse_mass(&mut self, inv: &InverseMass) -> Vec<Id> {
        if let Some(w) = &self.inverse_mass {
            return w.clone();
        }
        let n = inv.mass.len();
        let m: Vec<Vec<Id>> = inv
            .mass
            .iter()
            .map(|r| r.iter().map(|e| self.add_expr(e)).collect())
            .collect();
        let mut l = vec![vec![None::<Id>; n]; n];
        let mut d = Vec::with_capacity(n);
        let mut recip = Vec::with_capacity(n);
        let one = self.num(1.0);
        for j in 0..n {
            // d_j = M_jj - sum_k L_jk^2 d_k
            let mut terms = vec![m[j][j]];
            for k in 0..j {
                if let Some(ljk) = l[j][k] {
                    let t = self.mul(vec![ljk, ljk, d[k]]);
                    terms.push(self.neg(t));
                }
            }
            let dj = self.add(terms);
            d.push(dj);
            recip.push(self.div(one, dj));
            for i in j + 1..n {
                let mut terms = vec![m[i][j]];
                for k in 0..j {
                    if let (Some(lik), Some(ljk)) = (l[i][k], l[j][k]) {
                        let t = self.mul(vec![lik, ljk, d[k]]);
                        terms.push(self.neg(t));
                    }
                }
                let s = self.add(terms);
                l[i][j] = (self.constant(s) != Some(0.0)).then(|| self.mul(vec![s, recip[j]]));
            }
        }
        // X = L^-1: unit lower triangular, X_ij = -sum_{k=j}^{i-1} L_ik X_kj.
        let mut x = vec![vec![None::<Id>; n]; n];
        #[allow(
            clippy::needless_range_loop,
            reason = "X is filled row by row from its earlier rows"
        )]
        for i in 0..n {
            x[i][i] = Some(one);
            for j in 0..i {
                let mut terms = vec![];
                for k in j..i {
                    if let (Some(lik), Some(xkj)) = (l[i][k], x[k][j]) {
                        let t = self.mul(vec![lik, xkj]);
                        terms.push(self.neg(t));
                    }
                }
                x[i][j] = (!terms.is_empty()).then(|| self.add(terms));
            }
        }
        let mut w = vec![one; n * n];
        for a in 0..n {
            for b in a..n {
                let mut terms = vec![];
                for k in b..n {
                    if let (Some(xka), Some(xkb)) = (x[k][a], x[k][b]) {
                        terms.push(self.mul(vec![xka, xkb, recip[k]]));
                    }
                }
                let e = self.add(terms);
                w[a * n + b] = e;
                w[b * n + a] = e;
            }
        }
        // det M = prod d_j, after W's entries.
        let det = self.mul(d.clone());
        w.push(det);
        self.inverse_mass = Some(w.clone());
        w
    }

    pub(crate) fn add_expr(&mut self, e: &Expr) -> Id {
        match e {
            Expr::Num(v, _) => self.num(*v),
            Expr::Sym(k) => match self.implicit.clone() {
                Some(inv) if inv.is_det(*k) => {
                    let n = inv.mass.len();
                    self.inverse_mass(&inv)[n * n]
                }
                Some(inv) if inv.entry(*k).is_some() => {
                    let (a, b) = inv.entry(*k).expect("checked");
                    let n = inv.mass.len();
                    self.inverse_mass(&inv)[a * n + b]
                }
                _ => self.intern(Node::Var(*k)),
            },
            Expr::Add(ts) => {
                let ids = ts.iter().map(|t| self.add_expr(t)).collect();
                self.add(ids)
            }
            Expr::Mul(ts) => {
                let ids = ts.iter().map(|t| self.add_expr(t)).collect();
                self.mul(ids)
            }
            Expr::Neg(a) => {
                let a = self.add_expr(a);
                self.neg(a)
            }
            Expr::Div(a, b) => {
                let (a, b) = (self.add_expr(a), self.add_expr(b));
                self.div(a, b)
            }
            Expr::Call(f, a) => {
                let a = self.add_expr(a);
                self.call(*f, a)
            }
            Expr::Pow(a, b) => {
                let base = self.add_expr(a);
                let ex = self.add_expr(b);
                match self.constant(ex) {
                    Some(n) if n == n.round() && n.abs() <= 64.0 => self.powi(base, n as i64),
                    Some(0.5) => self.call(Func::Sqrt, base),
                    Some(-0.5) => {
                        let s = self.call(Func::Sqrt, base);
                        let one = self.num(1.0);
                        self.div(one, s)
                    }
                    // x^(k/4) for small k from sqrt(x) and sqrt(sqrt(x)): a square root costs a fraction of powf (the tri-rotor's reference map has x^(1/4) and its Jacobian x^(-3/4)).
                    Some(q) if (q * 4.0).fract() == 0.0 && q.fract() != 0.0 && q.abs() <= 4.0 => {
                        self.quarter_power(base, (q * 4.0) as i64)
                    }
                    _ => match (self.constant(base), self.constant(ex)) {
                        (Some(x), Some(y)) => self.num(x.powf(y)),
                        _ => self.intern(Node::Powf(base, ex)),
                    },
                }
            }
        }
    }

    /// The children of a node, in the order expressions are emitted.
    pub(crate) fn children(&self, id: Id) -> Vec<Id> {
        self.children_of(&self.nodes[id])
    }

    pub(super) fn children_of(&self, n: &Node) -> Vec<Id> {
        match n {
            Node::Const(_) | Node::Var(_) => vec![],
            Node::Add(v) | Node::Mul(v) => v.clone(),
            Node::Neg(a) | Node::Call(_, a) => vec![*a],
            Node::Div(a, b) | Node::Powf(a, b) => vec![*a, *b],
        }
    }

    /// The nodes reachable from `roots` in evaluation order (children before parents, depth first from each root in turn), and how many
    /// times each node is referenced (by parents and roots): what the emitters need to name shared values and order statements.
    pub(crate) fn evaluation_order(&self, roots: &[Id]) -> (Vec<Id>, Vec<usize>) {
        let mut uses = vec![0usize; self.nodes.len()];
        let mut order = vec![];
        let mut seen = vec![false; self.nodes.len()];
        fn visit(dag: &Dag, id: Id, uses: &mut [usize], seen: &mut [bool], order: &mut Vec<Id>) {
            uses[id] += 1;
            if std::mem::replace(&mut seen[id], true) {
                return;
            }
            for c in dag.children(id) {
                visit(dag, c, uses, seen, order);
            }
            order.push(id);
        }
        for &r in roots {
            visit(self, r, &mut uses, &mut seen, &mut order);
        }
        (order, uses)
    }

    /// Every node reachable from `roots`, each once.
    pub fn reachable(&self, roots: &[Id]) -> Vec<Id> {
        let mut seen = vec![false; self.nodes.len()];
        let mut stack: Vec<Id> = roots.to_vec();
        let mut out = vec![];
        while let Some(id) = stack.pop() {
            if !std::mem::replace(&mut seen[id], true) {
                out.push(id);
                stack.extend(self.children(id));
            }
        }
        out
    }

    /// Arithmetic operations to evaluate `roots` once, with every shared node computed once (sin and cos of one argument count as one call).
    pub(crate) fn op_count(&self, roots: &[Id]) -> usize {
        let mut trig_args: Vec<Id> = vec![];
        let mut ops = 0;
        for id in self.reachable(roots) {
            ops += match &self.nodes[id] {
                Node::Const(_) | Node::Var(_) => 0,
                Node::Add(v) | Node::Mul(v) => v.len() - 1,
                Node::Call(Func::Sin | Func::Cos, a) => {
                    if trig_args.contains(a) {
                        0
                    } else {
                        trig_args.push(*a);
                        1
                    }
                }
                Node::Neg(_) | Node::Call(..) | Node::Div(..) | Node::Powf(..) => 1,
            };
        }
        ops
    }
}

/// Operations of the naive tree (no sharing; an integer power x^n costs n-1 multiplications).
pub(crate) fn tree_op_count(e: &Expr) -> usize {
    match e {
        Expr::Num(..) | Expr::Sym(_) => 0,
        Expr::Add(ts) | Expr::Mul(ts) => {
            ts.len().saturating_sub(1) + ts.iter().map(tree_op_count).sum::<usize>()
        }
        Expr::Neg(a) | Expr::Call(_, a) => 1 + tree_op_count(a),
        Expr::Div(a, b) => 1 + tree_op_count(a) + tree_op_count(b),
        Expr::Pow(a, b) => {
            let p = match **b {
                Expr::Num(v, _) if v == v.round() => {
                    (v.abs() as usize).saturating_sub(1) + usize::from(v < 0.0)
                }
                Expr::Neg(ref inner) => match **inner {
                    Expr::Num(v, _) if v == v.round() => v as usize,
                    _ => 1,
                },
                _ => 1,
            };
            p + tree_op_count(a) + tree_op_count(b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Expr {
        crate::expr::parse(
            s,
            &|n| ["x", "y"].iter().position(|m| *m == n).map(SymId::new),
            false,
        )
        .unwrap()
    }

    #[test]
    fn same_expression_in_other_term_order_gives_the_same_node() {
        let mut d = Dag::default();
        let a = d.add_expr(&parse("x*y + sin(x) - 2*y"));
        let b = d.add_expr(&parse("-2*y + sin(x) + y*x"));
        assert_eq!(a, b);
    }

    #[test]
    fn powers_share_squares_and_count_as_multiplications() {
        let mut d = Dag::default();
        let a = d.add_expr(&parse("x^4 + x^2"));
        assert_eq!(d.op_count(&[a]), 3, "x2 = x*x, x4 = x2*x2, sum");
        assert_eq!(tree_op_count(&parse("x^4 + x^2")), 5);
    }

    /// Evaluates a node at values of the symbols.
    fn eval(d: &Dag, id: Id, vals: &[f64]) -> f64 {
        match &d.nodes[id] {
            Node::Const(b) => f64::from_bits(*b),
            Node::Var(k) => vals[*k],
            Node::Add(v) => v.iter().map(|&c| eval(d, c, vals)).sum(),
            Node::Mul(v) => v.iter().map(|&c| eval(d, c, vals)).product(),
            Node::Neg(a) => -eval(d, *a, vals),
            Node::Div(a, b) => eval(d, *a, vals) / eval(d, *b, vals),
            Node::Powf(a, b) => eval(d, *a, vals).powf(eval(d, *b, vals)),
            Node::Call(f, a) => {
                Expr::Call(*f, Box::new(Expr::Num(eval(d, *a, vals), String::new())))
                    .eval(&[], None)
            }
        }
    }

    #[test]
    fn forward_mode_derivative_matches_central_differences_for_every_function() {
        let src = "sin(x)*cos(y) + tan(x*y) - exp(x/y) + log(x^2 + 1) + sqrt(x + 2) \
                   + atan(x - y) + sinh(y)*cosh(x) + tanh(x*x) + x^2.5 + (x + 3)^(y/2) + 1/(x + y^3)";
        let mut d = Dag::default();
        let root = d.add_expr(&parse(src));
        // Direction (0.3, -0.7) in (x, y).
        let (vx, vy) = (d.num(0.3), d.num(-0.7));
        let dir = d.jvp(&[root], &|k| Some(if k.index() == 0 { vx } else { vy }))[0].unwrap();
        let (x, y, h) = (0.4, 1.3, 1e-6);
        let fd = (eval(&d, root, &[x + 0.3 * h, y - 0.7 * h])
            - eval(&d, root, &[x - 0.3 * h, y + 0.7 * h]))
            / (2.0 * h);
        let got = eval(&d, dir, &[x, y]);
        assert!(
            (got - fd).abs() < 1e-7 * fd.abs().max(1.0),
            "jvp {got} against central difference {fd}"
        );
    }

    #[test]
    fn sin_and_cos_of_one_argument_count_once() {
        let mut d = Dag::default();
        let a = d.add_expr(&parse("sin(x)*cos(x)"));
        assert_eq!(d.op_count(&[a]), 2);
    }
}
