//! The two-lane module: every typed function of the model evaluated for two parameter sets at once, and the lane sine and cosine of pairs.

use super::*;

/// [`Cx::lanes_call`] in two-lane output: one `sincos_lanes` call per lane over that lane's angles, then each sine and cosine put back
/// together as an `F2`. Not one call over both lanes: `sincos_lanes` picks its range reduction for all the angles of a call together,
/// so each lane must be grouped as the f64 function groups it to get its bits. (A helper that shares one kernel call between the lanes
/// where both take the same path executed as many instructions on the tri-rotor's campaign run, so it was dropped.)
pub(super) fn lanes_sincos_f2(
    ss: &[TokenStream],
    cs: &[TokenStream],
    args: &[TokenStream],
    ft: &TokenStream,
) -> TokenStream {
    let lane_name = |name: &TokenStream, l: usize| -> TokenStream {
        if name.to_string() == "_" {
            quote!(_)
        } else {
            let id = format_ident!("{}_{}", name.to_string(), l);
            quote!(#id)
        }
    };
    let mut calls = vec![];
    for l in 0..2usize {
        let li = Literal::usize_unsuffixed(l);
        let a: Vec<TokenStream> = args.iter().map(|a| quote!(#a.lane(#li))).collect();
        let sl: Vec<TokenStream> = ss.iter().map(|n| lane_name(n, l)).collect();
        let cl: Vec<TokenStream> = cs.iter().map(|n| lane_name(n, l)).collect();
        calls.push(quote!(let ([#(#sl),*], [#(#cl),*]) = super::sincos_lanes([#(#a),*]);));
    }
    let mut join = vec![];
    for name in ss.iter().chain(cs) {
        if name.to_string() != "_" {
            let (l0, l1) = (lane_name(name, 0), lane_name(name, 1));
            join.push(quote!(let #name = #ft::new(#l0, #l1);));
        }
    }
    quote!(#(#calls)* #(#join)*)
}

/// `pub mod lanes`: the functions the two-stage kernels call, in two-lane output (every value an `F2`, lane k of run k), the lane
/// `Params`, and `Kernels2` ([`crate::backend::rust::kernels::lane_items`]). The solves and guards stay the f64 module's, called lane by lane.
pub(super) fn lane_module(
    cx: &Cx,
    lowered: &LoweredPlan,
    spec: &crate::backend::rust::kernels::KernelSpec,
) -> TokenStream {
    let ft = quote!(::feedlin_model::F2);
    let lx = Cx {
        syms: cx.syms,
        m: cx.m,
        xdot_syms: cx.xdot_syms,
        frames: cx.frames,
        solves: cx.solves,
        ft: ft.clone(),
        na: cx.na.clone(),
        iface: cx.iface.clone(),
        libm: cx.libm,
        f32: false,
        spec_path: cx.spec_path,
        sincos_kernel_used: Default::default(),
        two_lane: true,
    };
    use feedlin_model::{Function as F, System as S};
    let wanted = [F::H, F::Xdot, F::Drive, F::T(S::Actuator), F::Fa, F::Ga];
    let mut items = vec![];
    for (item, l) in &lowered.items {
        let Some(l) = l else { continue };
        items.push(match item {
            Item::Matrix(f) if wanted.contains(&f.id) => matrix_item(&lx, f, l),
            Item::BBeta(s @ (System::Plant | System::Actuator)) => b_beta_item(&lx, *s, l),
            Item::BBetaUDot if !spec.split => b_beta_u_dot_item(&lx, l),
            Item::ReferenceWithJacobian => reference_with_jacobian_item(&lx, l),
            Item::BBetaLeft if spec.split => {
                let nu = cx.m.inputs.len();
                let f = Fused {
                    name: "b_beta_left",
                    doc: "`super::b_beta_left` on two lanes.",
                    args: &[Arg::X, Arg::P],
                    shapes: &[(nu, 1), (nu, nu)],
                };
                fused_item(&lx, f, l)
            }
            Item::BLeftWDot if spec.split => b_left_w_dot_item(&lx, l),
            _ => continue,
        });
    }
    if lx.sincos_kernel_used.get() {
        cx.sincos_kernel_used.set(true);
    }
    items.extend(lane_solves(cx, &lowered.solves, spec, &ft));
    let m = cx.m;
    let pfields: Vec<Ident> = m.params.iter().map(|&k| ident(m.sym_name(k))).collect();
    let kernels = crate::backend::rust::kernels::lane_items(spec);
    quote! {
        /// The two-stage kernels for two runs at once (`Kernels2`, `feedlin_model::TwoStageKernels2`): the functions they call on
        /// `F2` values whose lane k belongs to run k, each lane computing exactly the f64 function's bits (the same operations in the
        /// same order; sine and cosine by the module's `sincos_lanes` over both lanes, the other transcendental functions lane by lane).
        pub mod lanes {
            use super::{NA, NU, NUA, NX};
            use ::feedlin_model::F2;

            /// Two runs' parameters: lane k of each field is run k's.
            #[derive(Clone, Copy, Debug)]
            pub struct Params {
                #(pub #pfields: #ft,)*
            }

            impl Params {
                /// Lane 0 from `a`, lane 1 from `b`.
                pub fn from_pair(a: &super::Params, b: &super::Params) -> Params {
                    Params { #(#pfields: F2::new(a.#pfields, b.#pfields),)* }
                }
            }

            #(#items)*

            #kernels
        }
    }
}

/// The solves the kernels call, on lanes (crate::backend::rust::lu::Flavour::Lanes): the plant's factor-once solve and the actuator
/// law's where unrolled.
fn lane_solves(
    cx: &Cx,
    solves: &crate::lower::solve::Solves,
    spec: &crate::backend::rust::kernels::KernelSpec,
    ft: &TokenStream,
) -> Vec<TokenStream> {
    let mut items = vec![];
    let lane_solve = |pat: &[Vec<bool>], name: &str, ty: &str, what: &str| {
        crate::backend::rust::lu::factor_solve_tokens(
            pat,
            &format_ident!("{}", name),
            &format_ident!("{}", ty),
            what,
            &cx.iface,
            ft,
            crate::backend::rust::lu::Flavour::Lanes,
        )
    };
    if spec.split {
        let (lp, _) = solves
            .split
            .as_ref()
            .expect("a split kernel set has both patterns");
        items.push(lane_solve(
            lp,
            "left_factor_solve",
            "LeftLu",
            "L of the plant's beta = L K, on two lanes",
        ));
    } else {
        items.push(lane_solve(
            solves
                .factor_once
                .as_ref()
                .expect("kernels factor the plant's beta once"),
            "beta_factor_solve",
            "BetaLu",
            "the plant's beta, on two lanes",
        ));
    }
    // The actuator law's solve under the f64 module's name (`spec.act_solve`): pattern-specialised, or dense (`lanes_ready`: unrolled).
    let act = solves
        .systems
        .iter()
        .find(|x| x.system == System::Actuator)
        .expect("kernels need the actuator law");
    let (pat, name, what) = if act.solve == crate::lower::solve::Solve::Pattern {
        (
            act.pattern.clone(),
            pattern_solve_name(System::Actuator),
            "the actuators' beta, on two lanes",
        )
    } else {
        (
            crate::lower::solve::dense(act.pattern.len()),
            crate::backend::rust::lu::solve_name(act.pattern.len()),
            "",
        )
    };
    items.push(crate::backend::rust::lu::solve_tokens(
        &pat,
        &name,
        what,
        &cx.iface,
        ft,
        crate::backend::rust::lu::Flavour::Lanes,
    ));
    items
}
