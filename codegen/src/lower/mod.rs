//! Fourth pipeline stage: every computed function of the plan as a DAG (hash-consed and constant-folded, one reciprocal per denominator; forward-mode derivatives where the chain rule applies, [`crate::lower::chain`]) with its operation counts. The emitter only turns these into tokens.

pub mod chain;
pub mod dag;
pub mod fasthash;
pub mod frame;
pub mod plan;
pub mod schedule;
pub mod solve;

use crate::lower::dag::{tree_op_count, Dag, Id, OpCount};
use crate::lower::plan::{det_expr, linearisation, FnDef, Item, Plan};
use crate::symbolic::derive::Derivation;
use crate::symbolic::mechanics::Plant;
use feedlin_model::System;

/// One function's shared computation: the DAG, one root per output entry (row-major), and the operation counts.
pub struct Lowered {
    pub dag: Dag,
    pub roots: Vec<Id>,
    pub ops: OpCount,
}

/// The plan's items in order, each with its lowered computation; laws, alphas and margins call other functions and have none.
pub struct LoweredPlan<'p> {
    pub items: Vec<(&'p Item, Option<Lowered>)>,
    /// Every solve the laws call ([`crate::lower::solve::solves`]).
    pub solves: crate::lower::solve::Solves,
    /// The table functions' arguments, shapes and docs, and each system's sizes, guard and determinant texts.
    pub frames: crate::lower::frame::Frames,
    /// The symbol table the DAGs' variables index (the model's, then the state rates), and the state rates in `[states]` order.
    pub syms: Vec<crate::front::model::Symbol>,
    pub xdot_syms: Vec<crate::expr::SymId>,
}

impl LoweredPlan<'_> {
    /// Operation counts of every lowered function, in plan order.
    pub fn ops(&self) -> Vec<OpCount> {
        self.items
            .iter()
            .filter_map(|(_, l)| l.as_ref().map(|l| l.ops.clone()))
            .collect()
    }

    /// [`LoweredPlan::ops`] as (function, operations as derived, operations after sharing), for the report.
    pub(crate) fn op_counts(&self) -> Vec<(String, usize, usize)> {
        self.ops()
            .into_iter()
            .map(|o| (o.name, o.before, o.after))
            .collect()
    }
}

/// Lowers every computed item of the plan.
pub fn lower<'p>(p: &Plant, d: &Derivation, plan: &'p Plan) -> LoweredPlan<'p> {
    let items = plan
        .items
        .iter()
        .map(|item| {
            let lowered = match item {
                Item::Matrix(f) => Some(matrix(p, d, f)),
                Item::BBeta(s) => Some(b_beta(p, d, *s)),
                Item::BBetaUDot => Some(b_beta_u_dot(p, d)),
                Item::BBetaRates => Some(b_beta_rates(p, d)),
                Item::ReferenceWithJacobian => Some(reference_with_jacobian(p, d)),
                Item::BBetaLeft => Some(b_beta_left(p, d)),
                Item::BLeftWDot => Some(b_left_w_dot(p, d)),
                Item::Det(s) => Some(det(p, d, *s)),
                Item::FactorMargin(s) => Some(factors(p, d, *s)),
                Item::Law(_) | Item::Alpha(_) | Item::Margin(_) => None,
            };
            (item, lowered)
        })
        .collect();
    LoweredPlan {
        items,
        solves: crate::lower::solve::solves(d, plan),
        frames: crate::lower::frame::frames(&p.model, d, plan),
        syms: d.syms.clone(),
        xdot_syms: d.xdot_syms.clone(),
    }
}

/// A DAG of expressions, one root each.
fn from_exprs<'e>(p: &Plant, exprs: impl Iterator<Item = &'e crate::expr::Expr>) -> (Dag, Vec<Id>) {
    let mut dag = Dag::with_inverse_mass(p.inverse_mass.clone());
    let roots = exprs.map(|e| dag.add_expr(e)).collect();
    (dag, roots)
}

/// Shares repeated pairs of factors and terms ([`Dag::share_common_pairs`]) and counts the operations.
fn counted(name: &str, before: usize, (mut dag, roots): (Dag, Vec<Id>)) -> Lowered {
    let roots = dag.share_common_pairs(&roots);
    let ops = OpCount {
        name: name.into(),
        before,
        after: dag.op_count(&roots),
    };
    Lowered { dag, roots, ops }
}

/// A matrix function: b_dot and beta_dot by forward mode on the DAG of b and beta, the others from their expressions.
fn matrix(p: &Plant, d: &Derivation, f: &FnDef) -> Lowered {
    let built = crate::lower::chain::directional(f.id.name(), p, d)
        .unwrap_or_else(|| from_exprs(p, f.exprs.iter()));
    counted(f.id.name(), f.exprs.iter().map(tree_op_count).sum(), built)
}

/// b and beta of one system together; the full system's by the chain rule on the plant's pieces where it applies.
fn b_beta(p: &Plant, d: &Derivation, s: System) -> Lowered {
    let fl = linearisation(d, s).expect("planned systems exist");
    let terms = || fl.b.iter().chain(fl.beta.iter().flatten());
    let chained = (s == System::Full)
        .then(|| crate::lower::chain::full_b_beta(p, d))
        .flatten();
    let built = chained.unwrap_or_else(|| from_exprs(p, terms().map(|t| &t.expr)));
    let before = terms().map(|t| tree_op_count(&t.expr)).sum();
    counted(&format!("{}b_beta", s.prefix()), before, built)
}

/// det beta of one system, from its factored form.
fn det(p: &Plant, d: &Derivation, s: System) -> Lowered {
    let det = &linearisation(d, s).expect("planned").det;
    let e = det_expr(det);
    counted(
        feedlin_model::Function::DetBeta(s).name(),
        tree_op_count(&det.expr),
        from_exprs(p, std::iter::once(&e)),
    )
}

/// The singular factors of one system's det beta, one root each (the guard of its laws).
fn factors(p: &Plant, d: &Derivation, s: System) -> Lowered {
    let det = &linearisation(d, s).expect("planned").det;
    let exprs: Vec<&crate::expr::Expr> = det.singular_factors().map(|f| &f.expr).collect();
    let name = format!("{}singular_factor_margin", s.prefix());
    counted(
        &name,
        exprs.iter().map(|e| tree_op_count(e)).sum(),
        from_exprs(p, exprs.into_iter()),
    )
}

/// Operations of expression trees as derived.
fn tree_ops<'t>(terms: impl Iterator<Item = &'t crate::symbolic::derive::Term>) -> usize {
    terms.map(|t| tree_op_count(&t.expr)).sum()
}

/// The plant's (b + beta u)' along xdot in one forward-mode pass; "before" is what b_dot and beta_dot cost separately plus the product beta_dot u.
fn b_beta_u_dot(p: &Plant, d: &Derivation) -> Lowered {
    let nu = p.model.inputs.len();
    let before = tree_ops(d.b_dot.iter()) + tree_ops(d.beta_dot.iter().flatten()) + 2 * nu * nu;
    counted(
        "b_beta_u_dot",
        before,
        crate::lower::chain::b_beta_u_dot(p, d),
    )
}

/// The plant's b, beta, b', beta' along x' = f + G d(x_a) from one DAG.
fn b_beta_rates(p: &Plant, d: &Derivation) -> Lowered {
    let before = tree_ops(d.plant.b.iter().chain(d.plant.beta.iter().flatten()))
        + tree_ops(d.b_dot.iter())
        + tree_ops(d.beta_dot.iter().flatten());
    let built = crate::lower::chain::b_beta_rates(p, d).expect("planned for models with actuators");
    counted("b_beta_rates", before, built)
}

/// The plant's b and beta's left factor L from one DAG; "before" is b and L as derived.
fn b_beta_left(p: &Plant, d: &Derivation) -> Lowered {
    let split = d.plant_split.as_ref().expect("planned for a split beta");
    let terms = || d.plant.b.iter().chain(split.l.iter().flatten());
    counted(
        "b_beta_left",
        tree_ops(terms()),
        from_exprs(p, terms().map(|t| &t.expr)),
    )
}

/// (b + L w)' along xdot in one forward-mode pass; "before" as for [`b_beta_u_dot`].
fn b_left_w_dot(p: &Plant, d: &Derivation) -> Lowered {
    let nu = p.model.inputs.len();
    let before = tree_ops(d.b_dot.iter()) + tree_ops(d.beta_dot.iter().flatten()) + 2 * nu * nu;
    let built = crate::lower::chain::b_left_w_dot(p, d).expect("planned for a split beta");
    counted("b_left_w_dot", before, built)
}

/// The reference map and its Jacobian from one DAG.
fn reference_with_jacobian(p: &Plant, d: &Derivation) -> Lowered {
    let (r, j) = d
        .act
        .as_ref()
        .and_then(|a| a.reference.as_ref())
        .expect("planned for models with a reference map");
    let terms = || r.iter().chain(j.iter().flatten());
    let built = from_exprs(p, terms().map(|t| &t.expr));
    counted("reference_with_jacobian", tree_ops(terms()), built)
}
