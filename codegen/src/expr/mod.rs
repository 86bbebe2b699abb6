//! Expression tree of the generator: parsed from spec strings and from symbolica's printed output, evaluated in f64 for numeric probing, printed back for symbolica.

pub mod ident;
pub mod inverse_mass;
pub mod pretty;
mod symbols;
pub mod tape;
pub mod trig;

use crate::expr::inverse_mass::InverseMass;
use std::fmt::Write as _;
pub use symbols::{Kind, Symbol};
mod parse;
pub use parse::*;

/// Elementary functions a spec may use; each has a known derivative.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Exp,
    Log,
    Sqrt,
    Atan,
    Sinh,
    Cosh,
    Tanh,
}

impl Func {
    /// Looks a spec function name up.
    pub(crate) fn from_name(name: &str) -> Option<Func> {
        Some(match name {
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "exp" => Func::Exp,
            "log" => Func::Log,
            "sqrt" => Func::Sqrt,
            "atan" => Func::Atan,
            "sinh" => Func::Sinh,
            "cosh" => Func::Cosh,
            "tanh" => Func::Tanh,
            _ => return None,
        })
    }

    /// The spec (and Rust method) name.
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Exp => "exp",
            Func::Log => "ln",
            Func::Sqrt => "sqrt",
            Func::Atan => "atan",
            Func::Sinh => "sinh",
            Func::Cosh => "cosh",
            Func::Tanh => "tanh",
        }
    }

    /// The derivative of the function at x.
    pub(crate) fn slope(self, x: f64) -> f64 {
        match self {
            Func::Sin => x.cos(),
            Func::Cos => -x.sin(),
            Func::Tan => 1.0 + x.tan() * x.tan(),
            Func::Exp => x.exp(),
            Func::Log => 1.0 / x,
            Func::Sqrt => 0.5 / x.sqrt(),
            Func::Atan => 1.0 / (1.0 + x * x),
            Func::Sinh => x.cosh(),
            Func::Cosh => x.sinh(),
            Func::Tanh => 1.0 - x.tanh() * x.tanh(),
        }
    }

    pub(crate) fn apply(self, x: f64) -> f64 {
        match self {
            Func::Sin => x.sin(),
            Func::Cos => x.cos(),
            Func::Tan => x.tan(),
            Func::Exp => x.exp(),
            Func::Log => x.ln(),
            Func::Sqrt => x.sqrt(),
            Func::Atan => x.atan(),
            Func::Sinh => x.sinh(),
            Func::Cosh => x.cosh(),
            Func::Tanh => x.tanh(),
        }
    }
}

/// A symbol of the model: its position in the model's symbol table ([`crate::front::model::Model::syms`], followed by the derivation's state rates).
/// Tables and value vectors are indexed by it directly (`syms[k]`, `vals[k]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SymId(usize);

impl SymId {
    /// The symbol at position `i` of the table.
    pub const fn new(i: usize) -> SymId {
        SymId(i)
    }

    /// Its position in the table.
    pub const fn index(self) -> usize {
        self.0
    }
}

impl std::fmt::Display for SymId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl<T> std::ops::Index<SymId> for [T] {
    type Output = T;
    fn index(&self, k: SymId) -> &T {
        &self[k.0]
    }
}

impl<T> std::ops::Index<SymId> for Vec<T> {
    type Output = T;
    fn index(&self, k: SymId) -> &T {
        &self[k.0]
    }
}

impl<T> std::ops::IndexMut<SymId> for Vec<T> {
    fn index_mut(&mut self, k: SymId) -> &mut T {
        &mut self[k.0]
    }
}

/// A symbolic expression over numbered symbols (parameters, states, inputs, ...; the model assigns the numbers).
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    /// A literal, kept with its exact rational text for symbolica (e.g. "13/1000000").
    Num(f64, String),
    /// A symbol of the model.
    Sym(SymId),
    Add(Vec<Expr>),
    Mul(Vec<Expr>),
    Neg(Box<Expr>),
    Div(Box<Expr>, Box<Expr>),
    Pow(Box<Expr>, Box<Expr>),
    Call(Func, Box<Expr>),
}

impl Expr {
    /// An integer literal.
    pub fn int(n: i64) -> Expr {
        Expr::Num(n as f64, n.to_string())
    }

    /// True for the literal zero.
    pub(crate) fn is_zero_literal(&self) -> bool {
        matches!(self, Expr::Num(v, _) if *v == 0.0)
    }

    /// Evaluates in f64; `vals[k]` is the value of symbol k, except for the symbols of `w`, the model's implicit inverse mass
    /// matrix (if it has one), which stand for W = M^-1 and det M computed from M at the point.
    pub fn eval(&self, vals: &[f64], w: Option<&InverseMass>) -> f64 {
        self.eval_scaled(vals, w).0
    }

    /// Value and a magnitude scale (the same expression with every sum taken in absolute values), used to judge whether a computed value is zero up to rounding.
    pub(crate) fn eval_scaled(&self, vals: &[f64], w: Option<&InverseMass>) -> (f64, f64) {
        match self {
            Expr::Num(v, _) => (*v, v.abs()),
            Expr::Sym(k) => match w.and_then(|w| w.value(*k, vals)) {
                Some(v) => (v, v.abs()),
                None => (vals[*k], vals[*k].abs()),
            },
            Expr::Add(ts) => ts.iter().fold((0.0, 0.0), |(v, s), t| {
                let (tv, ts) = t.eval_scaled(vals, w);
                (v + tv, s + ts)
            }),
            Expr::Mul(ts) => ts.iter().fold((1.0, 1.0), |(v, s), t| {
                let (tv, ts) = t.eval_scaled(vals, w);
                (v * tv, s * ts)
            }),
            Expr::Neg(a) => {
                let (v, s) = a.eval_scaled(vals, w);
                (-v, s)
            }
            Expr::Div(a, b) => {
                let (av, as_) = a.eval_scaled(vals, w);
                let (bv, _) = b.eval_scaled(vals, w);
                (av / bv, as_ / bv.abs())
            }
            Expr::Pow(a, b) => {
                let (av, as_) = a.eval_scaled(vals, w);
                let (bv, _) = b.eval_scaled(vals, w);
                let v = powf(av, bv);
                (v, powf(as_, bv).abs().max(v.abs()))
            }
            Expr::Call(f, a) => {
                let (av, _) = a.eval_scaled(vals, w);
                let v = f.apply(av);
                (v, v.abs())
            }
        }
    }

    /// Value and directional derivative (forward mode): `dvals[k]` is the tangent of symbol k. Exact up to rounding, for the
    /// generator's numeric analyses (zero dynamics), where finite differences would split repeated eigenvalues.
    pub fn eval_tangent(&self, vals: &[f64], dvals: &[f64], w: Option<&InverseMass>) -> (f64, f64) {
        match self {
            Expr::Num(v, _) => (*v, 0.0),
            Expr::Sym(k) => w
                .and_then(|w| w.tangent(*k, vals, dvals))
                .unwrap_or((vals[*k], dvals[*k])),
            Expr::Add(ts) => ts.iter().fold((0.0, 0.0), |(v, d), t| {
                let (tv, td) = t.eval_tangent(vals, dvals, w);
                (v + tv, d + td)
            }),
            Expr::Mul(ts) => ts.iter().fold((1.0, 0.0), |(v, d), t| {
                let (tv, td) = t.eval_tangent(vals, dvals, w);
                (v * tv, d * tv + v * td)
            }),
            Expr::Neg(a) => {
                let (v, d) = a.eval_tangent(vals, dvals, w);
                (-v, -d)
            }
            Expr::Div(a, b) => {
                let (av, ad) = a.eval_tangent(vals, dvals, w);
                let (bv, bd) = b.eval_tangent(vals, dvals, w);
                (av / bv, (ad * bv - av * bd) / (bv * bv))
            }
            Expr::Pow(a, b) => {
                let (av, ad) = a.eval_tangent(vals, dvals, w);
                let (bv, bd) = b.eval_tangent(vals, dvals, w);
                let v = powf(av, bv);
                let d = if bd == 0.0 {
                    if ad == 0.0 {
                        0.0
                    } else {
                        bv * powf(av, bv - 1.0) * ad
                    }
                } else {
                    v * (bd * av.ln() + bv * ad / av)
                };
                (v, d)
            }
            Expr::Call(f, a) => {
                let (av, ad) = a.eval_tangent(vals, dvals, w);
                (f.apply(av), f.slope(av) * ad)
            }
        }
    }

    /// Every symbol the expression uses.
    pub fn symbols(&self, out: &mut Vec<SymId>) {
        match self {
            Expr::Num(..) => {}
            Expr::Sym(k) => {
                if !out.contains(k) {
                    out.push(*k)
                }
            }
            Expr::Add(ts) | Expr::Mul(ts) => ts.iter().for_each(|t| t.symbols(out)),
            Expr::Neg(a) | Expr::Call(_, a) => a.symbols(out),
            Expr::Div(a, b) | Expr::Pow(a, b) => {
                a.symbols(out);
                b.symbols(out)
            }
        }
    }

    /// Replaces symbols by expressions (`map[k]` is `Some` for the symbols to replace).
    pub(crate) fn substitute(&self, map: &[Option<Expr>]) -> Expr {
        match self {
            Expr::Sym(k) => match map.get(k.index()) {
                Some(Some(e)) => e.clone(),
                _ => self.clone(),
            },
            Expr::Num(..) => self.clone(),
            Expr::Add(ts) => Expr::Add(ts.iter().map(|t| t.substitute(map)).collect()),
            Expr::Mul(ts) => Expr::Mul(ts.iter().map(|t| t.substitute(map)).collect()),
            Expr::Neg(a) => Expr::Neg(Box::new(a.substitute(map))),
            Expr::Call(f, a) => Expr::Call(*f, Box::new(a.substitute(map))),
            Expr::Div(a, b) => Expr::Div(Box::new(a.substitute(map)), Box::new(b.substitute(map))),
            Expr::Pow(a, b) => Expr::Pow(Box::new(a.substitute(map)), Box::new(b.substitute(map))),
        }
    }

    /// Number of nodes (iterative, so any depth is fine).
    pub fn node_count(&self) -> usize {
        let mut n = 0;
        let mut stack = vec![self];
        while let Some(e) = stack.pop() {
            n += 1;
            stack.extend(e.children());
        }
        n
    }

    /// The value of the first literal that is not a finite f64, if any (iterative).
    pub fn first_non_finite(&self) -> Option<f64> {
        let mut stack = vec![self];
        while let Some(e) = stack.pop() {
            if let Expr::Num(v, _) = e {
                if !v.is_finite() {
                    return Some(*v);
                }
            }
            stack.extend(e.children());
        }
        None
    }

    /// The direct subexpressions.
    pub(crate) fn children(&self) -> Vec<&Expr> {
        match self {
            Expr::Num(..) | Expr::Sym(_) => vec![],
            Expr::Add(ts) | Expr::Mul(ts) => ts.iter().collect(),
            Expr::Neg(a) | Expr::Call(_, a) => vec![a],
            Expr::Div(a, b) | Expr::Pow(a, b) => vec![a, b],
        }
    }

    /// An upper estimate of the number of terms full expansion gives (sums add, products multiply, x^n of t terms gives C(t+n-1, n)), as f64 so it saturates at infinity.
    pub(crate) fn expanded_terms(&self) -> f64 {
        match self {
            Expr::Num(..) | Expr::Sym(_) | Expr::Call(..) => 1.0,
            Expr::Add(ts) => ts.iter().map(Expr::expanded_terms).sum(),
            Expr::Mul(ts) => ts.iter().map(Expr::expanded_terms).product(),
            Expr::Neg(a) => a.expanded_terms(),
            Expr::Div(a, b) => a.expanded_terms() * b.expanded_terms(),
            Expr::Pow(a, b) => match b.constant_value() {
                Some(n) if n == n.round() && n.abs() >= 2.0 => {
                    let t = a.expanded_terms();
                    // C(t+n-1, n) = prod_{i=1..n} (t-1+i)/i, computed in f64 (saturating).
                    let n = n.abs().min(1e6);
                    let mut c = 1.0f64;
                    let mut i = 1.0;
                    while i <= n && c.is_finite() {
                        c *= (t - 1.0 + i) / i;
                        i += 1.0;
                    }
                    c
                }
                _ => a.expanded_terms(),
            },
        }
    }

    /// The value of an expression without symbols, if it is one.
    pub(crate) fn constant_value(&self) -> Option<f64> {
        let mut syms = vec![];
        self.symbols(&mut syms);
        syms.is_empty().then(|| self.eval(&[], None))
    }

    /// Size measures of the expression after definitions are substituted: `defs[k]` holds those of definition symbol k.
    pub fn metrics(&self, defs: &[Option<Metrics>]) -> Metrics {
        let one = |k: SymId| defs.get(k.index()).copied().flatten();
        let sat = |a: usize, b: usize| a.saturating_add(b);
        match self {
            Expr::Num(_, t) => Metrics {
                nodes: 1,
                depth: 1,
                symbolica_len: t.len() + 2,
            },
            Expr::Sym(k) => one(*k).unwrap_or(Metrics {
                nodes: 1,
                depth: 1,
                symbolica_len: 6,
            }),
            _ => {
                let kids: Vec<Metrics> = self.children().iter().map(|c| c.metrics(defs)).collect();
                let nodes = kids.iter().fold(1usize, |a, m| sat(a, m.nodes));
                let depth = 1 + kids.iter().map(|m| m.depth).max().unwrap_or(0);
                let len = kids.iter().fold(0usize, |a, m| sat(a, m.symbolica_len));
                // `to_symbolica` writes the argument of tan and tanh twice (sin(a)/cos(a)).
                let symbolica_len = match self {
                    Expr::Call(Func::Tan | Func::Tanh, _) => sat(len, len),
                    _ => len,
                }
                .saturating_add(4 + kids.len());
                Metrics {
                    nodes,
                    depth,
                    symbolica_len,
                }
            }
        }
    }

    /// Prints in symbolica's input syntax with symbol k named `v{k}`; functions symbolica lacks or treats specially are rewritten through identities (tan = sin/cos, sqrt = ^(1/2), tanh = sinh/cosh).
    pub(crate) fn to_symbolica(&self) -> String {
        let mut s = String::new();
        self.write_symbolica(&mut s);
        s
    }

    fn write_symbolica(&self, s: &mut String) {
        match self {
            Expr::Num(_, exact) => {
                let _ = write!(s, "({exact})");
            }
            Expr::Sym(k) => {
                let _ = write!(s, "v{k}");
            }
            Expr::Add(ts) | Expr::Mul(ts) => {
                let op = if matches!(self, Expr::Add(_)) {
                    "+"
                } else {
                    "*"
                };
                s.push('(');
                if ts.is_empty() {
                    s.push_str(if op == "+" { "0" } else { "1" });
                }
                for (i, t) in ts.iter().enumerate() {
                    if i > 0 {
                        s.push_str(op);
                    }
                    t.write_symbolica(s);
                }
                s.push(')');
            }
            Expr::Neg(a) => {
                s.push_str("(-");
                a.write_symbolica(s);
                s.push(')');
            }
            Expr::Div(a, b) | Expr::Pow(a, b) => {
                s.push('(');
                a.write_symbolica(s);
                s.push_str(if matches!(self, Expr::Div(..)) {
                    ")/("
                } else {
                    ")^("
                });
                b.write_symbolica(s);
                s.push(')');
            }
            Expr::Call(f, a) => {
                let mut arg = String::new();
                a.write_symbolica(&mut arg);
                let _ = match f {
                    Func::Tan => write!(s, "(sin({arg})/cos({arg}))"),
                    Func::Tanh => write!(s, "(sinh({arg})/cosh({arg}))"),
                    Func::Sqrt => write!(s, "(({arg})^(1/2))"),
                    Func::Log => write!(s, "log({arg})"),
                    other => write!(s, "{}({arg})", other.name()),
                };
            }
        }
    }
}

/// Size measures of an expression tree (see [`Expr::metrics`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Metrics {
    pub nodes: usize,
    pub depth: usize,
    /// Length of the text handed to symbolica.
    pub symbolica_len: usize,
}

/// Deepest nesting of parentheses, calls, signs and exponents the parser accepts in a spec expression.
pub(crate) const MAX_NESTING: usize = 100;
/// Deepest nesting accepted when reading symbolica's output (derivatives nest a little deeper than their inputs).
pub(crate) const MAX_NESTING_SYMBOLICA: usize = 1000;
/// Longest spec expression, in bytes.
pub(crate) const MAX_TEXT: usize = 100_000;

pub(crate) fn powf(a: f64, b: f64) -> f64 {
    if b == b.round() && b.abs() < 64.0 {
        a.powi(b as i32)
    } else {
        a.powf(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &str) -> Option<SymId> {
        ["x", "y", "z"].iter().position(|m| *m == n).map(SymId::new)
    }

    #[test]
    fn precedence_and_associativity_follow_usual_rules() {
        let e = parse("-x^2 + 2*y/z - 2^3^0.5", &names, false).unwrap();
        let v = e.eval(&[1.5, 2.0, 4.0], None);
        let expect = -(1.5f64.powi(2)) + 2.0 * 2.0 / 4.0 - 2f64.powf(3f64.powf(0.5));
        assert!((v - expect).abs() < 1e-12, "{v} vs {expect}");
    }

    #[test]
    fn decimals_become_exact_rationals() {
        assert_eq!(decimal_to_rational("1.3e-5").unwrap().1, "13/1000000");
        assert_eq!(decimal_to_rational("0.25").unwrap().1, "25/100");
        assert_eq!(decimal_to_rational("12E2").unwrap().1, "1200");
    }

    #[test]
    fn errors_carry_the_offset_of_the_culprit() {
        let e = parse("x + w*2", &names, false).unwrap_err();
        assert_eq!(
            e,
            ParseError {
                offset: 4,
                kind: ParseErrorKind::UnknownSymbol("w".into())
            }
        );
        let e = parse("x + atan2(y, x)", &names, false).unwrap_err();
        assert_eq!(e.offset, 4);
        assert!(matches!(e.kind, ParseErrorKind::UnknownFunction(_)));
        let e = parse("x + (y", &names, false).unwrap_err();
        assert_eq!(e.offset, 6);
    }

    #[test]
    fn symbolica_dialect_reads_back() {
        let look = |n: &str| {
            n.strip_prefix('v')
                .and_then(|d| d.parse().ok())
                .map(SymId::new)
        };
        let e = parse(
            "2*v0*sin(v1)/cos(v1)+sec(v0)^2-𝑒^v0/(1+v2^2)+3/4/v2^-2",
            &look,
            true,
        )
        .unwrap();
        let (a, b, c) = (0.3f64, 0.7f64, 1.1f64);
        let expect =
            2.0 * a * b.tan() + 1.0 / a.cos().powi(2) - a.exp() / (1.0 + c * c) + 0.75 * c * c;
        assert!((e.eval(&[a, b, c], None) - expect).abs() < 1e-12);
    }
}
