//! Full-system b_f and beta_f by the chain rule on the plant's already-derived pieces, for emission (forward-mode differentiation on the shared DAG).
//!
//! Where every full relative degree is the plant's plus one, y^(r) = E(x, x_a) = L_{x'} phi with phi_i = L_f^{r_i - 1} h_i (the plant's last
//! normal-form coordinates) and x' = f + G d(x_a) the plant velocity the actuators drive; E = b + beta d, so b_f = dE/dX . F with X = [x; x_a],
//! F = [x'; f_a], and beta_f = dE/dx_a . G_a = beta N G_a. E is built by forward mode from the small DAG of phi, not from b and beta expanded:
//! G d stays a product of a matrix and a vector, which is what CasADi's iterated `jtimes` on the unexpanded definitions keeps too (on the
//! tri-rotor 1,068 operations for b_f and beta_f, against 1,364 from the expanded b + beta d and about 1,800 for the symbolic third Lie
//! derivatives). The symbolic full-system derivation stays the reference: it decides the relative degrees, gives det beta_f and the `full_b` /
//! `full_beta` functions, and tests check both agree.

use crate::derive::Derivation;
use crate::expr::SymId;
use crate::model::Model;
use crate::optimize::{Dag, Id};
use std::collections::HashMap;

/// The DAG and roots (b_f, then beta_f row-major) of the full system's b and beta by the chain rule, or None where the full degrees are not the plant's plus one.
pub fn full_b_beta(m: &Model, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let a = d.act.as_ref()?;
    a.c1c2.as_ref()?;
    let mut dag = invariant_dag(m);
    let nu = m.inputs.len();
    let (_, mut field) = plant_field(&mut dag, m, d)?;
    for (i, &k) in m.act_states.iter().enumerate() {
        if !a.fa[i].expr.is_zero_literal() {
            let v = dag.add_expr(&a.fa[i].expr);
            field.insert(k, v);
        }
    }
    // E_i = L_{x'} phi_i with phi_i = L_f^{r_i - 1} h_i and x' = f + G d(x_a): y_i^(r_i) along the plant driven by the actuators,
    // from the DAG of phi (small) instead of b + beta d with b and beta expanded.
    let phi = phi_nodes(&mut dag, d);
    let e = lie_along(&mut dag, &phi, &field);
    let mut roots = lie_along(&mut dag, &e, &field);
    let zero = dag.num(0.0);
    // beta_f column j: derivative of E along column j of G_a (only x_a moves, so this is beta N G_a).
    let mut cols = vec![];
    for col in &a.ga {
        let mut dir: HashMap<SymId, Id> = HashMap::new();
        for (&k, t) in m.act_states.iter().zip(col) {
            if !t.expr.is_zero_literal() {
                dir.insert(k, dag.add_expr(&t.expr));
            }
        }
        cols.push(dag.jvp(&e, &|k| dir.get(&k).copied()));
    }
    for i in 0..nu {
        for col in &cols {
            roots.push(col[i].unwrap_or(zero));
        }
    }
    Some((dag, roots))
}

/// The DAG and roots of the directional derivatives `b_dot` (m) or `beta_dot` (m x m, row-major) along the auxiliary x' symbols, by forward mode on the DAG of b and beta;
/// None for every other function name. The symbolic versions (differentiated expanded expressions) are several times larger.
pub fn directional(name: &str, m: &Model, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let exprs: Vec<&crate::expr::Expr> = match name {
        "b_dot" => d.plant.b.iter().map(|t| &t.expr).collect(),
        "beta_dot" => d.plant.beta.iter().flatten().map(|t| &t.expr).collect(),
        _ => return None,
    };
    let mut dag = invariant_dag(m);
    let roots: Vec<Id> = exprs.iter().map(|e| dag.add_expr(e)).collect();
    let mut dir: HashMap<SymId, Id> = HashMap::new();
    for (&k, &xd) in m.states.iter().zip(&d.xdot_syms) {
        let v = dag.add_expr(&crate::expr::Expr::Sym(xd));
        dir.insert(k, v);
    }
    let zero = dag.num(0.0);
    let out = dag.jvp(&roots, &|k| dir.get(&k).copied());
    Some((dag, out.into_iter().map(|t| t.unwrap_or(zero)).collect()))
}

/// The drive nodes d(x_a) and the plant velocity x' = f + G d(x_a) per plant state symbol, on `dag` (the drive nodes shared); None without actuators.
fn plant_field(dag: &mut Dag, m: &Model, d: &Derivation) -> Option<(Vec<Id>, HashMap<SymId, Id>)> {
    let a = d.act.as_ref()?;
    let drive: Vec<Id> = a.drive.iter().map(|t| dag.add_expr(&t.expr)).collect();
    let mut field: HashMap<SymId, Id> = HashMap::new();
    for (i, &k) in m.states.iter().enumerate() {
        let mut ts = vec![dag.add_expr(&d.f[i].expr)];
        for (col, &dj) in d.g.iter().zip(&drive) {
            let g = &col[i].expr;
            if !g.is_zero_literal() {
                let gi = dag.add_expr(g);
                ts.push(dag.mul(vec![gi, dj]));
            }
        }
        field.insert(k, dag.add(ts));
    }
    Some((drive, field))
}

/// The DAG and roots of the plant's b, beta (row-major), b' and beta' (row-major) along the plant velocity x' = f(x) + G(x) d(x_a) that the actuator state drives, or None without actuators.
/// Everything the two-stage law needs from the plant besides the solves, in one function: the trigonometry of the state (and of the drive) is computed once
/// instead of once in `b_beta`, once in `xdot` and once in `b_dot` / `beta_dot`; b and beta come from phi by forward mode ([`b_beta_from_phi`]).
pub fn b_beta_rates(m: &Model, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let mut dag = invariant_dag(m);
    let (_, field) = plant_field(&mut dag, m, d)?;
    let phi = phi_nodes(&mut dag, d);
    let mut roots = b_beta_from_phi(&mut dag, m, d, &phi);
    let zero = dag.num(0.0);
    let rates: Vec<Id> = dag
        .jvp(&roots, &|k| field.get(&k).copied())
        .into_iter()
        .map(|t| t.unwrap_or(zero))
        .collect();
    roots.extend(rates);
    Some((dag, roots))
}

/// The DAG and roots of (b + beta u)' = b_dot + beta_dot u along the auxiliary x' symbols for the plant inputs u held fixed, in one forward-mode pass:
/// the two-stage law's u' = beta^-1 (v' - b' - beta' u) needs only this product, and differentiating b + beta u = L_{f + G u} phi once shares what
/// b_dot and beta_dot would compute twice and skips the m x m matrix beta_dot (from phi: 787 operations on the tri-rotor, 928 from b + beta u expanded).
pub fn b_beta_u_dot(m: &Model, d: &Derivation) -> (Dag, Vec<Id>) {
    let mut dag = invariant_dag(m);
    let phi = phi_nodes(&mut dag, d);
    // x' = f + G u with u the plant input symbols, and E = L_{x'} phi = b + beta u from the DAG of phi.
    let mut velocity: HashMap<SymId, Id> = HashMap::new();
    for (i, &k) in m.states.iter().enumerate() {
        let mut ts = vec![dag.add_expr(&d.f[i].expr)];
        for (col, &u) in d.g.iter().zip(&m.inputs) {
            if !col[i].expr.is_zero_literal() {
                let gi = dag.add_expr(&col[i].expr);
                let uj = dag.add_expr(&crate::expr::Expr::Sym(u));
                ts.push(dag.mul(vec![gi, uj]));
            }
        }
        velocity.insert(k, dag.add(ts));
    }
    let e = lie_along(&mut dag, &phi, &velocity);
    let mut dir: HashMap<SymId, Id> = HashMap::new();
    for (&k, &xd) in m.states.iter().zip(&d.xdot_syms) {
        let v = dag.add_expr(&crate::expr::Expr::Sym(xd));
        dir.insert(k, v);
    }
    let zero = dag.num(0.0);
    let out = dag.jvp(&e, &|k| dir.get(&k).copied());
    (dag, out.into_iter().map(|t| t.unwrap_or(zero)).collect())
}

/// A DAG that groups parameter-only factors of products (see [`Dag::invariant_syms`]).
fn invariant_dag(m: &Model) -> Dag {
    Dag::with_invariant(
        m.syms
            .iter()
            .map(|s| s.kind == crate::model::Kind::Param)
            .collect(),
    )
}

/// The nodes of phi_i = L_f^{r_i - 1} h_i, the plant's last normal-form coordinates: y_i^(r_i) is their derivative along any plant velocity.
fn phi_nodes(dag: &mut Dag, d: &Derivation) -> Vec<Id> {
    d.plant
        .lie
        .iter()
        .map(|l| dag.add_expr(&l.last().expect("relative degrees are at least one").expr))
        .collect()
}

/// Directional derivatives of `roots` along `field` (the derivative of each state symbol), zero where a root does not move.
fn lie_along(dag: &mut Dag, roots: &[Id], field: &HashMap<SymId, Id>) -> Vec<Id> {
    let zero = dag.num(0.0);
    dag.jvp(roots, &|k| field.get(&k).copied())
        .into_iter()
        .map(|t| t.unwrap_or(zero))
        .collect()
}

/// The plant's b (m) and beta (m x m, row-major) on `dag` by forward mode from the nodes of phi: b_i = L_f phi_i, beta_ij = L_(G_j) phi_i.
/// For `b_beta` alone symbolica's expanded b and beta are slightly smaller (tri-rotor 323 against 336 operations), but differentiated again along
/// x' the DAG from phi is smaller (`b_beta_rates` 972 against 1,084).
fn b_beta_from_phi(dag: &mut Dag, m: &Model, d: &Derivation, phi: &[Id]) -> Vec<Id> {
    let field_of = |dag: &mut Dag, col: &[crate::derive::Term]| -> HashMap<SymId, Id> {
        m.states
            .iter()
            .zip(col)
            .filter(|(_, t)| !t.expr.is_zero_literal())
            .map(|(&k, t)| (k, dag.add_expr(&t.expr)))
            .collect()
    };
    let f = field_of(dag, &d.f);
    let mut out = lie_along(dag, phi, &f);
    let cols: Vec<Vec<Id>> =
        d.g.iter()
            .map(|c| {
                let g = field_of(dag, c);
                lie_along(dag, phi, &g)
            })
            .collect();
    for i in 0..phi.len() {
        out.extend(cols.iter().map(|c| c[i]));
    }
    out
}
