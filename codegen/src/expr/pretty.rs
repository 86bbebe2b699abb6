//! Human-readable printing of expressions with the spec's names, for documentation and reports.

use crate::expr::Expr;
use crate::expr::Symbol;

/// Prints `e` with spec names; returns the text cut at about `max` characters (with `...`).
pub fn pretty(e: &Expr, syms: &[Symbol], max: usize) -> String {
    let mut s = String::new();
    write(e, syms, 0, &mut s);
    if s.len() > max {
        let cut = s.char_indices().nth(max).map_or(s.len(), |c| c.0);
        s.truncate(cut);
        s.push_str("...");
    }
    s
}

/// Printed length without truncation.
pub fn full(e: &Expr, syms: &[Symbol]) -> String {
    let mut s = String::new();
    write(e, syms, 0, &mut s);
    s
}

/// Prints so that [`crate::expr::parse`] gives back exactly `e` for every tree the parser produces (parse(exact(e)) == e, tested by a property test):
/// unlike the documentation form, nested sums and products and negated quotients keep their parentheses (`-(a/b)`, `a*(b*c)`).
pub fn exact(e: &Expr, syms: &[Symbol]) -> String {
    let mut s = String::new();
    write_exact(e, syms, 0, &mut s);
    s
}

fn write_exact(e: &Expr, syms: &[Symbol], min: u8, s: &mut String) {
    let p = prec(e);
    if p < min {
        s.push('(');
    }
    match e {
        // The parser keeps a literal as digits over a power of ten ("250/1000" for 0.250): digits e-k reads back to exactly that.
        Expr::Num(v, exact) => match exact.split_once("/1") {
            Some((digits, zeros)) => s.push_str(&format!("{digits}e-{}", zeros.len())),
            None if exact.bytes().all(|b| b.is_ascii_digit()) => s.push_str(exact),
            None => s.push_str(&format!("{v:e}")),
        },
        Expr::Add(ts) => {
            for (i, t) in ts.iter().enumerate() {
                match t {
                    Expr::Neg(inner) if i > 0 => {
                        s.push_str(" - ");
                        write_exact(inner, syms, 2, s);
                    }
                    _ => {
                        if i > 0 {
                            s.push_str(" + ");
                        }
                        write_exact(t, syms, 2, s);
                    }
                }
            }
        }
        Expr::Mul(ts) => {
            for (i, t) in ts.iter().enumerate() {
                if i > 0 {
                    s.push('*');
                }
                write_exact(t, syms, if i == 0 { 2 } else { 3 }, s);
            }
        }
        Expr::Div(a, b) => {
            write_exact(a, syms, 2, s);
            s.push('/');
            write_exact(b, syms, 3, s);
        }
        Expr::Neg(a) => {
            s.push('-');
            write_exact(a, syms, 3, s);
        }
        Expr::Pow(a, b) => {
            write_exact(a, syms, 5, s);
            s.push('^');
            write_exact(b, syms, 5, s);
        }
        Expr::Call(f, a) => {
            s.push_str(if matches!(f, crate::expr::Func::Log) {
                "log"
            } else {
                f.name()
            });
            s.push('(');
            write_exact(a, syms, 0, s);
            s.push(')');
        }
        Expr::Sym(_) => write(e, syms, 0, s),
    }
    if p < min {
        s.push(')');
    }
}

/// An exact rational p/q whose denominator is not a power of ten (1/3, -5/24: the trigonometric normal form's coefficients), printed as
/// written; a decimal literal is kept by the parser as digits over a power of ten ("250/1000") and printed as the decimal.
fn fraction(exact: &str) -> bool {
    exact.split_once('/').is_some_and(|(n, d)| {
        n.trim_start_matches('-')
            .bytes()
            .all(|b| b.is_ascii_digit())
            && d.bytes().all(|b| b.is_ascii_digit())
            && !(d.starts_with('1') && d.bytes().skip(1).all(|b| b == b'0'))
    })
}

fn prec(e: &Expr) -> u8 {
    match e {
        Expr::Add(_) => 1,
        Expr::Mul(_) | Expr::Div(..) => 2,
        Expr::Neg(_) => 3,
        Expr::Num(v, _) if *v < 0.0 => 3,
        Expr::Num(_, exact) if fraction(exact) => 2,
        Expr::Pow(..) => 4,
        _ => 5,
    }
}

fn write(e: &Expr, syms: &[Symbol], min: u8, s: &mut String) {
    let p = prec(e);
    if p < min {
        s.push('(');
    }
    match e {
        Expr::Num(_, exact) if fraction(exact) => s.push_str(exact),
        Expr::Num(v, exact) => {
            if exact.contains('/') || exact.len() > 12 {
                s.push_str(&format!("{v}"));
            } else {
                s.push_str(exact);
            }
        }
        Expr::Sym(k) => match syms.get(k.index()) {
            Some(sym) => s.push_str(&sym.name),
            None => s.push_str(&format!("v{k}")),
        },
        Expr::Add(ts) => {
            for (i, t) in ts.iter().enumerate() {
                match t {
                    Expr::Neg(inner) if i > 0 => {
                        s.push_str(" - ");
                        write(inner, syms, 2, s);
                    }
                    _ => {
                        if i > 0 {
                            s.push_str(" + ");
                        }
                        write(t, syms, 1, s);
                    }
                }
            }
        }
        Expr::Mul(ts) => {
            for (i, t) in ts.iter().enumerate() {
                if i > 0 {
                    s.push('*');
                }
                write(t, syms, 2, s);
            }
        }
        Expr::Div(a, b) => {
            write(a, syms, 2, s);
            s.push('/');
            write(b, syms, 3, s);
        }
        Expr::Neg(a) => {
            s.push('-');
            // -a*b reads as -(a*b) either way; only sums need parentheses.
            write(a, syms, 2, s);
        }
        Expr::Pow(a, b) => {
            write(a, syms, 5, s);
            s.push('^');
            write(b, syms, 5, s);
        }
        Expr::Call(f, a) => {
            s.push_str(if matches!(f, crate::expr::Func::Log) {
                "log"
            } else {
                f.name()
            });
            s.push('(');
            write(a, syms, 0, s);
            s.push(')');
        }
    }
    if p < min {
        s.push(')');
    }
}

/// The same expression with the terms of every sum and the factors of every product in a canonical (textual) order and signs pulled out of products,
/// so documentation does not depend on the order symbolica happened to print in (`-4*m1` at the start of a sum and `- 4*m1` inside it read alike).
pub fn canonical(e: &Expr, syms: &[Symbol]) -> Expr {
    let key = |t: &Expr| {
        let s = full(t, syms);
        (s.trim_start_matches('-').to_string(), s)
    };
    match e {
        Expr::Num(v, text) if *v < 0.0 => Expr::Neg(Box::new(Expr::Num(
            -v,
            text.trim_start_matches('-').to_string(),
        ))),
        Expr::Add(ts) => {
            let mut v: Vec<Expr> = ts.iter().map(|t| canonical(t, syms)).collect();
            v.sort_by_key(|t| key(t));
            Expr::Add(v)
        }
        Expr::Mul(ts) => {
            let mut negative = false;
            let mut v = vec![];
            for t in ts {
                match canonical(t, syms) {
                    Expr::Neg(inner) => {
                        negative = !negative;
                        v.push(*inner)
                    }
                    other => v.push(other),
                }
            }
            v.sort_by_key(|t| key(t));
            let m = Expr::Mul(v);
            if negative {
                Expr::Neg(Box::new(m))
            } else {
                m
            }
        }
        Expr::Neg(a) => match canonical(a, syms) {
            Expr::Neg(inner) => *inner,
            other => Expr::Neg(Box::new(other)),
        },
        Expr::Div(a, b) => {
            let (mut negative, mut parts) = (false, vec![]);
            for x in [a, b] {
                match canonical(x, syms) {
                    Expr::Neg(inner) => {
                        negative = !negative;
                        parts.push(*inner)
                    }
                    other => parts.push(other),
                }
            }
            let d = parts.pop().unwrap_or_else(|| Expr::int(1));
            let n = parts.pop().unwrap_or_else(|| Expr::int(1));
            let q = Expr::Div(Box::new(n), Box::new(d));
            if negative {
                Expr::Neg(Box::new(q))
            } else {
                q
            }
        }
        Expr::Pow(a, b) => Expr::Pow(Box::new(canonical(a, syms)), Box::new(canonical(b, syms))),
        Expr::Call(f, a) => Expr::Call(*f, Box::new(canonical(a, syms))),
        other => other.clone(),
    }
}
