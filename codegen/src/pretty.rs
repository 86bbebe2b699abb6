//! Human-readable printing of expressions with the spec's names, for documentation and reports.

use crate::expr::Expr;
use crate::model::Symbol;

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

fn prec(e: &Expr) -> u8 {
    match e {
        Expr::Add(_) => 1,
        Expr::Mul(_) | Expr::Div(..) => 2,
        Expr::Neg(_) => 3,
        Expr::Num(v, _) if *v < 0.0 => 3,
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
        Expr::Num(v, exact) => {
            if exact.contains('/') || exact.len() > 12 {
                s.push_str(&format!("{v}"));
            } else {
                s.push_str(exact);
            }
        }
        Expr::Sym(k) => match syms.get(*k) {
            Some(sym) => s.push_str(&sym.name),
            None if *k == usize::MAX => s.push('e'),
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
            write(a, syms, 3, s);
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
