//! The model's function table entries, its shape constants, `Params` and the support items (limits, scenario, dispersions).

use super::*;

/// The dispatch arm and the table entry of a table function.
pub(super) fn table_entry(
    cx: &Cx,
    item: &Item,
    index: usize,
) -> Option<(TokenStream, TokenStream)> {
    let id = item.id()?;
    let frame = cx.frames.function(id)?;
    let name = format_ident!("{}", id.name());
    let i = Literal::usize_unsuffixed(index);
    let args = frame.arg_list();
    let (rows, cols) = (frame.rows, frame.cols);
    let len = frame.out_len();
    let arm = match item {
        Item::Law(s) => {
            let call = cx.slice_args(&system_args(*s));
            let r = Literal::usize_unsuffixed(cx.frames.system(*s).outputs);
            let v = arg_tokens(Arg::V);
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let u = #name(#(#call,)* &a.vector::<#r>(#v)?)?;
                out.copy_from_slice(u.as_slice());
            })
        }
        Item::Alpha(_) => {
            let call = cx.slice_args(&args);
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let u = #name(#(#call),*)?;
                out.copy_from_slice(u.as_slice());
            })
        }
        Item::Margin(_) | Item::Det(_) => {
            let call = cx.slice_args(&args);
            quote!(#i => {
                ::feedlin_model::check_out(out, 1)?;
                out[0] = #name(#(#call),*);
            })
        }
        _ => {
            let call = cx.slice_args(&args);
            let c = Literal::usize_unsuffixed(cols);
            // The typed result is column-major; the table is row-major.
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let r = #name(#(#call),*);
                for (k, o) in out.iter_mut().enumerate() {
                    *o = r[(k / #c, k % #c)];
                }
            })
        }
    };
    let (fid, fname, doc) = (function_tokens(id), id.name(), &frame.doc);
    let argt: Vec<TokenStream> = args.iter().map(|&a| arg_tokens(a)).collect();
    let (r, c) = (
        Literal::usize_unsuffixed(rows),
        Literal::usize_unsuffixed(cols),
    );
    let info = quote!(::feedlin_model::FnInfo { id: #fid, name: #fname, doc: #doc, rows: #r, cols: #c, args: &[#(#argt),*] });
    Some((arm, info))
}

/// Names of a list of symbols, and their descriptions.
pub(super) fn names_and_descs(m: &Model, list: &[SymId]) -> (Vec<String>, Vec<String>) {
    (
        list.iter().map(|&k| m.sym_name(k).to_string()).collect(),
        list.iter().map(|&k| m.syms[k].desc.clone()).collect(),
    )
}

/// Dimension consts, names, relative degrees and `Params`.
pub(super) fn header_items(cx: &Cx, opts: &Options) -> TokenStream {
    let shapes = shape_consts(cx);
    let params = params_struct(cx, opts);
    quote!(#shapes #params)
}

/// Sizes, names, descriptions and relative degrees as constants.
pub(super) fn shape_consts(cx: &Cx) -> TokenStream {
    let m = cx.m;
    let n = |v: usize| Literal::usize_unsuffixed(v);
    let (nx, nu, na, nua, np) = (
        n(m.states.len()),
        n(m.inputs.len()),
        n(m.act_states.len()),
        n(m.act_inputs.len()),
        n(m.params.len()),
    );
    let (sn, sd) = names_and_descs(m, &m.states);
    let (inn, ind) = names_and_descs(m, &m.inputs);
    let (an, ad) = names_and_descs(m, &m.act_states);
    let (ain, _) = names_and_descs(m, &m.act_inputs);
    let outn: Vec<&str> = m.outputs.iter().map(|o| o.name.as_str()).collect();
    let outd: Vec<&str> = m.outputs.iter().map(|o| o.text.as_str()).collect();
    let aoutn: Vec<String> = m
        .actuators
        .as_ref()
        .map(|a| a.outputs.iter().map(|o| o.name.clone()).collect())
        .unwrap_or_default();
    let (pn, _) = names_and_descs(m, &m.params);
    let r: Vec<Literal> = cx
        .frames
        .system(System::Plant)
        .relative_degrees
        .iter()
        .map(|&x| n(x))
        .collect();
    quote! {
        /// Number of plant states.
        pub const NX: usize = #nx;
        /// Number of plant inputs (and outputs).
        pub const NU: usize = #nu;
        /// Number of actuator states (0 without actuators).
        pub const NA: usize = #na;
        /// Number of actuator inputs (0 without actuators).
        pub const NUA: usize = #nua;
        /// Number of parameters.
        pub const NP: usize = #np;
        /// State names, in spec order.
        pub const STATE_NAMES: [&str; NX] = [#(#sn),*];
        /// State descriptions with units.
        pub const STATE_DESCRIPTIONS: [&str; NX] = [#(#sd),*];
        /// Plant input names.
        pub const INPUT_NAMES: [&str; NU] = [#(#inn),*];
        /// Plant input descriptions with units.
        pub const INPUT_DESCRIPTIONS: [&str; NU] = [#(#ind),*];
        /// Output names.
        pub const OUTPUT_NAMES: [&str; NU] = [#(#outn),*];
        /// Output expressions as written in the spec.
        pub const OUTPUT_DESCRIPTIONS: [&str; NU] = [#(#outd),*];
        /// Actuator state names.
        pub const ACTUATOR_STATE_NAMES: [&str; NA] = [#(#an),*];
        /// Actuator state descriptions.
        pub const ACTUATOR_STATE_DESCRIPTIONS: [&str; NA] = [#(#ad),*];
        /// Actuator input names.
        pub const ACTUATOR_INPUT_NAMES: [&str; NUA] = [#(#ain),*];
        /// Actuator output names (what the inner loop tracks).
        pub const ACTUATOR_OUTPUT_NAMES: [&str; NUA] = [#(#aoutn),*];
        /// Parameter names.
        pub const PARAM_NAMES: [&str; NP] = [#(#pn),*];
        /// Relative degree of each output (plant).
        pub const RELATIVE_DEGREES: [usize; NU] = [#(#r),*];
    }
}

/// The `Params` struct with the spec's defaults and its slice conversions.
pub(super) fn params_struct(cx: &Cx, opts: &Options) -> TokenStream {
    let m = cx.m;
    let ft = &cx.ft;
    let pdef: Vec<TokenStream> = m.params.iter().map(|&k| lit(m.syms[k].default)).collect();
    let pfields: Vec<Ident> = m.params.iter().map(|&k| ident(m.sym_name(k))).collect();
    let pdocs: Vec<TokenStream> = m
        .params
        .iter()
        .map(|&k| {
            docs(&format!(
                "Parameter `{}` (spec default {}; {} line {}).",
                m.sym_name(k),
                m.syms[k].default,
                cx.spec_path,
                m.syms[k].line
            ))
        })
        .collect();
    let pidx: Vec<Literal> = (0..m.params.len()).map(Literal::usize_unsuffixed).collect();
    // A model without parameters never reads the slice.
    let p_arg = if m.params.is_empty() {
        format_ident!("_p")
    } else {
        format_ident!("p")
    };
    let serde = match opts.serde.as_deref() {
        None => quote!(),
        Some("") => quote!(#[derive(serde::Serialize, serde::Deserialize)]),
        Some(feature) => {
            quote!(#[cfg_attr(feature = #feature, derive(serde::Serialize, serde::Deserialize))])
        }
    };
    quote! {
        /// Parameters of the model, defaults from the spec.
        #[derive(Clone, Copy, Debug, PartialEq)]
        #serde
        pub struct Params {
            #(#pdocs pub #pfields: #ft,)*
        }
        impl Default for Params {
            fn default() -> Self {
                Params { #(#pfields: #pdef,)* }
            }
        }
        impl Params {
            /// Parameters from a slice in spec order (at least `NP` entries).
            pub fn from_slice(#p_arg: &[#ft]) -> Self {
                Params { #(#pfields: p[#pidx],)* }
            }
            /// Parameters as an array in spec order.
            pub fn to_array(&self) -> [#ft; NP] {
                [#(self.#pfields),*]
            }
        }
    }
}

/// The error type, tolerance and guarded solve inside the file, for standalone and f32 output; the same code as feedlin-model's, in the chosen float type.
pub(super) fn support_items(cx: &Cx) -> TokenStream {
    let src = include_str!("../../../../model/src/solve.rs");
    let body: String = src
        .lines()
        .filter(|l| !l.starts_with("//!") && !l.starts_with("use "))
        .collect::<Vec<_>>()
        .join("\n");
    let body = if cx.f32 {
        // Scale the tolerance with the float type's precision: the same multiple of the machine epsilon as f64's 1e-12.
        let tol = (1e-12 / f64::EPSILON * f64::from(f32::EPSILON)) as f32;
        body.replace("f64", "f32").replace(
            "pub const SINGULARITY_TOLERANCE: f32 = 1e-12;",
            &format!("pub const SINGULARITY_TOLERANCE: f32 = {tol:e};"),
        )
    } else {
        body
    };
    let body = body
        .replace("SMatrix<", &format!("{}::SMatrix<", cx.na))
        .replace("SVector<", &format!("{}::SVector<", cx.na))
        .replace("SVector::<", &format!("{}::SVector::<", cx.na));
    let code: TokenStream = body
        .parse()
        .expect("feedlin-model's solve.rs is valid Rust");
    let ft = &cx.ft;
    quote! {
        /// Why a law could not be evaluated.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub enum LawError {
            /// The decoupling matrix is numerically singular here; `margin` is its pivot ratio.
            Singular { margin: #ft },
            /// Some entry of b or beta is not finite (the state is on the singular set of the expressions themselves).
            NonFinite,
        }
        impl core::fmt::Display for LawError {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                match self {
                    LawError::Singular { margin } => write!(f, "decoupling matrix is singular here (singularity margin {margin:e} < {SINGULARITY_TOLERANCE:e})"),
                    LawError::NonFinite => write!(f, "b or beta is not finite here"),
                }
            }
        }
        impl core::error::Error for LawError {}
        #code
    }
}

/// `[actuators.limits]` as `feedlin_model::Limit` entries, for the runtime's input saturation and state stops.
pub(super) fn limit_tokens(m: &Model, rates: bool) -> Vec<TokenStream> {
    m.actuators
        .iter()
        .flat_map(|a| if rates { &a.rate_limits } else { &a.limits })
        .map(|l| {
            let on = if l.input {
                quote!(::feedlin_model::LimitOn::Input)
            } else {
                quote!(::feedlin_model::LimitOn::State)
            };
            let (index, min, max) = (Literal::usize_unsuffixed(l.index), lit(l.min), lit(l.max));
            quote!(::feedlin_model::Limit { on: #on, index: #index, min: #min, max: #max })
        })
        .collect()
}

/// The spec's `[scenario]` as a `feedlin_model::Scenario` (or `None`).
pub(super) fn scenario_tokens(m: &Model) -> TokenStream {
    match &m.scenario {
        None => quote!(None),
        Some(sc) => {
            let pairs = |v: &[(usize, f64)]| -> Vec<TokenStream> {
                v.iter()
                    .map(|&(i, x)| {
                        let (i, x) = (Literal::usize_unsuffixed(i), lit(x));
                        quote!((#i, #x))
                    })
                    .collect()
            };
            let (ini, rf, tr, wc) = (
                pairs(&sc.initial),
                pairs(&sc.reference),
                pairs(&sc.trim),
                pairs(&sc.crossover),
            );
            let t_end = match sc.t_end {
                Some(t) => {
                    let t = lit(t);
                    quote!(Some(#t))
                }
                None => quote!(None),
            };
            quote!(Some(::feedlin_model::Scenario { initial: &[#(#ini),*], reference: &[#(#rf),*], trim: &[#(#tr),*], crossover: &[#(#wc),*], t_end: #t_end }))
        }
    }
}

/// The spec's `[uncertainty]` as `feedlin_model::Dispersion` values.
pub(super) fn dispersion_tokens(m: &Model) -> Vec<TokenStream> {
    m.uncertainty
        .iter()
        .map(|d| {
            let on = if d.initial { quote!(Initial) } else { quote!(Param) };
            let (i, a, b, known) = (Literal::usize_unsuffixed(d.index), lit(d.a), lit(d.b), d.known);
            let dist = if d.normal {
                quote!(Normal { mean: #a, sd: #b })
            } else {
                quote!(Uniform { lo: #a, hi: #b })
            };
            quote!(::feedlin_model::Dispersion { on: ::feedlin_model::DispersionOn::#on, index: #i, distribution: ::feedlin_model::Distribution::#dist, known: #known })
        })
        .collect()
}
