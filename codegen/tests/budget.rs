//! The work budget and optional refinements (`Cas::tentatively`, used by the derivation's pruning of unused states): abandoned work must neither
//! count against a spec nor make its next read-back fail, or an optimisation could refuse a spec that was accepted without it.

use feedlin_codegen::expr::{Expr, SymId};
use feedlin_codegen::symbolic::cas::Cas;

/// (v0 + ... + v9)^40: an expansion of about 2e9 terms, far over the budget, so the CAS refuses to expand it and flags the budget.
fn too_big() -> Expr {
    let sum = Expr::Add((0..10).map(|k| Expr::Sym(SymId::new(k))).collect());
    Expr::Pow(Box::new(sum), Box::new(Expr::int(40)))
}

fn small() -> Expr {
    Expr::Add(vec![Expr::Sym(SymId::new(0)), Expr::int(1)])
}

#[test]
fn a_refused_expansion_fails_the_next_read_back_outside_a_refinement() {
    let cas = Cas::acquire().unwrap();
    cas.begin();
    let big = cas.atom(&too_big()).unwrap();
    assert!(
        !cas.expands_to_zero(&big),
        "a refused expansion is not a proof of zero"
    );
    let err = cas.expr(&cas.atom(&small()).unwrap()).unwrap_err();
    assert_eq!(err.code(), "work_budget", "{err}");
}

#[test]
fn a_refinement_that_hit_the_budget_is_abandoned_and_leaves_the_budget_as_it_was() {
    let cas = Cas::acquire().unwrap();
    cas.begin();
    let big = cas.atom(&too_big()).unwrap();
    // The refinement "succeeds" but refused an expansion on the way: it must be dropped.
    let r = cas.tentatively(|| Some(cas.expands_to_zero(&big)));
    assert_eq!(r, None);
    let back = cas.expr(&cas.atom(&small()).unwrap());
    assert!(
        back.is_ok(),
        "the read-back after an abandoned refinement failed: {back:?}"
    );
    // A refinement that gives up (None) is dropped too, and one that completes within the budget is kept.
    assert_eq!(cas.tentatively(|| None::<()>), None);
    assert_eq!(
        cas.tentatively(|| cas.expr(&cas.atom(&small()).unwrap()).ok().map(|_| 1)),
        Some(1)
    );
}
