//! Zero test modulo the Pythagorean identity, for the derivation's "identically zero" decisions: expansion alone does not see that
//! sin^2 + cos^2 - 1 vanishes (the quadrotor's L_g L_f^3 h needs it). Every sin, cos and tan of one argument a is rewritten through t = tan(a/2)
//! (sin a = 2t/(1+t^2), cos a = (1-t^2)/(1+t^2), tan a = 2t/(1-t^2)), distinct arguments becoming independent t's; the result is a rational function
//! of the t's and the other atoms, and it is zero exactly when symbolica's factorisation over a common denominator gives 0.
//! A zero found this way is a proof (each t stands for a real angle); a nonzero result leaves the decision to the caller.

use crate::expr::{Expr, Func, SymId};
use crate::symbolic::cas::Cas;

/// True when `e` is proved identically zero after the half-angle substitution; symbols from `first_free` on must be unused by `e`.
pub(crate) fn vanishes_by_trig(cas: &Cas, e: &Expr, first_free: usize) -> bool {
    let mut args = vec![];
    let w = half_angle(e, &mut args, first_free);
    if args.is_empty() {
        return false;
    }
    cas.atom(&w).is_ok_and(|a| cas.factor(&a).is_zero())
}

fn half_angle(e: &Expr, args: &mut Vec<Expr>, base: usize) -> Expr {
    let rec = |x: &Expr, args: &mut Vec<Expr>| Box::new(half_angle(x, args, base));
    match e {
        Expr::Call(f @ (Func::Sin | Func::Cos | Func::Tan), a) => {
            let i = match args.iter().position(|x| x == &**a) {
                Some(i) => i,
                None => {
                    args.push((**a).clone());
                    args.len() - 1
                }
            };
            let t = Expr::Sym(SymId::new(base + i));
            let t2 = Expr::Pow(Box::new(t.clone()), Box::new(Expr::int(2)));
            let one_plus = Expr::Add(vec![Expr::int(1), t2.clone()]);
            let one_minus = Expr::Add(vec![Expr::int(1), Expr::Neg(Box::new(t2))]);
            let two_t = Expr::Mul(vec![Expr::int(2), t]);
            let (num, den) = match f {
                Func::Sin => (two_t, one_plus),
                Func::Cos => (one_minus, one_plus),
                _ => (two_t, one_minus),
            };
            Expr::Div(Box::new(num), Box::new(den))
        }
        Expr::Num(..) | Expr::Sym(_) => e.clone(),
        Expr::Add(ts) => Expr::Add(ts.iter().map(|t| half_angle(t, args, base)).collect()),
        Expr::Mul(ts) => Expr::Mul(ts.iter().map(|t| half_angle(t, args, base)).collect()),
        Expr::Neg(a) => Expr::Neg(rec(a, args)),
        Expr::Call(f, a) => Expr::Call(*f, rec(a, args)),
        Expr::Div(a, b) => Expr::Div(rec(a, args), rec(b, args)),
        Expr::Pow(a, b) => Expr::Pow(rec(a, args), rec(b, args)),
    }
}
