//! The unrolled, pattern-specialised guarded solves of the C output: the elimination schedule of [`crate::lower::solve`] (the one the Rust output's
//! `lu_solveN` and `PREFIXbeta_solve` are printed from) printed as C99 statements on locals, with the same operations in the same order,
//! so each C solve makes the Rust solve's pivot decisions and returns its bits; the same refusals (anything not finite, pivot ratio below the
//! tolerance), as return codes with the ratio written out, never NaN.

use crate::lower::plan::describe;
use crate::lower::solve::{schedule, Solve, Solves, Step};
use feedlin_model::System;
use std::fmt::Write as _;

/// How the printed solve writes numbers and names: the float type, its literal suffix and the model's `NAME_` prefix.
pub(crate) struct CSolve<'a> {
    pub pre: &'a str,
    pub ft: &'a str,
    pub f32: bool,
}

impl CSolve<'_> {
    fn k(&self, v: &str) -> String {
        if self.f32 {
            format!("{v}f")
        } else {
            v.to_string()
        }
    }
    fn abs(&self) -> &'static str {
        if self.f32 {
            "fabsf"
        } else {
            "fabs"
        }
    }
    fn huge(&self) -> &'static str {
        if self.f32 {
            "HUGE_VALF"
        } else {
            "HUGE_VAL"
        }
    }
    /// `(fabs(v) < HUGE_VAL)`: 1 for a finite value, 0 for an infinity or NaN (an int, so that `&` joins the tests without branches).
    fn finite(&self, v: &str) -> String {
        format!("({}({v}) < {})", self.abs(), self.huge())
    }
}

fn a(i: usize, j: usize) -> String {
    format!("a{i}_{j}")
}

/// The C name of the solve a system's law calls ([`Solves::of`]): `NAME_PREFIXbeta_solve` (pattern-specialised), `NAME_lu_solveN`
/// (dense unrolled) or `NAME_solve_N` (the generic loop).
pub(crate) fn system_solve(pre: &str, solves: &Solves, s: System) -> String {
    match solves.of(s).expect("a solve for every planned system") {
        Solve::Pattern => format!("{pre}{}beta_solve", s.prefix()),
        Solve::Dense(n) => format!("{pre}lu_solve{n}"),
        Solve::Generic(n) => format!("{pre}solve_{n}"),
    }
}

/// True when some system's law calls the generic loop solve of size n (so the C source needs it).
pub(crate) fn needs_generic(solves: &Solves, n: usize) -> bool {
    solves.systems.iter().any(|x| x.solve == Solve::Generic(n))
}

/// Every unrolled solve the plan's laws call ([`Solves`]), once each: the dense one per size, the pattern-specialised one per system.
pub fn solves(c: &CSolve, solves: &Solves) -> String {
    let mut out = String::new();
    let mut dense_done = std::collections::BTreeSet::new();
    for x in solves.systems.iter().filter(|x| x.has_law) {
        let s = x.system;
        let n = x.pattern.len();
        match x.solve {
            Solve::Dense(n) if dense_done.insert(n) => {
                let name = format!("{}lu_solve{n}", c.pre);
                let doc = format!("Solves a u = rhs for this model's {n} x {n} decoupling matrices: row-equilibrated LU with partial pivoting, unrolled (the Rust output's lu_solve{n}, bit for bit)");
                out.push_str(&solve_fn(c, &crate::lower::solve::dense(n), &name, &doc));
            }
            Solve::Pattern => {
                let name = format!("{}{}beta_solve", c.pre, s.prefix());
                let doc = format!("Solves a u = rhs for the {}'s beta ({n} x {n}): row-equilibrated LU with partial pivoting, unrolled, with beta's structural zeros skipped (only its structurally nonzero entries are read; the Rust output's {}beta_solve, bit for bit)", describe(s), s.prefix());
                out.push_str(&solve_fn(c, &x.pattern, &name, &doc));
            }
            _ => {}
        }
    }
    out
}

/// One unrolled solve: `static int NAME(const ft *a, const ft *rhs, ft *u, ft *ratio)`, a row-major, rhs and u of length n; returns
/// `NAME_OK`, `NAME_ERR_NONFINITE` (an input or the solution not finite) or `NAME_ERR_SINGULAR` (pivot ratio below the tolerance);
/// *ratio receives the pivot ratio (0 where the inputs are not finite).
pub(crate) fn solve_fn(c: &CSolve, pat: &[Vec<bool>], name: &str, doc: &str) -> String {
    solve_fn_keeping(c, pat, name, doc, None)
}

/// [`solve_fn`], and with `keep` (the factor struct's type) the variant that also writes its factors to `lu` (see [`factor_solve`]).
fn solve_fn_keeping(
    c: &CSolve,
    pat: &[Vec<bool>],
    name: &str,
    doc: &str,
    keep: Option<&str>,
) -> String {
    let n = pat.len();
    let (ft, pre) = (c.ft, c.pre);
    let (steps, fin, touched) = schedule(pat);
    let mut b = String::new();
    let mut finite = vec![];
    // Loads: the entries the pattern allows, zeros where fill-in or a swap will write, the right-hand side as column n.
    for i in 0..n {
        for j in 0..n {
            if pat[i][j] {
                let _ = writeln!(b, "    {ft} {} = a[{}];", a(i, j), i * n + j);
                finite.push(c.finite(&a(i, j)));
            } else if touched[i][j] {
                let _ = writeln!(b, "    {ft} {} = {};", a(i, j), c.k("0.0"));
            }
        }
        let _ = writeln!(b, "    {ft} {} = rhs[{i}];", a(i, n));
        finite.push(c.finite(&a(i, n)));
    }
    let uses_swap = steps.iter().any(|s| matches!(s, Step::Swap { .. }));
    let uses_cond = steps
        .iter()
        .any(|s| matches!(s, Step::Swap { cond: true, .. }));
    let wide_row = pat.iter().any(|r| r.iter().filter(|&&z| z).count() > 1);
    let mut scratch = vec![
        format!("pmin = {}", c.huge()),
        format!("pmax = {}", c.k("0.0")),
        "d".into(),
        "r".into(),
    ];
    if uses_swap {
        scratch.push("t".into());
    }
    if wide_row {
        scratch.push("m".into());
    }
    let _ = writeln!(b, "    {ft} {};", scratch.join(", "));
    if uses_cond {
        b.push_str("    int swap;\n");
    }
    let _ = writeln!(
        b,
        "    if (!({})) {{\n        *ratio = {};\n        return {pre}ERR_NONFINITE;\n    }}",
        finite.join(" & "),
        c.k("0.0")
    );
    equilibrate(c, pat, &mut b);
    eliminate(c, &steps, n, keep.is_some(), &mut b);
    let _ = writeln!(
        b,
        "    r = pmax > {z} ? pmin / pmax : {z};\n    *ratio = r == r ? r : {z};\n    if (r < {pre}SINGULARITY_TOLERANCE) return {pre}ERR_SINGULAR;",
        z = c.k("0.0")
    );
    // Back substitution with the final pattern's upper factor.
    for i in (0..n).rev() {
        let mut e = a(i, n);
        for j in (i + 1..n).filter(|&j| fin[i][j]) {
            let _ = write!(e, " - {} * u{j}", a(i, j));
        }
        let _ = writeln!(b, "    const {ft} u{i} = ({e}) * inv{i};");
    }
    if keep.is_some() {
        b.push_str(&store_factors(c, pat, &steps, &fin));
    }
    let us: Vec<String> = (0..n).map(|i| format!("u[{i}] = u{i};")).collect();
    let _ = writeln!(b, "    {}", us.join(" "));
    let fins: Vec<String> = (0..n).map(|i| c.finite(&format!("u{i}"))).collect();
    let _ = writeln!(
        b,
        "    return ({}) ? {pre}OK : {pre}ERR_NONFINITE;",
        fins.join(" & ")
    );
    let (storage, lu) = match keep {
        Some(ty) => ("", format!(", {ty} *lu")),
        None => ("static ", String::new()),
    };
    format!(
        "/* {doc}. Returns {pre}OK, {pre}ERR_NONFINITE (an input or the solution not finite) or {pre}ERR_SINGULAR (pivot ratio below\n * {pre}SINGULARITY_TOLERANCE); *ratio receives the pivot ratio (0 when an input is not finite). */\n{storage}int {name}(const {ft} *a, const {ft} *rhs, {ft} *u, {ft} *ratio{lu}) {{\n{b}}}\n\n"
    )
}

/// Row equilibration in C: each row (and its right-hand side) times the reciprocal of its largest magnitude.
fn equilibrate(c: &CSolve, pat: &[Vec<bool>], b: &mut String) {
    let (n, ft) = (pat.len(), c.ft);
    for (i, row) in pat.iter().enumerate() {
        let cols: Vec<usize> = (0..n).filter(|&j| row[j]).collect();
        let s = format!("s{i}");
        // A structurally zero row (beta singular everywhere, which the generator rejects) is left as it is, as in the Rust output.
        let Some((&first, rest)) = cols.split_first() else {
            continue;
        };
        let _ = write!(b, "    {ft} {s} = {}({});", c.abs(), a(i, first));
        for &j in rest {
            let _ = write!(b, " m = {}({}); {s} = m > {s} ? m : {s};", c.abs(), a(i, j));
        }
        let _ = writeln!(
            b,
            "\n    {s} = {s} > {z} ? {one} / {s} : {one};",
            z = c.k("0.0"),
            one = c.k("1.0")
        );
        let scaled: Vec<String> = cols
            .iter()
            .copied()
            .chain([n])
            .map(|j| format!("{} *= {s};", a(i, j)))
            .collect();
        let _ = writeln!(b, "    {}", scaled.join(" "));
    }
}

/// Elimination in C with the right-hand side as column n; swaps are selects, as in the Rust output. With `keep`, each conditional
/// swap's decision is also stored in the factor struct.
fn eliminate(c: &CSolve, steps: &[Step], n: usize, keep: bool, b: &mut String) {
    let ft = c.ft;
    let mut kept = 0usize;
    for st in steps {
        match st {
            Step::Swap { k, i, cond, cols } => {
                let cs: Vec<usize> = cols.iter().copied().chain([n]).collect();
                if *cond {
                    let _ = write!(
                        b,
                        "    swap = {abs}({}) >= {abs}({});",
                        a(*i, *k),
                        a(*k, *k),
                        abs = c.abs()
                    );
                    if keep {
                        let _ = write!(b, " lu->sw[{kept}] = swap;");
                        kept += 1;
                    }
                    for j in cs {
                        let (x, y) = (a(*k, j), a(*i, j));
                        let _ =
                            write!(b, " t = {x}; {x} = swap ? {y} : {x}; {y} = swap ? t : {y};");
                    }
                } else {
                    b.push_str("   ");
                    for j in cs {
                        let (x, y) = (a(*k, j), a(*i, j));
                        let _ = write!(b, " t = {x}; {x} = {y}; {y} = t;");
                    }
                }
                b.push('\n');
            }
            Step::Pivot(k) => {
                let _ = writeln!(
                    b,
                    "    d = {}({kk}); pmin = d < pmin ? d : pmin; pmax = d > pmax ? d : pmax;\n    const {ft} inv{k} = {} / {kk};",
                    c.abs(),
                    c.k("1.0"),
                    kk = a(*k, *k)
                );
            }
            Step::Elim { i, k, cols } => {
                let l = format!("l{i}_{k}");
                let _ = write!(b, "    const {ft} {l} = {} * inv{k};", a(*i, *k));
                for j in cols.iter().copied().chain([n]) {
                    let _ = write!(b, " {} -= {l} * {};", a(*i, j), a(*k, j));
                }
                b.push('\n');
            }
        }
    }
}

/// Where the factors of a schedule sit in the factor struct: multipliers in schedule order, upper entries row by row.
fn factor_layout(
    n: usize,
    steps: &[Step],
    fin: &[Vec<bool>],
) -> (usize, Vec<(usize, usize)>, Vec<(usize, usize)>) {
    let swaps = steps
        .iter()
        .filter(|s| matches!(s, Step::Swap { cond: true, .. }))
        .count();
    let muls = steps
        .iter()
        .filter_map(|s| match s {
            Step::Elim { i, k, .. } => Some((*i, *k)),
            _ => None,
        })
        .collect();
    let uppers = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| fin[i][j])
        .collect();
    (swaps, muls, uppers)
}

/// The statements writing the fused solve's factors into `lu` (scales, multipliers, upper entries, pivot reciprocals; the swaps are written where decided).
fn store_factors(c: &CSolve, pat: &[Vec<bool>], steps: &[Step], fin: &[Vec<bool>]) -> String {
    let n = pat.len();
    let (_, muls, uppers) = factor_layout(n, steps, fin);
    let mut b = String::from("   ");
    for (i, row) in pat.iter().enumerate() {
        let s = if row.iter().any(|&z| z) {
            format!("s{i}")
        } else {
            c.k("1.0")
        };
        let _ = write!(b, " lu->s[{i}] = {s};");
    }
    for (q, (i, k)) in muls.iter().enumerate() {
        let _ = write!(b, " lu->l[{q}] = l{i}_{k};");
    }
    for (q, (i, j)) in uppers.iter().enumerate() {
        let _ = write!(b, " lu->u[{q}] = {};", a(*i, *j));
    }
    for i in 0..n {
        let _ = write!(b, " lu->inv[{i}] = inv{i};");
    }
    b.push('\n');
    b
}

/// The factor-once solve of the two-stage law, as the Rust output's `NAME(a, rhs) -> (u, TY)` and `TY::solve`: the typedef `TY` of the
/// factors, `int NAME(a, rhs, u, ratio, TY *lu)` (the fused solve, bit for bit [`solve_fn`]'s, that also writes its factors) and
/// `int TY_solve(const TY *lu, rhs, u)` (the fused solve's right-hand-side operations replayed with the factors: the same bits for
/// another right-hand side). Returns the header declarations and the source.
pub(crate) fn factor_solve(
    c: &CSolve,
    pat: &[Vec<bool>],
    name: &str,
    ty: &str,
    what: &str,
) -> (String, String) {
    let n = pat.len();
    let (ft, pre) = (c.ft, c.pre);
    let (steps, fin, _) = schedule(pat);
    let (swaps, muls, uppers) = factor_layout(n, &steps, &fin);
    // A kind of factor the pattern has none of gets a one-entry array (C99 has no empty arrays).
    let mut decl = format!("/* The factorisation of {what} ({n} x {n}) that {name} computes: row scales, the decisions of its {swaps} conditional row swaps, {} multipliers,\n * {} entries of the upper factor and the pivot reciprocals. */\ntypedef struct {{\n    {ft} s[{n}];\n    int sw[{}];\n    {ft} l[{}];\n    {ft} u[{}];\n    {ft} inv[{n}];\n}} {ty};\n", muls.len(), uppers.len(), swaps.max(1), muls.len().max(1), uppers.len().max(1));
    let proto =
        format!("int {name}(const {ft} *a, const {ft} *rhs, {ft} *u, {ft} *ratio, {ty} *lu)");
    let replay_proto = format!("int {ty}_solve(const {ty} *lu, const {ft} *rhs, {ft} *u)");
    let _ = writeln!(decl, "/* Solves a u = rhs for {what} as the unrolled solve does, bit for bit, and writes its factors to *lu (on {pre}OK), so that a second right-hand side\n * with the same matrix costs only its substitutions ({ty}_solve): the two-stage law solves for u and then for u', whose right-hand side needs u.\n * Returns {pre}OK, {pre}ERR_NONFINITE or {pre}ERR_SINGULAR; *ratio receives the pivot ratio. */\n{proto};\n/* Solves a u = rhs with the factorised matrix: the same bits as the fused solve for this right-hand side; {pre}ERR_NONFINITE (never NaN) where anything is not finite. */\n{replay_proto};\n");
    let doc = format!("The factor-once solve of {what}");
    let src = solve_fn_keeping(c, pat, name, &doc, Some(ty));
    let mut r = String::new();
    for i in 0..n {
        let _ = writeln!(r, "    {ft} r{i} = rhs[{i}];");
    }
    let fins: Vec<String> = (0..n).map(|i| c.finite(&format!("r{i}"))).collect();
    let _ = writeln!(
        r,
        "    if (!({})) return {pre}ERR_NONFINITE;",
        fins.join(" & ")
    );
    let scaled: Vec<String> = (0..n).map(|i| format!("r{i} *= lu->s[{i}];")).collect();
    let _ = writeln!(r, "    {}", scaled.join(" "));
    if steps.iter().any(|s| matches!(s, Step::Swap { .. })) {
        let _ = writeln!(r, "    {ft} t;");
    }
    let (mut c_sw, mut c_l) = (0usize, 0usize);
    for st in &steps {
        match st {
            Step::Swap { k, i, cond, .. } => {
                let (x, y) = (format!("r{k}"), format!("r{i}"));
                if *cond {
                    let _ = writeln!(r, "    t = {x}; {x} = lu->sw[{c_sw}] ? {y} : {x}; {y} = lu->sw[{c_sw}] ? t : {y};");
                    c_sw += 1;
                } else {
                    let _ = writeln!(r, "    t = {x}; {x} = {y}; {y} = t;");
                }
            }
            Step::Pivot(_) => {}
            Step::Elim { i, k, .. } => {
                let _ = writeln!(r, "    r{i} -= lu->l[{c_l}] * r{k};");
                c_l += 1;
            }
        }
    }
    for i in (0..n).rev() {
        let mut e = format!("r{i}");
        for j in (i + 1..n).filter(|&j| fin[i][j]) {
            let q = uppers
                .iter()
                .position(|&p| p == (i, j))
                .expect("an upper entry");
            let _ = write!(e, " - lu->u[{q}] * u{j}");
        }
        let _ = writeln!(r, "    const {ft} u{i} = ({e}) * lu->inv[{i}];");
    }
    let us: Vec<String> = (0..n).map(|i| format!("u[{i}] = u{i};")).collect();
    let _ = writeln!(r, "    {}", us.join(" "));
    let fins: Vec<String> = (0..n).map(|i| c.finite(&format!("u{i}"))).collect();
    let _ = writeln!(
        r,
        "    return ({}) ? {pre}OK : {pre}ERR_NONFINITE;",
        fins.join(" & ")
    );
    (decl, format!("{src}{replay_proto} {{\n{r}}}\n\n"))
}

/// The two-stage law's factor-once solve of the plant's beta (`NAME_beta_factor_solve`, `NAME_beta_lu`), where the Rust output has
/// `beta_factor_solve` and `BetaLu`: models with `b_beta_rates` whose plant solve unrolls. Header declarations and source.
pub(crate) fn two_stage_solves(c: &CSolve, solves: &Solves) -> (String, String) {
    let Some(pat) = &solves.factor_once else {
        return (String::new(), String::new());
    };
    factor_solve(
        c,
        pat,
        &format!("{}beta_factor_solve", c.pre),
        &format!("{}beta_lu", c.pre),
        &format!("the {}'s beta", describe(System::Plant)),
    )
}
