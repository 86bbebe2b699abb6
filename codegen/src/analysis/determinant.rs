//! How a factored determinant reads for people (the report, the generated documentation): det beta itself, its singular set (where a
//! vanishing factor of the numerator makes the law singular) and where it is undefined (a factor of the denominator vanishes), each
//! shortened to a line width for text, or whole for JSON.

use crate::expr::{pretty, Expr, Symbol};
use crate::symbolic::derive::Det;

/// The singular set of a determinant in words.
pub fn singular_set(det: &Det, syms: &[Symbol]) -> String {
    singular_set_width(det, syms, 120)
}

/// [`singular_set`] with each factor printed whole (for JSON, which must not be shortened).
pub(crate) fn singular_set_full(det: &Det, syms: &[Symbol]) -> String {
    singular_set_width(det, syms, usize::MAX)
}

fn singular_set_width(det: &Det, syms: &[Symbol], width: usize) -> String {
    let parts: Vec<String> = det
        .singular_factors()
        .map(|f| format!("{} = 0", pretty::pretty(&f.expr, syms, width)))
        .collect();
    if parts.is_empty() {
        "never singular (no state-dependent factor of det beta with positive exponent can vanish; parameter factors must be nonzero)".into()
    } else {
        parts.join(" or ")
    }
}

/// Where det beta is undefined (a state-dependent factor of its denominator vanishes), or the empty string when nowhere.
pub fn undefined_where(det: &Det, syms: &[Symbol]) -> String {
    undefined_where_width(det, syms, 120)
}

/// [`undefined_where`] with each factor printed whole (for JSON).
pub(crate) fn undefined_where_full(det: &Det, syms: &[Symbol]) -> String {
    undefined_where_width(det, syms, usize::MAX)
}

fn undefined_where_width(det: &Det, syms: &[Symbol], width: usize) -> String {
    det.undefined_factors()
        .map(|f| format!("{} = 0", pretty::pretty(&f.expr, syms, width)))
        .collect::<Vec<_>>()
        .join(" or ")
}

/// Factored determinant as people write it: the coefficient (left out when 1), the numerator's factors side by side, then `/` and the denominator's,
/// e.g. `2 B r dtheta` or `-cos(theta) / (l (M + m*sin(theta)^2))`.
pub(crate) fn det_text(det: &Det, syms: &[Symbol]) -> String {
    det_text_width(det, syms, 120)
}

/// [`det_text`] with every factor printed whole (for JSON).
pub(crate) fn det_text_full(det: &Det, syms: &[Symbol]) -> String {
    det_text_width(det, syms, usize::MAX)
}

fn det_text_width(det: &Det, syms: &[Symbol], width: usize) -> String {
    let show = |e: &Expr, power: i64| {
        let t = pretty::pretty(e, syms, width);
        let t = if matches!(e, Expr::Sym(_) | Expr::Call(..)) {
            t
        } else {
            format!("({t})")
        };
        if power == 1 {
            t
        } else {
            format!("{t}^{power}")
        }
    };
    let num: Vec<String> = det
        .factors
        .iter()
        .filter(|f| f.exponent > 0)
        .map(|f| show(&f.expr, f.exponent))
        .collect();
    let den: Vec<String> = det
        .factors
        .iter()
        .filter(|f| f.exponent < 0)
        .map(|f| show(&f.expr, -f.exponent))
        .collect();
    let c = det.coefficient;
    let coef = format!("{}", c.abs());
    let mut s = String::new();
    if c < 0.0 {
        s.push('-');
    }
    let mut top = vec![];
    if c.abs() != 1.0 || num.is_empty() {
        top.push(coef);
    }
    top.extend(num);
    s.push_str(&top.join(" "));
    match den.len() {
        0 => {}
        1 => s.push_str(&format!(" / {}", den[0])),
        _ => s.push_str(&format!(" / ({})", den.join(" "))),
    }
    s
}
