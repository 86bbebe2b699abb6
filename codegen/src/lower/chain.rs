//! Full-system b_f and beta_f, and the plant's rates for the two-stage law, by the chain rule on the plant's already-derived pieces (forward-mode
//! differentiation on the shared DAG).
//!
//! Where every full relative degree is the plant's plus one, y^(r) = E(x, x_a) = b + beta d(x_a) along the plant that the actuators drive, so
//! b_f = dE/dX . F with X = [x; x_a], F = [x'; f_a], x' = f + G d(x_a), and beta_f = dE/dx_a . G_a = beta N G_a. Each output's E_i has two
//! sources (`Source`): b_i + beta_i d from symbolica's expanded (and pruned, see `derive`) b and beta, or L_{x'} phi_i by forward mode from
//! phi_i = L_f^{r_i - 1} h_i, the plant's last normal-form coordinate, which keeps G d a product of a matrix and a vector as CasADi's iterated
//! `jtimes` on the unexpanded definitions does. Neither wins everywhere: on the tri-rotor the attitude rows are smaller from phi and the position
//! rows (whose b is the constant -g e3 once pruned) from b + beta d, so each row takes the source whose lowered row has fewer operations
//! (b_f and beta_f: 818 operations against 1,068 all from phi, 987 all expanded, 1,364 before pruning, about 1,800 for the symbolic third Lie
//! derivatives). The symbolic full-system derivation stays the reference: it decides the relative degrees, gives det beta_f and the `full_b` /
//! `full_beta` functions, and tests check both agree.

use crate::expr::SymId;
use crate::front::model::Model;
use crate::lower::dag::{Dag, Id};
use crate::symbolic::derive::Derivation;
use crate::symbolic::mechanics::Plant;
use std::collections::HashMap;

/// The DAG and roots (b_f, then beta_f row-major) of the full system's b and beta by the chain rule, or None where the full degrees are not the plant's plus one.
pub fn full_b_beta(p: &Plant, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let m = &p.model;
    let a = d.act.as_ref()?;
    a.c1c2.as_ref()?;
    let mut dag = invariant_dag(p);
    let nu = m.inputs.len();
    let (drive, mut field) = plant_field(&mut dag, m, d)?;
    for (i, &k) in m.act_states.iter().enumerate() {
        if !a.fa[i].expr.is_zero_literal() {
            let v = dag.add_expr(&a.fa[i].expr);
            field.insert(k, v);
        }
    }
    let build = |dag: &mut Dag, src: &[Source]| -> Vec<Vec<Id>> {
        let e = outputs_rate(dag, d, src, &field, &d.plant.beta, &drive);
        let b_f = lie_along(dag, &e, &field);
        // beta_f column j: derivative of E along column j of G_a (only x_a moves, so this is beta N G_a).
        let cols: Vec<Vec<Id>> =
            a.ga.iter()
                .map(|col| {
                    let dir: HashMap<SymId, Id> = m
                        .act_states
                        .iter()
                        .zip(col)
                        .filter(|(_, t)| !t.expr.is_zero_literal())
                        .map(|(&k, t)| (k, dag.add_expr(&t.expr)))
                        .collect();
                    lie_along(dag, &e, &dir)
                })
                .collect();
        (0..nu)
            .map(|i| {
                std::iter::once(b_f[i])
                    .chain(cols.iter().map(|c| c[i]))
                    .collect()
            })
            .collect()
    };
    let rows = cheapest_rows(&mut dag, nu, &build);
    // b_f first, then beta_f row-major.
    let mut roots: Vec<Id> = rows.iter().map(|r| r[0]).collect();
    roots.extend(rows.iter().flat_map(|r| r[1..].iter().copied()));
    Some((dag, roots))
}

/// The DAG and roots of the directional derivatives `b_dot` (m) or `beta_dot` (m x m, row-major) along the auxiliary x' symbols, by forward mode on the DAG of b and beta;
/// None for every other function name. The symbolic versions (differentiated expanded expressions) are several times larger.
pub fn directional(name: &str, p: &Plant, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let m = &p.model;
    let exprs: Vec<&crate::expr::Expr> = match name {
        "b_dot" => d.plant.b.iter().map(|t| &t.expr).collect(),
        "beta_dot" => d.plant.beta.iter().flatten().map(|t| &t.expr).collect(),
        _ => return None,
    };
    let mut dag = invariant_dag(p);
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
/// instead of once in `b_beta`, once in `xdot` and once in `b_dot` / `beta_dot`; each output's b and beta from phi (`b_beta_from_phi`) or symbolica, whichever makes the function cheaper (`cheapest_rows`).
pub fn b_beta_rates(p: &Plant, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let m = &p.model;
    let mut dag = invariant_dag(p);
    let (_, field) = plant_field(&mut dag, m, d)?;
    let nu = m.inputs.len();
    let build = |dag: &mut Dag, src: &[Source]| -> Vec<Vec<Id>> {
        let phi = phi_nodes(dag, d);
        let from_phi = b_beta_from_phi(dag, m, d, &phi);
        // Row i: b_i, beta_i (m entries), from the chosen source.
        let rows: Vec<Vec<Id>> = (0..nu)
            .map(|i| match src[i] {
                Source::Phi => std::iter::once(from_phi[i])
                    .chain((0..nu).map(|j| from_phi[nu + i * nu + j]))
                    .collect(),
                Source::Expanded => std::iter::once(&d.plant.b[i])
                    .chain(&d.plant.beta[i])
                    .map(|t| dag.add_expr(&t.expr))
                    .collect(),
            })
            .collect();
        rows.into_iter()
            .map(|r| {
                let rates = lie_along(dag, &r, &field);
                r.into_iter().chain(rates).collect()
            })
            .collect()
    };
    let rows = cheapest_rows(&mut dag, nu, &build);
    // b, beta row-major, b', beta' row-major.
    let part = |k: usize| rows.iter().map(move |r| r[k * (nu + 1)]);
    let mat = |k: usize| {
        rows.iter()
            .flat_map(move |r| r[k * (nu + 1) + 1..(k + 1) * (nu + 1)].iter().copied())
    };
    let roots = part(0).chain(mat(0)).chain(part(1)).chain(mat(1)).collect();
    Some((dag, roots))
}

/// The DAG and roots of (b + beta u)' = b_dot + beta_dot u along the auxiliary x' symbols for the plant inputs u held fixed, in one forward-mode pass:
/// the two-stage law's u' = beta^-1 (v' - b' - beta' u) needs only this product, and differentiating b + beta u (= L_{f + G u} phi) once shares what
/// b_dot and beta_dot would compute twice and skips the m x m matrix beta_dot (tri-rotor: 421 operations with each output from its cheaper source,
/// 928 from the unpruned b + beta u).
pub fn b_beta_u_dot(p: &Plant, d: &Derivation) -> (Dag, Vec<Id>) {
    let m = &p.model;
    let mut dag = invariant_dag(p);
    // x' = f + G u with u the plant input symbols, so that L_{x'} phi = b + beta u.
    let u: Vec<Id> = m
        .inputs
        .iter()
        .map(|&k| dag.add_expr(&crate::expr::Expr::Sym(k)))
        .collect();
    let mut velocity: HashMap<SymId, Id> = HashMap::new();
    for (i, &k) in m.states.iter().enumerate() {
        let mut ts = vec![dag.add_expr(&d.f[i].expr)];
        for (col, &uj) in d.g.iter().zip(&u) {
            if !col[i].expr.is_zero_literal() {
                let gi = dag.add_expr(&col[i].expr);
                ts.push(dag.mul(vec![gi, uj]));
            }
        }
        velocity.insert(k, dag.add(ts));
    }
    let dir: HashMap<SymId, Id> = m
        .states
        .iter()
        .zip(&d.xdot_syms)
        .map(|(&k, &xd)| (k, dag.add_expr(&crate::expr::Expr::Sym(xd))))
        .collect();
    let build = |dag: &mut Dag, src: &[Source]| -> Vec<Vec<Id>> {
        let e = outputs_rate(dag, d, src, &velocity, &d.plant.beta, &u);
        lie_along(dag, &e, &dir)
            .into_iter()
            .map(|t| vec![t])
            .collect()
    };
    let rows = cheapest_rows(&mut dag, m.inputs.len(), &build);
    (dag, rows.into_iter().map(|r| r[0]).collect())
}

/// The DAG and roots of (b + L w)' = b_dot + L_dot w along the auxiliary x' symbols for w held fixed, where beta = L K with a constant K
/// ([`crate::symbolic::derive::InputSplit`]): with w = K u this is [`b_beta_u_dot`]'s b' + beta' u, since K' = 0. The inputs' symbols stand for w, and
/// the velocity x' = f + G u becomes f with w_k added to the rate of state S_k, so neither G nor beta appears. None without the split.
pub fn b_left_w_dot(p: &Plant, d: &Derivation) -> Option<(Dag, Vec<Id>)> {
    let m = &p.model;
    let split = d.plant_split.as_ref()?;
    let mut dag = invariant_dag(p);
    let w: Vec<Id> = m
        .inputs
        .iter()
        .map(|&k| dag.add_expr(&crate::expr::Expr::Sym(k)))
        .collect();
    let mut velocity: HashMap<SymId, Id> = HashMap::new();
    for (i, &k) in m.states.iter().enumerate() {
        let mut ts = vec![dag.add_expr(&d.f[i].expr)];
        if let Some(j) = split.rows.iter().position(|&r| r == i) {
            ts.push(w[j]);
        }
        velocity.insert(k, dag.add(ts));
    }
    let dir: HashMap<SymId, Id> = m
        .states
        .iter()
        .zip(&d.xdot_syms)
        .map(|(&k, &xd)| (k, dag.add_expr(&crate::expr::Expr::Sym(xd))))
        .collect();
    let build = |dag: &mut Dag, src: &[Source]| -> Vec<Vec<Id>> {
        let e = outputs_rate(dag, d, src, &velocity, &split.l, &w);
        lie_along(dag, &e, &dir)
            .into_iter()
            .map(|t| vec![t])
            .collect()
    };
    let rows = cheapest_rows(&mut dag, m.inputs.len(), &build);
    Some((dag, rows.into_iter().map(|r| r[0]).collect()))
}

/// A DAG that groups parameter-only factors of products (see [`Dag::invariant_syms`]).
fn invariant_dag(p: &Plant) -> Dag {
    Dag::with_invariant(
        p.model
            .syms
            .iter()
            .map(|s| s.kind == crate::front::model::Kind::Param)
            .collect(),
        p.inverse_mass.clone(),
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

/// The plant's b (m) and beta (m x m, row-major) on `dag` by forward mode from the nodes of phi: b_i = L_f phi_i, beta_ij = L_(G_j) phi_i, the
/// phi source of `b_beta_rates`. (`b_beta` itself stays symbolica's: before pruning 323 against 336 operations from phi on the tri-rotor.)
fn b_beta_from_phi(dag: &mut Dag, m: &Model, d: &Derivation, phi: &[Id]) -> Vec<Id> {
    let field_of = |dag: &mut Dag, col: &[crate::symbolic::derive::Term]| -> HashMap<SymId, Id> {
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

/// Builds each output's roots of a function on a DAG, every output from the given source.
type RowBuilder<'a> = dyn Fn(&mut Dag, &[Source]) -> Vec<Vec<Id>> + 'a;

/// Where an output's y_i^(r_i) = b_i + beta_i u comes from on the DAG (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Source {
    /// L_{x'} phi_i by forward mode from phi_i = L_f^{r_i - 1} h_i.
    Phi,
    /// b_i + beta_i u from the symbolic b and beta.
    Expanded,
}

/// y^(r) = b + beta u along `velocity` (the plant states' derivatives, in which `inputs` stand for u), each output from its source; the
/// expanded source multiplies `inputs` by `matrix` (beta, or L of the split beta = L K with `inputs` standing for K u).
fn outputs_rate(
    dag: &mut Dag,
    d: &Derivation,
    src: &[Source],
    velocity: &HashMap<SymId, Id>,
    matrix: &[Vec<crate::symbolic::derive::Term>],
    inputs: &[Id],
) -> Vec<Id> {
    let phi = phi_nodes(dag, d);
    let along = lie_along(dag, &phi, velocity);
    (0..phi.len())
        .map(|i| match src[i] {
            Source::Phi => along[i],
            Source::Expanded => {
                let mut ts = vec![dag.add_expr(&d.plant.b[i].expr)];
                for (t, &uj) in matrix[i].iter().zip(inputs) {
                    if !t.expr.is_zero_literal() {
                        let bij = dag.add_expr(&t.expr);
                        ts.push(dag.mul(vec![bij, uj]));
                    }
                }
                dag.add(ts)
            }
        })
        .collect()
}

/// Builds the rows of a function (`build` returns each output's roots) with each output from the source that makes the whole function cheapest:
/// sources are scored by the operations of all rows together in a scratch copy of `dag` (rows share subexpressions, so a row's own count is not
/// the measure). Start from the better of all-phi, all-expanded and each row's cheaper source on its own, then flip one output at a time while
/// that lowers the total (one pass; skipped above 16 outputs, where the generator's time matters more than a few operations).
fn cheapest_rows(dag: &mut Dag, outputs: usize, build: &RowBuilder) -> Vec<Vec<Id>> {
    let score = |src: &[Source]| {
        let mut scratch = dag.clone();
        let rows = build(&mut scratch, src);
        let per_row: Vec<usize> = rows.iter().map(|r| scratch.op_count(r)).collect();
        let all: Vec<Id> = rows.into_iter().flatten().collect();
        (scratch.op_count(&all), per_row)
    };
    let (phi_total, phi_rows) = score(&vec![Source::Phi; outputs]);
    let (exp_total, exp_rows) = score(&vec![Source::Expanded; outputs]);
    let mixed: Vec<Source> = phi_rows
        .iter()
        .zip(&exp_rows)
        .map(|(p, e)| if p < e { Source::Phi } else { Source::Expanded })
        .collect();
    let mut best = (exp_total, vec![Source::Expanded; outputs]);
    for cand in [
        (phi_total, vec![Source::Phi; outputs]),
        (score(&mixed).0, mixed),
    ] {
        if cand.0 < best.0 {
            best = cand;
        }
    }
    if outputs <= 16 {
        for i in 0..outputs {
            let mut flipped = best.1.clone();
            flipped[i] = match flipped[i] {
                Source::Phi => Source::Expanded,
                Source::Expanded => Source::Phi,
            };
            let total = score(&flipped).0;
            if total < best.0 {
                best = (total, flipped);
            }
        }
    }
    build(dag, &best.1)
}
