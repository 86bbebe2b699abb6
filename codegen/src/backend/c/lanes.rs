//! Statement lowering of the C output as the Rust output lowers (codegen/src/backend/rust/mod.rs `Cx::lower_stmts`): in f64 the sin and cos of every
//! input angle from one call of the lane kernel after the loads (codegen/src/backend/c/sincos_lanes.c, a C99 copy of the Rust kernel), shared
//! nodes in temporaries, and each output stored as soon as its operands exist, so temporaries die early instead of all living until the end.

use crate::backend::c::Cx;
use crate::expr::Func;
use crate::lower::dag::{Dag, Id, Node};

/// The kernel's C text (static functions; `FEEDLIN_LANES_MAX` must be defined before it).
pub const TEXT: &str = include_str!("sincos_lanes.c");

/// The name the lowered functions call.
const CALL: &str = "feedlin_sincos_lanes(";

/// The helper for a C source whose functions call it (none otherwise), sized for its largest call.
pub fn helper(source_bodies: &str) -> String {
    let max = source_bodies
        .match_indices(CALL)
        .filter_map(|(i, _)| {
            source_bodies[i + CALL.len()..]
                .split(',')
                .next()
                .and_then(|n| n.trim().parse::<usize>().ok())
        })
        .max();
    match max {
        Some(n) => format!("#define FEEDLIN_LANES_MAX {n}\n{TEXT}\n"),
        None => String::new(),
    }
}

/// Statements computing `roots`, each root's expression, and for each root the number of statements after which it can be evaluated.
pub(crate) fn lower_stmts(
    cx: &Cx,
    dag: &Dag,
    roots: &[Id],
) -> (Vec<String>, Vec<String>, Vec<usize>) {
    let (order, uses) = dag.evaluation_order(roots);
    let mut names: Vec<Option<String>> = vec![None; dag.nodes.len()];
    let mut stmts = vec![];
    for &id in &order {
        match &dag.nodes[id] {
            Node::Var(k) => names[id] = Some(cx.var(*k)),
            Node::Const(b) => names[id] = Some(cx.num(f64::from_bits(*b))),
            _ => {}
        }
    }
    if !cx.f32 {
        stmts.extend(lanes_call(dag, &order, &mut names));
    }
    let ft = cx.ft;
    let mut count = 0usize;
    let mut done = vec![0usize; dag.nodes.len()];
    for (oi, &id) in order.iter().enumerate() {
        if oi > 0 {
            done[order[oi - 1]] = stmts.len();
        }
        if names[id].is_some() {
            continue;
        }
        let shared = uses[id] > 1 || roots.iter().filter(|&&r| r == id).count() > 1;
        if shared {
            let e = cx.expr(dag, id, &names);
            stmts.push(format!("    const {ft} t{count} = {e};\n"));
            names[id] = Some(format!("t{count}"));
            count += 1;
        }
    }
    if let Some(&last) = order.last() {
        done[last] = stmts.len();
    }
    let outs = roots.iter().map(|&r| cx.expr(dag, r, &names)).collect();
    let ready = roots.iter().map(|&r| done[r]).collect();
    (stmts, outs, ready)
}

/// The lane call of [`lower_stmts`]: angles that are inputs, in order of first use (as the Rust output groups them, so each lane
/// takes the same reduction path and gets the same bits), their sines and cosines named `fl_s[i]`, `fl_c[i]`.
fn lanes_call(dag: &Dag, order: &[Id], names: &mut [Option<String>]) -> Option<String> {
    let mut angles: Vec<Id> = vec![];
    for &id in order {
        if let Node::Call(Func::Sin | Func::Cos, a) = dag.nodes[id] {
            if matches!(dag.nodes[a], Node::Var(_)) && !angles.contains(&a) {
                angles.push(a);
            }
        }
    }
    if angles.is_empty() {
        return None;
    }
    for &id in order {
        if let Node::Call(f @ (Func::Sin | Func::Cos), a) = dag.nodes[id] {
            if let Some(i) = angles.iter().position(|&x| x == a) {
                let arr = if f == Func::Sin { "fl_s" } else { "fl_c" };
                names[id] = Some(format!("{arr}[{i}]"));
            }
        }
    }
    let args: Vec<String> = angles
        .iter()
        .map(|&a| names[a].clone().expect("leaves are named"))
        .collect();
    let n = angles.len();
    Some(format!(
        "    const double fl_x[{n}] = {{{}}};\n    double fl_s[{n}], fl_c[{n}];\n    {CALL}{n}, fl_x, fl_s, fl_c);\n",
        args.join(", ")
    ))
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
