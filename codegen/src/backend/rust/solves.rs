//! The pattern-specialised solves a module carries and which of them each law calls.

use super::*;

/// The unrolled solves (codegen/src/backend/rust/lu.rs): a dense `lu_solveN` per law size and a pattern-specialised `PREFIXbeta_solve` for a system whose beta has structural zeros.
/// Models with the two-stage fused functions also get `beta_factor_solve` and its `BetaLu` (one factorisation of the plant's beta for the law's u and u').
pub(super) fn solve_items(cx: &Cx, d: &Derivation, plan: &Plan) -> Vec<TokenStream> {
    let unrolled = |s: &&System| crate::lower::solve::worth_unrolling(&beta_pattern(d, **s));
    let sizes: std::collections::BTreeSet<usize> = plan
        .systems
        .iter()
        .filter(unrolled)
        .filter(|&&s| !crate::lower::solve::has_zeros(&beta_pattern(d, s)))
        .map(|&s| beta_shape(d, s).0)
        .collect();
    let mut items: Vec<TokenStream> = sizes
        .into_iter()
        .map(|n| {
            crate::backend::rust::lu::solve_tokens(
                &crate::lower::solve::dense(n),
                &crate::backend::rust::lu::solve_name(n),
                "",
                &cx.iface,
                &cx.ft,
                crate::backend::rust::lu::Flavour::Scalar,
            )
        })
        .collect();
    for &s in plan.systems.iter().filter(unrolled) {
        let pat = beta_pattern(d, s);
        let what = format!("the {}'s beta", describe(s));
        if crate::lower::solve::has_zeros(&pat) {
            items.push(crate::backend::rust::lu::solve_tokens(
                &pat,
                &pattern_solve_name(s),
                &what,
                &cx.iface,
                &cx.ft,
                crate::backend::rust::lu::Flavour::Scalar,
            ));
        }
    }
    // The two-stage law's factor-once solve, beside its other fused functions.
    let two_stage = plan.items.iter().any(|i| matches!(i, Item::BBetaRates));
    let plant_pat = beta_pattern(d, System::Plant);
    if two_stage && crate::lower::solve::worth_unrolling(&plant_pat) {
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            &plant_pat,
            &format_ident!("beta_factor_solve"),
            &format_ident!("BetaLu"),
            &format!("the {}'s beta", describe(System::Plant)),
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
    }
    // The split beta = L K's two factorisations, for the two-stage kernels.
    if let Some((lp, kp)) = split_patterns(d, plan) {
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            &lp,
            &format_ident!("left_factor_solve"),
            &format_ident!("LeftLu"),
            "the left factor L of the plant's beta = L K (`b_beta_left`)",
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            &kp,
            &format_ident!("input_factor_solve"),
            &format_ident!("InputLu"),
            "the constant factor K = G[INPUT_ROWS, :] of the plant's beta = L K",
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
    }
    items
}

/// A matrix's structural pattern: true where an entry may be nonzero.
pub(super) type Pattern = Vec<Vec<bool>>;

/// The structural patterns of L and K where the plan has the split beta = L K and both solves unroll.
pub(super) fn split_patterns(d: &Derivation, plan: &Plan) -> Option<(Pattern, Pattern)> {
    if !plan.items.iter().any(|i| matches!(i, Item::BBetaLeft)) {
        return None;
    }
    let split = d.plant_split.as_ref()?;
    let lp: Pattern = split
        .l
        .iter()
        .map(|r| r.iter().map(|t| !t.expr.is_zero_literal()).collect())
        .collect();
    let kp: Pattern = split
        .rows
        .iter()
        .map(|&k| {
            d.g.iter()
                .map(|col| !col[k].expr.is_zero_literal())
                .collect()
        })
        .collect();
    (crate::lower::solve::worth_unrolling(&lp) && crate::lower::solve::worth_unrolling(&kp))
        .then_some((lp, kp))
}

/// The two-stage kernels' calls (codegen/src/backend/rust/kernels.rs), for a model whose module has everything they use: the actuator subsystem's law,
/// the reference map with its Jacobian, and `beta_factor_solve` (the plant solve unrolled); f64 only, as the interface's slices are.
pub(super) fn kernel_spec(
    cx: &Cx,
    d: &Derivation,
    plan: &Plan,
) -> Option<crate::backend::rust::kernels::KernelSpec> {
    let ready = !cx.f32
        && plan.items.iter().any(|i| matches!(i, Item::BBetaRates))
        && plan
            .items
            .iter()
            .any(|i| matches!(i, Item::ReferenceWithJacobian))
        && plan.systems.contains(&System::Actuator)
        && crate::lower::solve::worth_unrolling(&beta_pattern(d, System::Plant));
    let guard = |s: System| {
        crate::lower::plan::has_factor_margin(d, s)
            .then(|| format_ident!("{}singular_factor_margin", s.prefix()))
    };
    ready.then(|| crate::backend::rust::kernels::KernelSpec {
        plant_guard: guard(System::Plant),
        act_guard: guard(System::Actuator),
        act_solve: system_solve(cx, d, System::Actuator),
        split: split_patterns(d, plan).is_some(),
    })
}

pub(super) use crate::lower::solve::beta_pattern;

/// `beta_solve`, `full_beta_solve`, `act_beta_solve`: the solve specialised for a system's beta pattern.
pub(super) fn pattern_solve_name(s: System) -> Ident {
    format_ident!("{}beta_solve", s.prefix())
}

/// The solve a system's law calls ([`crate::lower::solve::system_solve`]): pattern-specialised, dense unrolled or generic.
pub(super) fn system_solve(cx: &Cx, d: &Derivation, s: System) -> TokenStream {
    match crate::lower::solve::system_solve(d, s) {
        crate::lower::solve::Solve::Pattern => {
            let f = pattern_solve_name(s);
            quote!(#f)
        }
        crate::lower::solve::Solve::Dense(n) | crate::lower::solve::Solve::Generic(n) => {
            crate::backend::rust::lu::solve_path(n, &cx.iface)
        }
    }
}

pub(super) fn usize_tokens(v: usize) -> TokenStream {
    let l = Literal::usize_unsuffixed(v);
    quote!(#l)
}
