//! The model's Model implementation, its module documentation, the plant's zero-dynamics function and the embedded report.

use super::*;

/// The `Model` implementation: the function table, the check relations and the slice-level dispatch.
pub(super) fn model_impl(
    cx: &Cx,
    plan: &Plan,
    doc: &str,
    spec_hash: &str,
    (kernels, lanes): (bool, bool),
) -> TokenStream {
    let m = cx.m;
    let kernels_method = kernel_methods(kernels, lanes);
    let (arms, infos) = function_table(cx, plan);
    let checks: Vec<TokenStream> = plan.checks.iter().map(check_tokens).collect();
    let n = |v: usize| Literal::usize_unsuffixed(v);
    let frames = cx.frames;
    let degrees = |s: System| -> Vec<Literal> {
        frames
            .get(s)
            .map(|f| f.relative_degrees.iter().map(|&x| n(x)).collect())
            .unwrap_or_default()
    };
    let (rf, ra) = (degrees(System::Full), degrees(System::Actuator));
    let has_act = frames.get(System::Full).is_some();
    let (has_c, has_ref) = (frames.has_c1c2, frames.has_reference);
    let [plant_det, plant_sing, plant_undef, full_det, full_sing, full_undef] =
        determinant_texts(frames);
    let zd = |s: System| n(frames.get(s).map_or(0, |f| f.zero_dynamics_dim));
    let (zd, zdf) = (zd(System::Plant), zd(System::Full));
    let pdef: Vec<TokenStream> = m.params.iter().map(|&k| lit(m.syms[k].default)).collect();
    let (name, spec_path) = (&m.name, cx.spec_path);
    let (limits, rate_limits) = (limit_tokens(m, false), limit_tokens(m, true));
    let scenario = scenario_tokens(m);
    let uncertainty = dispersion_tokens(m);
    let estimation_method = estimation::model_method(m);
    quote! {
        /// This model in the registry.
        pub struct ThisModel;
        /// The registry entry.
        pub static MODEL: ThisModel = ThisModel;
        static INFO: ::feedlin_model::ModelInfo = ::feedlin_model::ModelInfo {
            name: #name,
            doc: #doc,
            spec_path: #spec_path,
            spec_hash: #spec_hash,
            state_names: &STATE_NAMES,
            state_descriptions: &STATE_DESCRIPTIONS,
            input_names: &INPUT_NAMES,
            input_descriptions: &INPUT_DESCRIPTIONS,
            output_names: &OUTPUT_NAMES,
            actuator_state_names: &ACTUATOR_STATE_NAMES,
            actuator_state_descriptions: &ACTUATOR_STATE_DESCRIPTIONS,
            actuator_input_names: &ACTUATOR_INPUT_NAMES,
            actuator_output_names: &ACTUATOR_OUTPUT_NAMES,
            param_names: &PARAM_NAMES,
            param_defaults: &[#(#pdef),*],
            relative_degrees: &RELATIVE_DEGREES,
            full_relative_degrees: &[#(#rf),*],
            actuator_relative_degrees: &[#(#ra),*],
            has_actuators: #has_act,
            has_c1c2: #has_c,
            has_reference: #has_ref,
            zero_dynamics_dim: #zd,
            full_zero_dynamics_dim: #zdf,
            det_beta_factored: #plant_det,
            singular_set: #plant_sing,
            full_det_beta_factored: #full_det,
            full_singular_set: #full_sing,
            undefined_where: #plant_undef,
            full_undefined_where: #full_undef,
            report_text: REPORT_TEXT,
            report_json: REPORT_JSON,
            functions: &[#(#infos),*],
            checks: &[#(#checks),*],
            actuator_limits: &[#(#limits),*],
            actuator_rate_limits: &[#(#rate_limits),*],
            scenario: #scenario,
            uncertainty: &[#(#uncertainty),*],
        };
        /// Parameters from a slice, refusing a wrong length.
        fn params_from(p: &[f64]) -> Result<Params, ::feedlin_model::LawError> {
            if p.len() != NP {
                return Err(::feedlin_model::LawError::WrongLength { arg: ::feedlin_model::Arg::P, expected: NP, got: p.len() });
            }
            Ok(Params::from_slice(p))
        }
        impl ::feedlin_model::Model for ThisModel {
            fn info(&self) -> &'static ::feedlin_model::ModelInfo {
                &INFO
            }
            fn call(&self, which: usize, a: &::feedlin_model::Args<'_>, out: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
                match which {
                    #(#arms)*
                    _ => return Err(::feedlin_model::LawError::UnknownFunction(which)),
                }
                Ok(())
            }
            #kernels_method
            #estimation_method
        }
    }
}

/// The `Model` methods that hand out the two-stage kernels (and their two-lane version) where the module has them.
fn kernel_methods(kernels: bool, lanes: bool) -> TokenStream {
    let one = if kernels {
        crate::backend::rust::kernels::model_method()
    } else {
        quote!()
    };
    let two = if lanes {
        crate::backend::rust::kernels::lane_model_method()
    } else {
        quote!()
    };
    quote!(#one #two)
}

/// The dispatch arm and the `FnInfo` of every table item, in table order.
fn function_table(cx: &Cx, plan: &Plan) -> (Vec<TokenStream>, Vec<TokenStream>) {
    let (mut arms, mut infos) = (vec![], vec![]);
    for item in &plan.items {
        if let Some((arm, info)) = table_entry(cx, item, infos.len()) {
            arms.push(arm);
            infos.push(info);
        }
    }
    (arms, infos)
}

/// det beta, its singular set and where it is undefined, for the plant and the full system (empty where there is none).
fn determinant_texts(frames: &crate::lower::frame::Frames) -> [String; 6] {
    let text = |s: System, f: fn(&crate::lower::frame::SystemFrame) -> &String| {
        frames.get(s).map(|sf| f(sf).clone()).unwrap_or_default()
    };
    [
        text(System::Plant, |f| &f.det),
        text(System::Plant, |f| &f.singular_set),
        text(System::Plant, |f| &f.undefined_where),
        text(System::Full, |f| &f.det),
        text(System::Full, |f| &f.singular_set),
        text(System::Full, |f| &f.undefined_where),
    ]
}

/// Module documentation: what the model is, its dimensions, degrees, determinants and singular sets.
pub(crate) fn module_doc(
    m: &Model,
    frames: &crate::lower::frame::Frames,
    zd: &ZeroDynamics,
    spec_path: &str,
) -> String {
    let list = |ns: &[String], ds: &[String]| {
        ns.iter()
            .zip(ds)
            .map(|(a, b)| format!("`{a}` {b}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (sn, sd) = names_and_descs(m, &m.states);
    let (inn, ind) = names_and_descs(m, &m.inputs);
    let (an, ad) = names_and_descs(m, &m.act_states);
    let (ain, aind) = names_and_descs(m, &m.act_inputs);
    let outs = m
        .outputs
        .iter()
        .map(|o| format!("`{} = {}`", o.name, o.text))
        .collect::<Vec<_>>()
        .join(", ");
    let params = m
        .params
        .iter()
        .map(|&k| format!("`{}` = {}", m.sym_name(k), m.syms[k].default))
        .collect::<Vec<_>>()
        .join(", ");
    let actuators = match frames.get(System::Full) {
        Some(f) => format!(
            "\n- actuator states: {}\n- actuator inputs: {}\n- full-system relative degrees {:?}; det beta_f = {}\n- singular set of the classical (full-system) law: {}",
            list(&an, &ad),
            list(&ain, &aind),
            f.relative_degrees,
            f.det,
            f.singular_set
        ),
        None => String::new(),
    };
    let plant = frames.system(System::Plant);
    format!(
        "Model `{}` generated from `{spec_path}`.\n\n{}\n\n- states ({}): {}\n- inputs ({}): {}\n- outputs: {outs}\n- parameters: {params}\n- relative degrees {:?}, zero dynamics of dimension {}: {}\n- det beta = {}\n- singular set of the plant law: {}{}{actuators}",
        m.name,
        m.doc,
        m.states.len(),
        list(&sn, &sd),
        m.inputs.len(),
        list(&inn, &ind),
        plant.relative_degrees,
        plant.zero_dynamics_dim,
        zd.verdict(),
        plant.det,
        plant.singular_set,
        match plant.undefined_where.as_str() {
            "" => String::new(),
            u => format!("\n- undefined where {u} (a factor of det beta's denominator)"),
        },
    )
}

/// The plant's zero-dynamics vector field in its complementary coordinates (models with zero dynamics whose coordinates were found).
pub(super) fn zero_dynamics_items(cx: &Cx, zd: &ZeroDynamics) -> TokenStream {
    if zd.dimension == 0 || zd.coordinates.is_empty() {
        return quote!();
    }
    let m = cx.m;
    let idx: Vec<Literal> = zd
        .coordinates
        .iter()
        .filter_map(|c| m.states.iter().position(|&k| m.sym_name(k) == c))
        .map(Literal::usize_unsuffixed)
        .collect();
    let k = Literal::usize_unsuffixed(idx.len());
    let names = &zd.coordinates;
    let (vx, vk) = (cx.vector(quote!(NX)), cx.vector(quote!(#k)));
    let iface = &cx.iface;
    let coords_doc = docs(&format!(
        "The states completing the normal-form coordinates T(x) to a local diffeomorphism at the zero dynamics' equilibrium: eta = ({}).",
        names.join(", ")
    ));
    let doc = docs(&format!(
        "Zero dynamics of the plant: eta' for eta = ({}), under the law at v = 0 (u = alpha(x), so y^(r) = 0), i.e. the selected rows of f(x) + G(x) alpha(x). \
         On the manifold T(x) = T_ref (outputs held at a constant reference) this is eta' = q(T_ref, eta), the internal dynamics the law leaves free.\n\n\
         At the reference {}: {}.\n\nReturns an error where alpha does (the singular set).\n\nSource: {}",
        names.join(", "),
        zd.reference.iter().map(|(n, v)| format!("{n} = {v}")).collect::<Vec<_>>().join(", "),
        zd.verdict(),
        cx.spec_path
    ));
    quote! {
        #coords_doc
        pub const ZERO_DYNAMICS_COORDINATES: [&str; #k] = [#(#names),*];
        #doc
        pub fn zero_dynamics(x: &#vx, p: &Params) -> Result<#vk, #iface LawError> {
            let u = alpha(x, p)?;
            let xd = xdot(x, &u, p);
            Ok(<#vk>::from([#(xd[#idx]),*]))
        }
    }
}

/// The model's report (text and JSON) as constants, so the runtime's `report MODEL` needs no generator.
pub(crate) fn report_items(r: &crate::analysis::report::Report) -> TokenStream {
    let text = r.text();
    let json = serde_json::to_string_pretty(&r.json()).unwrap_or_default();
    quote! {
        /// What `feedlin-codegen report` prints for this spec (relative degrees, zero dynamics, factored determinants, singular sets, operation counts).
        pub const REPORT_TEXT: &str = #text;
        /// The same report as JSON (`feedlin-codegen report --json`).
        pub const REPORT_JSON: &str = #json;
    }
}
