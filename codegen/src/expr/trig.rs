//! Trigonometric normal form (issue 34), feedlin's own: symbolica has no trigonometric simplification.
//!
//! An expression is expanded into a sum of terms `c * x1^e1 ... xk^ek * w`, where c is an exact rational, the x are symbols or opaque
//! subexpressions with integer exponents, and the wave w is 1, cos(L) or sin(L) of one linear combination L of symbols with rational
//! coefficients. Products of waves are rewritten by the product-to-sum identities
//! (cos A cos B = (cos(A-B) + cos(A+B))/2, sin A sin B = (cos(A-B) - cos(A+B))/2, sin A cos B = (sin(A+B) + sin(A-B))/2), so every
//! power and product of sines and cosines of linear combinations becomes a sum of single sines and cosines; L is made canonical (its first
//! coefficient positive, cos(-L) = cos L, sin(-L) = -sin L, cos 0 = 1, sin 0 = 0) and like terms are collected, so sin^2 + cos^2 = 1 and
//! sin A sin B + cos A cos B = cos(A - B) come out exactly. The form is a rewriting by identities with exact arithmetic: it never changes a
//! value. Anything it cannot represent exactly (a sine of a nonlinear argument, a rational that overflows i128, a sum of more than a limit of
//! terms) makes it give up (None), and the caller keeps the expression it had.

use crate::expr::{Expr, Func, SymId};
use std::collections::BTreeMap;

/// Most terms an intermediate sum may hold; past it the form gives up (the caller keeps its expansion-free path).
pub(crate) const MAX_TERMS: usize = 200_000;

/// An exact rational number num/den, den > 0, in lowest terms.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Rat {
    num: i128,
    den: i128,
}

fn gcd(mut a: i128, mut b: i128) -> i128 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.abs()
}

impl Rat {
    /// num/den in lowest terms; None for a zero denominator or an overflow.
    pub fn new(num: i128, den: i128) -> Option<Rat> {
        if den == 0 {
            return None;
        }
        let g = gcd(num, den).max(1);
        let (mut n, mut d) = (num / g, den / g);
        if d < 0 {
            n = n.checked_neg()?;
            d = d.checked_neg()?;
        }
        Some(Rat { num: n, den: d })
    }
    pub fn int(n: i128) -> Rat {
        Rat { num: n, den: 1 }
    }
    pub(crate) fn is_zero(self) -> bool {
        self.num == 0
    }
    fn add(self, o: Rat) -> Option<Rat> {
        let g = gcd(self.den, o.den).max(1);
        let (a, b) = (self.den / g, o.den / g);
        Rat::new(
            self.num
                .checked_mul(b)?
                .checked_add(o.num.checked_mul(a)?)?,
            self.den.checked_mul(b)?,
        )
    }
    fn mul(self, o: Rat) -> Option<Rat> {
        let (g1, g2) = (gcd(self.num, o.den).max(1), gcd(o.num, self.den).max(1));
        Rat::new(
            (self.num / g1).checked_mul(o.num / g2)?,
            (self.den / g2).checked_mul(o.den / g1)?,
        )
    }
    fn neg(self) -> Rat {
        Rat {
            num: -self.num,
            den: self.den,
        }
    }
    fn inverse(self) -> Option<Rat> {
        Rat::new(self.den, self.num)
    }
    /// Parses the exact text of a literal ("3", "-13/1000000").
    fn parse(text: &str) -> Option<Rat> {
        let (n, d) = text.split_once('/').unwrap_or((text, "1"));
        Rat::new(n.trim().parse().ok()?, d.trim().parse().ok()?)
    }
    fn to_expr(self) -> Expr {
        let text = if self.den == 1 {
            self.num.to_string()
        } else {
            format!("{}/{}", self.num, self.den)
        };
        Expr::Num(self.num as f64 / self.den as f64, text)
    }
}

/// A linear combination of symbols with nonzero rational coefficients, sorted by symbol.
pub type Linear = Vec<(SymId, Rat)>;

/// The trigonometric factor of a term.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Wave {
    One,
    Cos(Linear),
    Sin(Linear),
}

/// A non-trigonometric factor: a symbol, or an opaque subexpression keyed by its symbolica text (kept in [`Poly::opaque`]).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Base {
    Sym(SymId),
    Opaque(String),
}

/// Product of bases with nonzero integer exponents, sorted by base.
pub(crate) type Mono = Vec<(Base, i32)>;

/// A sum of terms in the normal form: (monomial, wave) -> coefficient, no zero coefficient.
#[derive(Clone, Debug, Default)]
pub struct Poly {
    pub terms: BTreeMap<(Mono, Wave), Rat>,
    /// The expression of each opaque base.
    pub opaque: BTreeMap<String, Expr>,
    /// How many products of two waves were rewritten (0: the form applied no trigonometric identity).
    pub rewrites: usize,
}

fn combine(a: &Linear, b: &Linear, sign: i128) -> Option<Linear> {
    let mut out: BTreeMap<SymId, Rat> = a.iter().cloned().collect();
    for (k, c) in b {
        let e = out.entry(*k).or_insert(Rat::int(0));
        *e = e.add(c.mul(Rat::int(sign))?)?;
    }
    Some(out.into_iter().filter(|(_, c)| !c.is_zero()).collect())
}

/// The canonical wave of cos(L) or sin(L) with its sign, or None for sin 0 (the term vanishes).
fn canonical(cos: bool, l: Linear) -> Option<(Wave, i128)> {
    let Some(first) = l.first() else {
        return cos.then_some((Wave::One, 1));
    };
    let flip = first.1.num < 0;
    let l = if flip {
        l.into_iter().map(|(k, c)| (k, c.neg())).collect()
    } else {
        l
    };
    Some(if cos {
        (Wave::Cos(l), 1)
    } else {
        (Wave::Sin(l), if flip { -1 } else { 1 })
    })
}

/// The product of two waves as a sum of (wave, coefficient).
fn wave_product(a: &Wave, b: &Wave) -> Option<Vec<(Wave, Rat)>> {
    let half = Rat::new(1, 2)?;
    let (la, lb, ca, cb) = match (a, b) {
        (Wave::One, w) | (w, Wave::One) => return Some(vec![(w.clone(), Rat::int(1))]),
        (Wave::Cos(x), Wave::Cos(y)) => (x, y, true, true),
        (Wave::Cos(x), Wave::Sin(y)) => (x, y, true, false),
        (Wave::Sin(x), Wave::Cos(y)) => (x, y, false, true),
        (Wave::Sin(x), Wave::Sin(y)) => (x, y, false, false),
    };
    let (diff, sum) = (combine(la, lb, -1)?, combine(la, lb, 1)?);
    // (cos?, argument, coefficient) of the two waves of the identity.
    let parts: [(bool, Linear, i128); 2] = match (ca, cb) {
        (true, true) => [(true, diff, 1), (true, sum, 1)],
        (false, false) => [(true, diff, 1), (true, sum, -1)],
        (false, true) => [(false, sum, 1), (false, diff, 1)],
        (true, false) => [(false, sum, 1), (false, diff, -1)],
    };
    let mut out = vec![];
    for (cos, l, s) in parts {
        if let Some((w, sign)) = canonical(cos, l) {
            out.push((w, half.mul(Rat::int(s * sign))?));
        }
    }
    Some(out)
}

fn mono_mul(a: &Mono, b: &Mono) -> Mono {
    let mut out: BTreeMap<Base, i32> = a.iter().cloned().collect();
    for (k, e) in b {
        *out.entry(k.clone()).or_insert(0) += e;
    }
    out.into_iter().filter(|(_, e)| *e != 0).collect()
}

impl Poly {
    fn constant(c: Rat) -> Poly {
        let mut p = Poly::default();
        if !c.is_zero() {
            p.terms.insert((vec![], Wave::One), c);
        }
        p
    }

    fn base(b: Base) -> Poly {
        let mut p = Poly::default();
        p.terms.insert((vec![(b, 1)], Wave::One), Rat::int(1));
        p
    }

    fn add_term(&mut self, key: (Mono, Wave), c: Rat) -> Option<()> {
        let sum = match self.terms.get(&key) {
            Some(old) => old.add(c)?,
            None => c,
        };
        if sum.is_zero() {
            self.terms.remove(&key);
        } else {
            self.terms.insert(key, sum);
        }
        (self.terms.len() <= MAX_TERMS).then_some(())
    }

    fn merge_tables(&mut self, o: &Poly) {
        self.rewrites += o.rewrites;
        for (k, e) in &o.opaque {
            self.opaque.entry(k.clone()).or_insert_with(|| e.clone());
        }
    }

    fn add(mut self, o: Poly) -> Option<Poly> {
        self.merge_tables(&o);
        for (k, c) in o.terms {
            self.add_term(k, c)?;
        }
        Some(self)
    }

    fn scale(mut self, c: Rat) -> Option<Poly> {
        for v in self.terms.values_mut() {
            *v = v.mul(c)?;
        }
        self.terms.retain(|_, v| !v.is_zero());
        Some(self)
    }

    fn mul(&self, o: &Poly) -> Option<Poly> {
        if self.terms.len().saturating_mul(o.terms.len()) > 16 * MAX_TERMS {
            return None;
        }
        let mut out = Poly::default();
        out.merge_tables(self);
        out.merge_tables(o);
        for ((ma, wa), ca) in &self.terms {
            for ((mb, wb), cb) in &o.terms {
                let m = mono_mul(ma, mb);
                let c = ca.mul(*cb)?;
                if *wa != Wave::One && *wb != Wave::One {
                    out.rewrites += 1;
                }
                for (w, cw) in wave_product(wa, wb)? {
                    out.add_term((m.clone(), w), c.mul(cw)?)?;
                }
            }
        }
        Some(out)
    }

    fn pow(&self, n: u32) -> Option<Poly> {
        let mut acc = Poly::constant(Rat::int(1));
        acc.merge_tables(self);
        for _ in 0..n {
            acc = acc.mul(self)?;
        }
        Some(acc)
    }

    /// 1/p where p is one term without a wave (a monomial times a rational); None otherwise.
    fn reciprocal(&self) -> Option<Poly> {
        let [((m, Wave::One), c)] = self.terms.iter().collect::<Vec<_>>()[..] else {
            return None;
        };
        let mut p = Poly::default();
        p.merge_tables(self);
        p.terms.insert(
            (m.iter().map(|(b, e)| (b.clone(), -e)).collect(), Wave::One),
            c.inverse()?,
        );
        Some(p)
    }

    fn opaque_of(e: &Expr, power: i32) -> Poly {
        let key = e.to_symbolica();
        let mut p = Poly::default();
        p.opaque.insert(key.clone(), e.clone());
        p.terms
            .insert((vec![(Base::Opaque(key), power)], Wave::One), Rat::int(1));
        p
    }

    /// Back to an expression: a sum of coefficient * monomial * wave, in the form's order.
    pub fn to_expr(&self) -> Expr {
        let terms: Vec<Expr> = self
            .terms
            .iter()
            .map(|((m, w), c)| {
                let mut f = vec![];
                if *c != Rat::int(1) || (m.is_empty() && *w == Wave::One) {
                    f.push(c.to_expr());
                }
                for (b, e) in m {
                    let x = match b {
                        Base::Sym(k) => Expr::Sym(*k),
                        Base::Opaque(key) => self.opaque[key].clone(),
                    };
                    f.push(if *e == 1 {
                        x
                    } else {
                        Expr::Pow(Box::new(x), Box::new(Expr::int(*e as i64)))
                    });
                }
                match w {
                    Wave::One => {}
                    Wave::Cos(l) => f.push(Expr::Call(Func::Cos, Box::new(linear_expr(l)))),
                    Wave::Sin(l) => f.push(Expr::Call(Func::Sin, Box::new(linear_expr(l)))),
                }
                if f.len() == 1 {
                    f.pop().unwrap_or(Expr::int(1))
                } else {
                    Expr::Mul(f)
                }
            })
            .collect();
        match terms.len() {
            0 => Expr::int(0),
            1 => terms.into_iter().next().unwrap_or(Expr::int(0)),
            _ => Expr::Add(terms),
        }
    }
}

fn linear_expr(l: &Linear) -> Expr {
    let terms: Vec<Expr> = l
        .iter()
        .map(|(k, c)| {
            if *c == Rat::int(1) {
                Expr::Sym(*k)
            } else if *c == Rat::int(-1) {
                Expr::Neg(Box::new(Expr::Sym(*k)))
            } else {
                Expr::Mul(vec![c.to_expr(), Expr::Sym(*k)])
            }
        })
        .collect();
    if terms.len() == 1 {
        terms.into_iter().next().unwrap_or(Expr::int(0))
    } else {
        Expr::Add(terms)
    }
}

/// The argument as a linear combination of symbols with rational coefficients and no constant term, if it is one.
fn linear(e: &Expr) -> Option<Linear> {
    let p = normal_form(e)?;
    let mut out = vec![];
    for ((m, w), c) in &p.terms {
        match (&m[..], w) {
            ([(Base::Sym(k), 1)], Wave::One) => out.push((*k, *c)),
            _ => return None,
        }
    }
    Some(out)
}

fn integer(e: &Expr) -> Option<i32> {
    let v = e.constant_value()?;
    (v == v.round() && v.abs() <= 64.0).then_some(v as i32)
}

/// The normal form of an expression, or None where it cannot be represented exactly (see the module documentation).
pub fn normal_form(e: &Expr) -> Option<Poly> {
    match e {
        Expr::Num(_, text) => Some(Poly::constant(Rat::parse(text)?)),
        Expr::Sym(k) => Some(Poly::base(Base::Sym(*k))),
        Expr::Add(ts) => ts
            .iter()
            .try_fold(Poly::default(), |acc, t| acc.add(normal_form(t)?)),
        Expr::Mul(ts) => ts.iter().try_fold(Poly::constant(Rat::int(1)), |acc, t| {
            acc.mul(&normal_form(t)?)
        }),
        Expr::Neg(a) => normal_form(a)?.scale(Rat::int(-1)),
        Expr::Div(a, b) => {
            let den = normal_form(b)?;
            let inv = den.reciprocal().unwrap_or_else(|| Poly::opaque_of(b, -1));
            normal_form(a)?.mul(&inv)
        }
        Expr::Pow(a, b) => match integer(b) {
            Some(n) if n >= 0 => normal_form(a)?.pow(n as u32),
            Some(n) => {
                let base = normal_form(a)?;
                match base.reciprocal() {
                    Some(inv) => inv.pow((-n) as u32),
                    None => Some(Poly::opaque_of(a, n)),
                }
            }
            None => Some(Poly::opaque_of(e, 1)),
        },
        Expr::Call(f @ (Func::Sin | Func::Cos), a) => match linear(a) {
            Some(l) => {
                let mut p = Poly::default();
                if let Some((w, sign)) = canonical(*f == Func::Cos, l) {
                    p.terms.insert((vec![], w), Rat::int(sign));
                }
                Some(p)
            }
            None => Some(Poly::opaque_of(e, 1)),
        },
        Expr::Call(..) => Some(Poly::opaque_of(e, 1)),
    }
}

/// The normal form as an expression, when it applied at least one product-to-sum identity (else None: the expression has no product or
/// power of sines and cosines, and is left as written).
pub fn rewrite(e: &Expr) -> Option<Expr> {
    let p = normal_form(e)?;
    (p.rewrites > 0).then(|| p.to_expr())
}

/// The expression with the argument of every sine and cosine of a linear combination collected and its sign made canonical
/// (cos(-(q1 + q2) + q1 + q2 + q3) = cos(q3), sin(b - a) = -sin(a - b)), nothing else expanded: symbolica leaves such arguments as written.
pub fn arguments(e: &Expr) -> Expr {
    match e {
        Expr::Call(f @ (Func::Sin | Func::Cos), a) => match linear(a) {
            Some(l) => match canonical(*f == Func::Cos, l) {
                Some((Wave::One, _)) => Expr::int(1),
                Some((Wave::Cos(l), _)) => Expr::Call(Func::Cos, Box::new(linear_expr(&l))),
                Some((Wave::Sin(l), sign)) => {
                    let s = Expr::Call(Func::Sin, Box::new(linear_expr(&l)));
                    if sign < 0 {
                        Expr::Neg(Box::new(s))
                    } else {
                        s
                    }
                }
                None => Expr::int(0),
            },
            None => Expr::Call(*f, Box::new(arguments(a))),
        },
        Expr::Num(..) | Expr::Sym(_) => e.clone(),
        Expr::Add(ts) => Expr::Add(ts.iter().map(arguments).collect()),
        Expr::Mul(ts) => Expr::Mul(ts.iter().map(arguments).collect()),
        Expr::Neg(a) => Expr::Neg(Box::new(arguments(a))),
        Expr::Call(f, a) => Expr::Call(*f, Box::new(arguments(a))),
        Expr::Div(a, b) => Expr::Div(Box::new(arguments(a)), Box::new(arguments(b))),
        Expr::Pow(a, b) => Expr::Pow(Box::new(arguments(a)), Box::new(arguments(b))),
    }
}

/// The mass matrix of a kinetic energy T = q'^T M q' / 2 read off its normal form: M_jj is twice the coefficient of q'_j^2, M_jk that of
/// q'_j q'_k. None when T has a term of another degree in the velocities, a velocity inside a wave or an opaque factor, or no product of waves
/// (then the form changes nothing and the caller differentiates T as written).
pub fn mass_matrix(t: &Expr, velocities: &[SymId]) -> Option<Vec<Vec<Expr>>> {
    let p = normal_form(t)?;
    if p.rewrites == 0 {
        return None;
    }
    quadratic_form(&p, velocities)
}

/// M of T = q'^T M q' / 2 given in normal form (see [`mass_matrix`]).
pub fn quadratic_form(p: &Poly, velocities: &[SymId]) -> Option<Vec<Vec<Expr>>> {
    let n = velocities.len();
    let mut entries: Vec<Vec<Poly>> = vec![vec![Poly::default(); n]; n];
    let index = |b: &Base| match b {
        Base::Sym(k) => velocities.iter().position(|v| v == k),
        Base::Opaque(_) => None,
    };
    for key in p.opaque.values() {
        let mut used = vec![];
        key.symbols(&mut used);
        if used.iter().any(|k| velocities.contains(k)) {
            return None;
        }
    }
    for ((m, w), c) in &p.terms {
        if let Wave::Cos(l) | Wave::Sin(l) = w {
            if l.iter().any(|(k, _)| velocities.contains(k)) {
                return None;
            }
        }
        let mut rest = vec![];
        let mut vel = vec![];
        for (b, e) in m {
            match index(b) {
                Some(i) => vel.push((i, *e)),
                None => rest.push((b.clone(), *e)),
            }
        }
        let (j, k, factor) = match vel[..] {
            [(j, 2)] => (j, j, Rat::int(2)),
            [(j, 1), (k, 1)] => (j, k, Rat::int(1)),
            _ => return None,
        };
        let mut one = Poly::default();
        one.terms.insert((rest, w.clone()), c.mul(factor)?);
        let e = std::mem::take(&mut entries[j][k]).add(one)?;
        entries[j][k] = e;
    }
    let mut mass = vec![vec![Expr::int(0); n]; n];
    for j in 0..n {
        for k in j..n {
            let mut e = std::mem::take(&mut entries[j][k]);
            e.opaque = p.opaque.clone();
            let x = e.to_expr();
            mass[j][k] = x.clone();
            mass[k][j] = x;
        }
    }
    Some(mass)
}
