//! The pattern-specialised solves a module carries and which of them each law calls.

use super::*;
use crate::lower::solve::{Solve, Solves};

/// The unrolled solves (codegen/src/backend/rust/lu.rs): a dense `lu_solveN` per law size and a pattern-specialised `PREFIXbeta_solve` for a system whose beta has structural zeros.
/// Models with the two-stage fused functions also get `beta_factor_solve` and its `BetaLu` (one factorisation of the plant's beta for the law's u and u').
pub(super) fn solve_items(cx: &Cx, solves: &Solves) -> Vec<TokenStream> {
    let mut items: Vec<TokenStream> = solves
        .dense_sizes()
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
    for x in solves.systems.iter().filter(|x| x.solve == Solve::Pattern) {
        let what = format!("the {}'s beta", describe(x.system));
        items.push(crate::backend::rust::lu::solve_tokens(
            &x.pattern,
            &pattern_solve_name(x.system),
            &what,
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
    }
    // The two-stage law's factor-once solve, beside its other fused functions.
    if let Some(plant_pat) = &solves.factor_once {
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            plant_pat,
            &format_ident!("beta_factor_solve"),
            &format_ident!("BetaLu"),
            &format!("the {}'s beta", describe(System::Plant)),
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
    }
    // The split beta = L K's two factorisations, for the two-stage kernels.
    if let Some((lp, kp)) = &solves.split {
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            lp,
            &format_ident!("left_factor_solve"),
            &format_ident!("LeftLu"),
            "the left factor L of the plant's beta = L K (`b_beta_left`)",
            &cx.iface,
            &cx.ft,
            crate::backend::rust::lu::Flavour::Scalar,
        ));
        items.push(crate::backend::rust::lu::factor_solve_tokens(
            kp,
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

/// The two-stage kernels' calls (codegen/src/backend/rust/kernels.rs), for a model whose module has everything they use: the actuator subsystem's law,
/// the reference map with its Jacobian, and `beta_factor_solve` (the plant solve unrolled); f64 only, as the interface's slices are.
pub(super) fn kernel_spec(
    cx: &Cx,
    plan: &Plan,
    solves: &Solves,
) -> Option<crate::backend::rust::kernels::KernelSpec> {
    // f64 only: the kernel interface's slices are f64.
    let ready = !cx.f32 && solves.two_stage_kernels(plan);
    let guard = |s: System| {
        cx.frames
            .get(s)
            .is_some_and(|f| f.guarded)
            .then(|| format_ident!("{}singular_factor_margin", s.prefix()))
    };
    ready.then(|| crate::backend::rust::kernels::KernelSpec {
        plant_guard: guard(System::Plant),
        act_guard: guard(System::Actuator),
        act_solve: system_solve(cx, System::Actuator),
        split: solves.split.is_some(),
    })
}

/// `beta_solve`, `full_beta_solve`, `act_beta_solve`: the solve specialised for a system's beta pattern.
pub(super) fn pattern_solve_name(s: System) -> Ident {
    format_ident!("{}beta_solve", s.prefix())
}

/// The solve a system's law calls ([`crate::lower::solve::system_solve`]): pattern-specialised, dense unrolled or generic.
pub(super) fn system_solve(cx: &Cx, s: System) -> TokenStream {
    match cx.solves.of(s).expect("a solve for every planned system") {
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
