//! One item per plan entry: the matrix functions, the fused b and beta functions, the laws, the singularity guards and det beta.

use super::*;

/// `::feedlin_model::Arg::X` and friends.
pub(super) fn arg_tokens(a: Arg) -> TokenStream {
    let v = format_ident!("{}", format!("{a:?}"));
    quote!(::feedlin_model::Arg::#v)
}

/// `::feedlin_model::Function::Law(::feedlin_model::System::Plant)` and friends.
pub(super) fn function_tokens(f: Function) -> TokenStream {
    let dbg = format!("{f:?}");
    match dbg.split_once('(') {
        Some((v, s)) => {
            let (v, s) = (
                format_ident!("{}", v),
                format_ident!("{}", s.trim_end_matches(')')),
            );
            quote!(::feedlin_model::Function::#v(::feedlin_model::System::#s))
        }
        None => {
            let v = format_ident!("{}", dbg);
            quote!(::feedlin_model::Function::#v)
        }
    }
}

pub(super) fn check_tokens(c: &Check) -> TokenStream {
    use feedlin_model::{Along, Wrt};
    let (t, s) = (function_tokens(c.target), function_tokens(c.source));
    let (ti, si) = (c.target_idx, c.source_idx);
    let w = format_ident!(
        "{}",
        match c.wrt {
            Wrt::X => "X",
            Wrt::Xa => "Xa",
            Wrt::XXa => "XXa",
            Wrt::U => "U",
        }
    );
    let along = match c.along {
        Along::Unit(l) => quote!(::feedlin_model::Along::Unit(#l)),
        Along::Column(f, k) => {
            let f = function_tokens(f);
            quote!(::feedlin_model::Along::Column(#f, #k))
        }
        Along::Xdot => quote!(::feedlin_model::Along::Xdot),
    };
    quote!(::feedlin_model::Check { target: #t, target_idx: #ti, source: #s, source_idx: #si, wrt: ::feedlin_model::Wrt::#w, along: #along })
}

pub(super) fn used_args(dag: &Dag, roots: &[Id], syms: &[Symbol]) -> [bool; 7] {
    let mut used = [false; 7];
    for id in dag.reachable(roots) {
        if let Node::Var(k) = dag.nodes[id] {
            let a = match syms[k].kind {
                Kind::Param => Arg::P,
                Kind::State => Arg::X,
                Kind::Input => Arg::U,
                Kind::StateRate => Arg::Xdot,
                _ => Arg::Xa,
            };
            used[a as usize] = true;
        }
    }
    used
}

pub(super) fn formula_doc(f: &FnDef, syms: &[Symbol]) -> String {
    let mut lines = vec![];
    for (i, e) in f.exprs.iter().enumerate() {
        let text = pretty::full(&pretty::canonical(e, syms), syms);
        if text.len() <= 100 {
            let (r, c) = (i / f.cols, i % f.cols);
            let label = if f.cols == 1 {
                f.row_names.get(r).cloned().unwrap_or_default()
            } else {
                format!(
                    "{}, {}",
                    f.row_names.get(r).cloned().unwrap_or_default(),
                    f.col_names.get(c).cloned().unwrap_or_default()
                )
            };
            if text != "0" {
                lines.push(format!("- `{label}`: `{text}`"));
            }
        }
    }
    if lines.is_empty() {
        String::new()
    } else {
        format!(
            "\n\nEntries (row-major, zeros omitted; long ones left out):\n{}",
            lines.join("\n")
        )
    }
}

/// Plain argument names (`x, xa, p`) for calling another generated function.
pub(super) fn arg_names(args: &[Arg]) -> Vec<Ident> {
    args.iter().map(|a| format_ident!("{}", a.name())).collect()
}

/// Rows (outputs) and columns (inputs) of a system's beta.
pub(super) fn beta_shape(cx: &Cx, s: System) -> (usize, usize) {
    let f = cx.frames.system(s);
    (f.outputs, f.inputs)
}

/// A matrix function's item.
pub(super) fn matrix_item(cx: &Cx, f: &FnDef, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, vals) = cx.fill(dag, roots, &[(f.rows, f.cols)]);
    let ty = cx.matrix(f.rows, f.cols);
    let value = &vals[0];
    let name = format_ident!("{}", f.id.name());
    let params = cx.params(&f.args, &used);
    let shape = if f.cols == 1 {
        String::new()
    } else {
        " (row-major)".into()
    };
    let doc = docs(&format!(
        "{}\n\nShape {} x {}{shape}.{}\n\nSource: {}",
        f.doc,
        f.rows,
        f.cols,
        formula_doc(f, cx.syms),
        cx.spec_path
    ));
    quote! {
        #doc
        #[inline]
        pub fn #name(#(#params),*) -> #ty {
            #stmts
            #value
        }
    }
}

/// b and beta of one system together, sharing their subexpressions.
pub(super) fn b_beta_item(cx: &Cx, s: System, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let name = format!("{}b_beta", s.prefix());
    let used = used_args(dag, roots, cx.syms);
    let (rows, cols) = beta_shape(cx, s);
    let (stmts, vals) = cx.fill(dag, roots, &[(rows, 1), (rows, cols)]);
    let (bty, bval) = (cx.matrix(rows, 1), &vals[0]);
    let (betaty, betaval) = (cx.matrix(rows, cols), &vals[1]);
    let params = cx.params(&system_args(s), &used);
    let doc = docs(&format!(
        "b and beta of the {} evaluated together (shared subexpressions).\n\nSource: {}",
        describe(s),
        cx.spec_path
    ));
    let name = format_ident!("{}", name);
    quote! {
        #doc
        #[inline]
        pub fn #name(#(#params),*) -> (#bty, #betaty) {
            #stmts
            (#bval, #betaval)
        }
    }
}

/// `b_beta_left(x, p)`: b and the left factor L of beta = L K (K the rows `INPUT_ROWS` of the constant G), and `INPUT_ROWS`.
pub(super) fn b_beta_left_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let split = cx
        .frames
        .input_rows
        .as_ref()
        .expect("planned for a split beta");
    let names: Vec<&str> = split
        .iter()
        .map(|&k| cx.syms[cx.m.states[k]].name.as_str())
        .collect();
    let doc = format!(
        "b and the left factor L of the plant's beta = L K, evaluated together: the inputs enter through a constant G, so with K = G[INPUT_ROWS, :] (parameters only) L_ik = d phi_i / d x_k over the states {} (phi_i = L_f^(r_i - 1) h_i). The two-stage kernels factor K once per parameter set and solve with L, whose structural zeros beta lacks.",
        names.join(", ")
    );
    let f = Fused {
        name: "b_beta_left",
        doc: &doc,
        args: &[Arg::X, Arg::P],
        shapes: &[(nu, 1), (nu, nu)],
    };
    let item = fused_item(cx, f, l);
    let rows: Vec<Literal> = split
        .iter()
        .map(|&k| Literal::usize_unsuffixed(k))
        .collect();
    let rows_doc = docs(&format!("The states whose rates the inputs enter (the rows of G that are not identically zero): {}.", names.join(", ")));
    quote! {
        #rows_doc
        pub const INPUT_ROWS: [usize; NU] = [#(#rows),*];
        #item
    }
}

/// `b_left_w_dot(x, xdot, u, p)` with `u` standing for w = K u: (b + L w)' along xdot (codegen/src/lower/chain.rs).
pub(super) fn b_left_w_dot_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_left_w_dot",
        doc: "(b + L w)' along a state velocity for a fixed w, where beta = L K with the constant K = G[INPUT_ROWS, :] (`b_beta_left`): with `u` the vector w = K u this is b_dot(x, xdot) + beta_dot(x, xdot) u, what `b_beta_u_dot` gives, from a smaller forward-mode pass (neither G nor beta appears).",
        args: &[Arg::X, Arg::Xdot, Arg::U, Arg::P],
        shapes: &[(nu, 1)],
    };
    fused_item(cx, f, l)
}

/// `b_beta_u_dot(x, xdot, u, p)`: (b + beta u)' along xdot for a fixed u (codegen/src/lower/chain.rs), the plant's b_dot + beta_dot u in one function.
pub(super) fn b_beta_u_dot_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_beta_u_dot",
        doc: "(b + beta u)' along a state velocity for a fixed plant input u: b_dot(x, xdot) + beta_dot(x, xdot) u in one forward-mode pass, without forming beta_dot.\n\nWith xdot = x' this is b' + beta' u, what the two-stage law's u' = beta^-1 (v' - b' - beta' u) needs.",
        args: &[Arg::X, Arg::Xdot, Arg::U, Arg::P],
        shapes: &[(nu, 1)],
    };
    fused_item(cx, f, l)
}

/// A typed-only function returning matrices evaluated from one DAG (shared subexpressions): `shapes` (rows, cols) split the roots in order, each row-major; one shape returns the matrix, several a tuple.
pub(super) struct Fused<'a> {
    pub(super) name: &'a str,
    pub(super) doc: &'a str,
    pub(super) args: &'a [Arg],
    pub(super) shapes: &'a [(usize, usize)],
}

pub(super) fn fused_item(cx: &Cx, f: Fused, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, vals) = cx.fill(dag, roots, f.shapes);
    let tys: Vec<TokenStream> = f.shapes.iter().map(|&(r, c)| cx.matrix(r, c)).collect();
    let params = cx.params(f.args, &used);
    let doc = docs(&format!("{}\n\nSource: {}", f.doc, cx.spec_path));
    let id = format_ident!("{}", f.name);
    let (ty, value) = if tys.len() == 1 {
        (tys[0].clone(), vals[0].clone())
    } else {
        (quote!((#(#tys),*)), quote!((#(#vals),*)))
    };
    quote! {
        #doc
        #[inline]
        pub fn #id(#(#params),*) -> #ty {
            #stmts
            #value
        }
    }
}

/// `b_beta_rates(x, xa, p) -> (b, beta, b', beta')` along x' = f + G d(x_a) (codegen/src/lower/chain.rs).
pub(super) fn b_beta_rates_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_beta_rates",
        doc: "The plant's b and beta with their time derivatives b' and beta' along the plant velocity x' = f(x) + G(x) d(x_a) that the actuator state x_a drives, in one function (shared subexpressions; b' and beta' by forward mode on the DAG of b and beta).\n\nReturns (b, beta, b', beta'): everything the two-stage law takes from the plant besides its solves (u from beta u = v - b, u' from beta u' = v' - b' - beta' u), with the state's trigonometry computed once; the same numbers as `b_beta`, `b_dot(x, &xdot(x, &drive(xa, p), p), p)` and `beta_dot(..)`.",
        args: &[Arg::X, Arg::Xa, Arg::P],
        shapes: &[(nu, 1), (nu, nu), (nu, 1), (nu, nu)],
    };
    fused_item(cx, f, l)
}

/// `reference_with_jacobian(u, p) -> (y_a,d, d y_a,d / du)` from one DAG.
pub(super) fn reference_with_jacobian_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let (ma, nu) = (cx.m.act_inputs.len(), cx.m.inputs.len());
    let f = Fused {
        name: "reference_with_jacobian",
        doc: "The reference map y_a,d = reference(u) and its Jacobian d reference / d u together (shared subexpressions): the same numbers as `reference` and `reference_jacobian`.",
        args: &[Arg::U, Arg::P],
        shapes: &[(ma, 1), (ma, nu)],
    };
    fused_item(cx, f, l)
}

/// The law, alpha or margin of one system (they call `b_beta`).
pub(super) fn law_item(cx: &Cx, item: &Item) -> TokenStream {
    let s = match item {
        Item::Law(s) | Item::Alpha(s) | Item::Margin(s) => *s,
        _ => unreachable!("law_item takes laws"),
    };
    let args = system_args(s);
    let sig = cx.params(&args, &[true; 7]);
    let names = arg_names(&args);
    let (rows, cols) = beta_shape(cx, s);
    let (vty, uty) = (cx.vector(usize_tokens(rows)), cx.vector(usize_tokens(cols)));
    let (iface, ft) = (&cx.iface, &cx.ft);
    let bb = format_ident!("{}b_beta", s.prefix());
    // Unrolled LU per law size (codegen/src/backend/rust/lu.rs), emitted once per size by `emit`.
    let solve = system_solve(cx, s);
    let name = format_ident!("{}", item.id().expect("laws are table items").name());
    let what = describe(s);
    let sing = &cx.frames.system(s).singular_set;
    let tol = if cx.iface.is_empty() {
        "[`SINGULARITY_TOLERANCE`]".to_string()
    } else {
        "[`feedlin_model::SINGULARITY_TOLERANCE`]".to_string()
    };
    // Where det beta has state-dependent factors, the guard also checks them: the pivot ratio of a 1 x 1 or (permuted) diagonal beta is 1 however close to singular it is.
    let guarded = cx.frames.system(s).guarded;
    let fm = format_ident!("{}singular_factor_margin", s.prefix());
    let guard = if guarded {
        quote! {
            let fm = #fm(#(#names),*);
            if fm < #iface SINGULARITY_TOLERANCE {
                return Err(#iface LawError::Singular { margin: fm });
            }
        }
    } else {
        quote!()
    };
    let refuses = if guarded {
        format!("the singularity margin (the smaller of beta's LU pivot ratio after row equilibration and [`{fm}`]) is below {tol}")
    } else {
        format!("beta is numerically singular (LU pivot ratio after row equilibration below {tol})")
    };
    match item {
        Item::Law(_) => {
            let doc = docs(&format!("Feedback-linearising law of the {what}: the input u with beta u = v - b, so that y^(r) = v.\n\nReturns an error instead of NaN where {refuses}, or anything is not finite.\n\nSingular set: {sing}.\n\nSource: {}", cx.spec_path));
            quote! {
                #doc
                pub fn #name(#(#sig,)* v: &#vty) -> Result<#uty, #iface LawError> {
                    #guard
                    let (b, beta) = #bb(#(#names),*);
                    #solve(&beta, &(v - b))
                }
            }
        }
        Item::Alpha(_) => {
            let doc = docs(&format!("alpha = -beta^-1 b of the {what} (the law at v = 0; the paper writes u = alpha + beta^-1 v).\n\nReturns an error where {refuses}.\n\nSingular set: {sing}."));
            quote! {
                #doc
                pub fn #name(#(#sig),*) -> Result<#uty, #iface LawError> {
                    #guard
                    let (b, beta) = #bb(#(#names),*);
                    #solve(&beta, &(-b))
                }
            }
        }
        _ => {
            let (doc, body) = if guarded {
                (
                    format!("Scale-free distance of the {what}'s beta from singularity, in [0, 1]: the smaller of the LU pivot ratio of the row-equilibrated beta and [`{fm}`] (0 when singular). The laws refuse below {tol}.\n\nSingular set: {sing}."),
                    quote! {
                        let pivot = #iface margin(&#bb(#(#names),*).1);
                        let fm = #fm(#(#names),*);
                        if fm < pivot { fm } else { pivot }
                    },
                )
            } else {
                (
                    format!("Scale-free distance of the {what}'s beta from singularity: smallest over largest LU pivot magnitude of the row-equilibrated beta (0 when singular). The laws refuse below {tol}.\n\nSingular set: {sing}."),
                    quote!(#iface margin(&#bb(#(#names),*).1)),
                )
            };
            let doc = docs(&doc);
            quote! {
                #doc
                pub fn #name(#(#sig),*) -> #ft {
                    #body
                }
            }
        }
    }
}

/// The factor margin of one system: min over det beta's vanishing factors (positive exponent, state-dependent) of |factor| / its typical size, capped at 1.
pub(super) fn factor_margin_item(cx: &Cx, s: System, l: &Lowered) -> TokenStream {
    let factors = &cx.frames.system(s).guard_factors;
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, outs) = cx.lower(dag, roots);
    let params = cx.params(&system_args(s), &used);
    let id = format_ident!("{}singular_factor_margin", s.prefix());
    let ft = &cx.ft;
    let list: Vec<String> = factors
        .iter()
        .map(|(f, scale)| format!("`{f}` (typical size {scale:.4e})"))
        .collect();
    let checks = factors.iter().zip(&outs).map(|((_, scale), o)| {
        let inv = lit(1.0 / scale);
        quote! {
            let a = (#o).abs() * #inv;
            // A NaN factor counts as singular.
            if a < m || a.is_nan() {
                m = a;
            }
        }
    });
    let one = lit(1.0);
    let zero = lit(0.0);
    let doc = docs(&format!(
        "Singularity guard of the {}'s laws, in [0, 1]: the smallest |f_k(x)| / s_k over the state-dependent factors f_k of det beta with positive exponent, \
         each relative to its typical size s_k (its root mean square over the generator's probe points: states within +-[0.3, 1.5] in spec units, parameters within 40 % of their defaults), capped at 1; 0 where a factor is not finite.\n\n\
         Factors: {}.\n\nA factor margin of 1e-12 means a factor is 1e-12 of its typical size: the law's input grows like its reciprocal.\n\nSource: {}",
        describe(s),
        list.join(", "),
        cx.spec_path
    ));
    quote! {
        #doc
        #[inline]
        pub fn #id(#(#params),*) -> #ft {
            #stmts
            let mut m = #one;
            #(#checks)*
            if m.is_nan() { #zero } else { m }
        }
    }
}

/// det beta of one system from its factored form.
pub(super) fn det_item(cx: &Cx, s: System, l: &Lowered) -> TokenStream {
    let sys = cx.frames.system(s);
    let (dag, roots) = (&l.dag, &l.roots);
    let name = Function::DetBeta(s).name();
    let used = used_args(dag, roots, cx.syms);
    let (stmts, outs) = cx.lower(dag, roots);
    let o = &outs[0];
    let id = format_ident!("{}", name);
    let params = cx.params(&system_args(s), &used);
    let what = match s {
        System::Plant => "plant",
        System::Full => "full system",
        System::Actuator => "actuator subsystem",
    };
    let doc = docs(&format!(
        "det beta of the {what}, from its factored form: {}.\n\nSingular set: {}.\n\nSource: {}",
        sys.det, sys.singular_set, cx.spec_path
    ));
    let ft = &cx.ft;
    quote! {
        #doc
        pub fn #id(#(#params),*) -> #ft {
            #stmts
            #o
        }
    }
}
