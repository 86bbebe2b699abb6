//! The C printer of the lowered bodies ([`crate::lower::schedule`], the statements the Rust output prints too): in f64 the sin and cos of
//! every input angle from one call of the lane kernel after the loads (codegen/src/backend/c/sincos_lanes.c, a C99 copy of the Rust
//! kernel), shared nodes in temporaries, and each output stored as soon as its operands exist, so temporaries die early.

use crate::backend::c::Cx;
use crate::expr::Func;
use crate::lower::dag::{Dag, Id};
use crate::lower::schedule::{schedule, Name, Stmt, Target};

/// The kernel's C text (static functions).
pub const TEXT: &str = include_str!("sincos_lanes.c");

/// The name the lowered functions call.
const CALL: &str = "feedlin_sincos_lanes(";

/// The helper for a C source whose functions call it (none otherwise).
pub(crate) fn helper(source_bodies: &str) -> String {
    if source_bodies.contains(CALL) {
        format!("{TEXT}\n")
    } else {
        String::new()
    }
}

/// Statements computing `roots`, each root's expression, and for each root the number of statements after which it can be evaluated.
pub(crate) fn lower_stmts(
    cx: &Cx,
    dag: &Dag,
    roots: &[Id],
) -> (Vec<String>, Vec<String>, Vec<usize>) {
    let target = Target {
        lane_sincos: !cx.f32,
        sin_cos_pairs: false,
    };
    let printed = crate::backend::print(cx, dag, &schedule(dag, roots, target));
    (printed.stmts, printed.outs, printed.ready)
}

/// The C spelling of a body: arguments read in place, temporaries `t<k>`, the lane angles' sines and cosines `fl_s[i]`, `fl_c[i]`.
impl crate::backend::Printer for Cx<'_> {
    type Code = String;

    fn name(&self, n: Name) -> String {
        match n {
            Name::Input(k) => self.var(k),
            Name::Const(v) => self.num(v),
            Name::Temp { nth, .. } => format!("t{nth}"),
            Name::Sin { lane: Some(i), .. } => format!("fl_s[{i}]"),
            Name::Cos { lane: Some(i), .. } => format!("fl_c[{i}]"),
            Name::Sin { slot, .. } => format!("s{slot}"),
            Name::Cos { slot, .. } => format!("c{slot}"),
        }
    }

    fn stmt(&self, dag: &Dag, s: &Stmt, names: &[Option<String>]) -> String {
        let ft = self.ft;
        match s {
            // C reads its arguments where they are used.
            Stmt::Load(_) => String::new(),
            Stmt::LaneSinCos(angles) => {
                let args: Vec<String> = angles.iter().map(|a| self.var(a.input)).collect();
                let n = angles.len();
                format!(
                    "    const double fl_x[{n}] = {{{}}};\n    double fl_s[{n}], fl_c[{n}];\n    {CALL}{n}, fl_x, fl_s, fl_c);\n",
                    args.join(", ")
                )
            }
            // Not scheduled for C (no `sin_cos` pairs), but printable: two calls.
            Stmt::SinCos { arg, slot, .. } => {
                let a = self.expr(dag, *arg, names);
                let (sin, cos) = (self.fun(Func::Sin), self.fun(Func::Cos));
                format!(
                    "    const {ft} s{slot} = {sin}({a});\n    const {ft} c{slot} = {cos}({a});\n"
                )
            }
            Stmt::Let { node, name } => {
                let e = self.expr(dag, *node, names);
                format!("    const {ft} {} = {e};\n", self.name(*name))
            }
        }
    }

    fn expr(&self, dag: &Dag, id: Id, names: &[Option<String>]) -> String {
        Cx::expr(self, dag, id, names)
    }
}

/// Statements that compute the roots and assign root k to `targets[k]` as soon as its operands exist.
pub(crate) fn lower_into(cx: &Cx, dag: &Dag, roots: &[Id], targets: &[String]) -> String {
    let (stmts, outs, ready) = lower_stmts(cx, dag, roots);
    let mut after: Vec<Vec<String>> = vec![vec![]; stmts.len() + 1];
    for ((t, o), &r) in targets.iter().zip(outs).zip(&ready) {
        after[r].push(format!("    {t} = {o};\n"));
    }
    let mut out = String::new();
    for a in &after[0] {
        out.push_str(a);
    }
    for (k, st) in stmts.iter().enumerate() {
        out.push_str(st);
        for a in &after[k + 1] {
            out.push_str(a);
        }
    }
    out
}
