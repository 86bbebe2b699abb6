//! The expression parser: spec strings (with their located errors) and symbolica's printed output into [`Expr`] trees, rationals kept exact.

use super::*;

/// A parse failure at a byte offset of the parsed text.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    pub offset: usize,
    pub kind: ParseErrorKind,
}

/// What went wrong while parsing.
#[derive(Debug, Clone, PartialEq)]
pub enum ParseErrorKind {
    Syntax(String),
    UnknownSymbol(String),
    /// A function that is not in the spec's list, or one symbolica could not differentiate (`der(...)`).
    UnknownFunction(String),
}

/// Parses an expression; `lookup` maps a name to its symbol number.
/// With `symbolica_output` set, the dialect of symbolica's printer is accepted too (the constant `𝑒`, negative exponents such as `x^-2`, `sec`).
pub fn parse(
    text: &str,
    lookup: &dyn Fn(&str) -> Option<SymId>,
    symbolica_output: bool,
) -> Result<Expr, ParseError> {
    if !symbolica_output && text.len() > MAX_TEXT {
        return Err(ParseError {
            offset: 0,
            kind: ParseErrorKind::Syntax(format!(
                "expression is {} bytes long, more than the limit of {MAX_TEXT}",
                text.len()
            )),
        });
    }
    let toks = tokenize(text, symbolica_output)?;
    let mut p = Parser {
        toks,
        pos: 0,
        lookup,
        sym_out: symbolica_output,
        len: text.len(),
        depth: 0,
        max_depth: if symbolica_output {
            MAX_NESTING_SYMBOLICA
        } else {
            MAX_NESTING
        },
    };
    let e = p.expr()?;
    if p.pos < p.toks.len() {
        return Err(p.err_here("unexpected token"));
    }
    Ok(e)
}

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Tok {
    Num(f64, String),
    Ident(String),
    Op(char),
}

/// Splits into tokens. Spec literals must be finite f64 numbers; symbolica's exact integers may exceed f64 and are checked by the caller ([`crate::symbolic::cas`]).
pub(super) fn tokenize(
    text: &str,
    symbolica_output: bool,
) -> Result<Vec<(Tok, usize)>, ParseError> {
    let mut toks = Vec::new();
    let chars: Vec<(usize, char)> = text.char_indices().collect();
    let mut i = 0;
    while i < chars.len() {
        let (off, c) = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|(_, d)| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].1.is_ascii_digit() || chars[i].1 == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i].1 == 'e' || chars[i].1 == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j].1 == '+' || chars[j].1 == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].1.is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].1.is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let end = chars.get(i).map_or(text.len(), |c| c.0);
            let lit = &text[off..end];
            let (v, exact) = decimal_to_rational(lit).ok_or(ParseError {
                offset: chars[start].0,
                kind: ParseErrorKind::Syntax(format!("invalid number `{lit}`")),
            })?;
            if !symbolica_output && (!v.is_finite() || (v == 0.0 && exact != "0")) {
                return Err(ParseError {
                    offset: chars[start].0,
                    kind: ParseErrorKind::Syntax(format!(
                        "number `{lit}` is outside the range of f64"
                    )),
                });
            }
            toks.push((Tok::Num(v, exact), off));
        } else if c.is_alphabetic() || c == '_' {
            let start = off;
            while i < chars.len() && (chars[i].1.is_alphanumeric() || chars[i].1 == '_') {
                i += 1;
            }
            let end = chars.get(i).map_or(text.len(), |c| c.0);
            toks.push((Tok::Ident(text[start..end].to_string()), off));
        } else if "+-*/^(),".contains(c) {
            toks.push((Tok::Op(c), off));
            i += 1;
        } else {
            return Err(ParseError {
                offset: off,
                kind: ParseErrorKind::Syntax(format!("unexpected character `{c}`")),
            });
        }
    }
    Ok(toks)
}

/// Converts a decimal literal to its value and an exact rational text, so symbolica computes with exact numbers.
pub(super) fn decimal_to_rational(lit: &str) -> Option<(f64, String)> {
    let v: f64 = lit.parse().ok()?;
    let lower = lit.to_ascii_lowercase();
    let (mant, exp) = match lower.split_once('e') {
        Some((m, e)) => (m.to_string(), e.parse::<i64>().ok()?),
        None => (lower.clone(), 0),
    };
    let (int_part, frac_part) = match mant.split_once('.') {
        Some((a, b)) => (a.to_string(), b.to_string()),
        None => (mant.clone(), String::new()),
    };
    if int_part.contains('.') || frac_part.contains('.') {
        return None;
    }
    let mut digits = format!("{int_part}{frac_part}");
    let mut scale = exp - frac_part.len() as i64;
    let trimmed = digits.trim_start_matches('0');
    digits = if trimmed.is_empty() {
        "0".into()
    } else {
        trimmed.into()
    };
    if digits == "0" {
        return Some((0.0, "0".into()));
    }
    if scale.abs() > 400 {
        return None;
    }
    let text = if scale >= 0 {
        while scale > 0 {
            digits.push('0');
            scale -= 1;
        }
        digits
    } else {
        format!("{digits}/1{}", "0".repeat((-scale) as usize))
    };
    Some((v, text))
}

pub(super) struct Parser<'a> {
    pub(super) toks: Vec<(Tok, usize)>,
    pub(super) pos: usize,
    pub(super) lookup: &'a dyn Fn(&str) -> Option<SymId>,
    pub(super) sym_out: bool,
    pub(super) len: usize,
    /// Current nesting (parentheses, calls, signs, exponents, divisions): bounded, so no input overflows the stack.
    pub(super) depth: usize,
    pub(super) max_depth: usize,
}

impl Parser<'_> {
    /// Enters one nesting level at the current token; fails there past the limit.
    pub(super) fn enter(&mut self) -> Result<(), ParseError> {
        self.depth += 1;
        if self.depth > self.max_depth {
            let offset = self.toks.get(self.pos).map_or(self.len, |t| t.1);
            return Err(ParseError {
                offset,
                kind: ParseErrorKind::Syntax(format!(
                    "expression nested too deeply (more than {} levels of parentheses, calls, signs, exponents or divisions)",
                    self.max_depth
                )),
            });
        }
        Ok(())
    }

    pub(super) fn err_here(&self, msg: &str) -> ParseError {
        let offset = self.toks.get(self.pos).map_or(self.len, |t| t.1);
        let found = match self.toks.get(self.pos) {
            Some((Tok::Num(_, s), _)) => format!(" `{s}`"),
            Some((Tok::Ident(s), _)) => format!(" `{s}`"),
            Some((Tok::Op(c), _)) => format!(" `{c}`"),
            None => " end of expression".into(),
        };
        ParseError {
            offset,
            kind: ParseErrorKind::Syntax(format!(
                "{msg}{}",
                if msg.starts_with("expected") {
                    format!(", found{found}")
                } else {
                    format!(":{found}")
                }
            )),
        }
    }

    pub(super) fn peek_op(&self, c: char) -> bool {
        matches!(self.toks.get(self.pos), Some((Tok::Op(d), _)) if *d == c)
    }

    pub(super) fn expect(&mut self, c: char) -> Result<(), ParseError> {
        if self.peek_op(c) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.err_here(&format!("expected `{c}`")))
        }
    }

    pub(super) fn expr(&mut self) -> Result<Expr, ParseError> {
        let mut terms = vec![self.term()?];
        loop {
            if self.peek_op('+') {
                self.pos += 1;
                terms.push(self.term()?);
            } else if self.peek_op('-') {
                self.pos += 1;
                terms.push(Expr::Neg(Box::new(self.term()?)));
            } else {
                break;
            }
        }
        Ok(if terms.len() == 1 {
            terms.pop().unwrap_or(Expr::int(0))
        } else {
            Expr::Add(terms)
        })
    }

    pub(super) fn term(&mut self) -> Result<Expr, ParseError> {
        let mut divisions = 0;
        let mut acc = self.unary()?;
        loop {
            if self.peek_op('*') {
                self.pos += 1;
                let rhs = self.unary()?;
                acc = match acc {
                    Expr::Mul(mut v) => {
                        v.push(rhs);
                        Expr::Mul(v)
                    }
                    other => Expr::Mul(vec![other, rhs]),
                };
            } else if self.peek_op('/') {
                // Each division nests the quotient so far one level deeper; the levels are released when the term ends.
                self.enter()?;
                divisions += 1;
                self.pos += 1;
                let rhs = self.unary()?;
                acc = Expr::Div(Box::new(acc), Box::new(rhs));
            } else {
                break;
            }
        }
        self.depth -= divisions;
        Ok(acc)
    }

    pub(super) fn unary(&mut self) -> Result<Expr, ParseError> {
        if self.peek_op('-') || self.peek_op('+') {
            let neg = self.peek_op('-');
            self.enter()?;
            self.pos += 1;
            let e = self.unary()?;
            self.depth -= 1;
            return Ok(if neg { Expr::Neg(Box::new(e)) } else { e });
        }
        self.power()
    }

    pub(super) fn power(&mut self) -> Result<Expr, ParseError> {
        let base = self.atom()?;
        if self.peek_op('^') {
            self.pos += 1;
            self.enter()?;
            // Right-associative; symbolica prints negative exponents without parentheses (x^-2).
            let exp = if self.sym_out && self.peek_op('-') {
                self.pos += 1;
                Expr::Neg(Box::new(self.power()?))
            } else {
                self.unary_power()?
            };
            self.depth -= 1;
            return Ok(match base {
                Base::Euler => Expr::Call(Func::Exp, Box::new(exp)),
                Base::Expr(b) => Expr::Pow(Box::new(b), Box::new(exp)),
            });
        }
        Ok(match base {
            Base::Euler => Expr::Call(Func::Exp, Box::new(Expr::int(1))),
            Base::Expr(b) => b,
        })
    }

    pub(super) fn unary_power(&mut self) -> Result<Expr, ParseError> {
        if self.peek_op('-') {
            self.enter()?;
            self.pos += 1;
            let e = self.unary_power()?;
            self.depth -= 1;
            return Ok(Expr::Neg(Box::new(e)));
        }
        self.power()
    }

    pub(super) fn atom(&mut self) -> Result<Base, ParseError> {
        let Some((tok, off)) = self.toks.get(self.pos).cloned() else {
            return Err(self.err_here("expected an expression"));
        };
        match tok {
            Tok::Num(v, exact) => {
                self.pos += 1;
                Ok(Base::Expr(Expr::Num(v, exact)))
            }
            Tok::Op('(') => {
                self.enter()?;
                self.pos += 1;
                let e = self.expr()?;
                self.expect(')')?;
                self.depth -= 1;
                Ok(Base::Expr(e))
            }
            Tok::Ident(name) => {
                self.pos += 1;
                if self.peek_op('(') {
                    self.enter()?;
                    self.pos += 1;
                    let func = if self.sym_out && name == "sec" {
                        None
                    } else {
                        Func::from_name(&name)
                    };
                    let arg = self.expr()?;
                    if !self.peek_op(')') {
                        if self.peek_op(',') {
                            return Err(ParseError {
                                offset: off,
                                kind: ParseErrorKind::UnknownFunction(name),
                            });
                        }
                        return Err(self.err_here("expected `)`"));
                    }
                    self.pos += 1;
                    self.depth -= 1;
                    if self.sym_out && name == "sec" {
                        return Ok(Base::Expr(Expr::Div(
                            Box::new(Expr::int(1)),
                            Box::new(Expr::Call(Func::Cos, Box::new(arg))),
                        )));
                    }
                    match func {
                        Some(f) => Ok(Base::Expr(Expr::Call(f, Box::new(arg)))),
                        None => Err(ParseError {
                            offset: off,
                            kind: ParseErrorKind::UnknownFunction(name),
                        }),
                    }
                } else if self.sym_out && name == "𝑒" {
                    Ok(Base::Euler)
                } else {
                    match (self.lookup)(&name) {
                        Some(k) => Ok(Base::Expr(Expr::Sym(k))),
                        None => Err(ParseError {
                            offset: off,
                            kind: ParseErrorKind::UnknownSymbol(name),
                        }),
                    }
                }
            }
            Tok::Op(_) => Err(self.err_here("expected an expression")),
        }
    }
}

/// What an atom of the grammar parses to: Euler's number (symbolica prints exp(x) as 𝑒^x) only makes sense as a power's base, so it is kept apart until the power is built.
pub(super) enum Base {
    Euler,
    Expr(Expr),
}
