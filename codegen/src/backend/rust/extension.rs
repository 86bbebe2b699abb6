//! Emission for dynamically extended models (beside [`crate::backend::rust`], which emits the extended model like any other): a `pub mod extension` with the compensator's
//! dimensions and names, its linear dynamics zeta' = A zeta + B w, and the maps between the extended state x_e = (x, zeta), the new inputs w and the plant's x and u.

use crate::symbolic::extend::{Extension, Source};
use proc_macro2::{Literal, TokenStream};
use quote::quote;

fn usize_lit(v: usize) -> Literal {
    Literal::usize_unsuffixed(v)
}

/// Tokens of one element of a source: `xe[k]` or `w[j]`.
fn source(s: Source) -> TokenStream {
    match s {
        Source::State(k) => {
            let k = usize_lit(k);
            quote!(xe[#k])
        }
        Source::Input(j) => {
            let j = usize_lit(j);
            quote!(w[#j])
        }
    }
}

/// Rows of A (nz x nz) and B (nz x nu) as literal arrays: row i has a 1 where zeta_i' reads.
fn ab(ext: &Extension) -> (Vec<TokenStream>, Vec<TokenStream>) {
    let nz = ext.compensator.len();
    let nu = ext.new_inputs.len();
    let row = |n: usize, one: Option<usize>| {
        let v = (0..n).map(|c| {
            if Some(c) == one {
                quote!(1.0)
            } else {
                quote!(0.0)
            }
        });
        quote!([#(#v),*])
    };
    let mut a = vec![];
    let mut b = vec![];
    for s in &ext.compensator_rate {
        let (ia, ib) = match *s {
            Source::State(k) => (Some(k - ext.plant_nx), None),
            Source::Input(j) => (None, Some(j)),
        };
        a.push(row(nz, ia));
        b.push(row(nu, ib));
    }
    (a, b)
}

/// Doc text with a leading space on every line, so the rendered `///` comments read naturally.
fn doc_text(s: &str) -> String {
    s.lines()
        .map(|l| {
            if l.is_empty() {
                String::new()
            } else {
                format!(" {l}")
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// A parameter name, underscored when the body does not read it (so the emitted code has no unused-variable warning).
fn param(name: &str, used: bool) -> proc_macro2::Ident {
    quote::format_ident!("{}{}", if used { "" } else { "_" }, name)
}

/// The `extension` module of an extended model.
pub fn tokens(ext: &Extension, spec_path: &str) -> TokenStream {
    let nz = usize_lit(ext.compensator.len());
    let pnx = usize_lit(ext.plant_nx);
    let pnu = usize_lit(ext.integrators.len());
    let input_names = ext.integrators.iter().map(|(n, _)| n.as_str());
    let input_descs = ext.plant_input_descriptions.iter().map(String::as_str);
    let counts = ext.integrators.iter().map(|(_, k)| usize_lit(*k));
    let comp_idx = ext.compensator.iter().map(|(k, _)| usize_lit(*k));
    let comp_names = ext.compensator.iter().map(|(_, n)| n.as_str());
    let u_elems = ext.plant_input.iter().map(|s| source(*s));
    let z_elems = ext.compensator_rate.iter().map(|s| source(*s));
    let (a_rows, b_rows) = ab(ext);
    let reads =
        |list: &[Source], state: bool| list.iter().any(|s| matches!(s, Source::State(_)) == state);
    let (u_xe, u_w) = (
        param("xe", reads(&ext.plant_input, true)),
        param("w", reads(&ext.plant_input, false)),
    );
    let (z_xe, z_w) = (
        param("xe", reads(&ext.compensator_rate, true)),
        param("w", reads(&ext.compensator_rate, false)),
    );
    let doc = doc_text(&format!(
        "Dynamic extension of the plant (Descusse and Moog 1985; Isidori, Nonlinear Control Systems, section 5.4): {}.\n\n\
         The model's state is x_e = (x, zeta): the {} plant states, then the compensator states zeta ({}).\n\
         Its inputs w are the new inputs ({}); the plant input u is read from x_e and w by [`plant_input`], and the controller integrates zeta' = A zeta + B w ([`compensator_xdot`]).\n\
         {}\n\nSource: {spec_path}",
        ext.summary(),
        ext.plant_nx,
        ext.compensator.iter().map(|(_, n)| n.as_str()).collect::<Vec<_>>().join(", "),
        ext.new_inputs.join(", "),
        if ext.stated { "The prolongation is stated in the spec's [extension] table." } else { "The prolongation was found automatically (the plant's decoupling matrix is singular at every state)." },
    ));
    quote! {
        #[doc = #doc]
        pub mod extension {
            // The parent's dimensions, and its `nalgebra` path where it imports one (a glob sees the parent's private imports).
            use super::*;
            /// Number of plant states: the first components of the extended state.
            pub const PLANT_NX: usize = #pnx;
            /// Number of plant inputs.
            pub const PLANT_NU: usize = #pnu;
            /// Number of compensator states.
            pub const NZ: usize = #nz;
            /// Plant input names in spec order.
            pub const PLANT_INPUT_NAMES: [&str; PLANT_NU] = [#(#input_names),*];
            /// Plant input descriptions in spec order.
            pub const PLANT_INPUT_DESCRIPTIONS: [&str; PLANT_NU] = [#(#input_descs),*];
            /// Integrators on each plant input.
            pub const INTEGRATORS: [usize; PLANT_NU] = [#(#counts),*];
            /// Indices of the compensator states in the extended state.
            pub const COMPENSATOR_STATES: [usize; NZ] = [#(#comp_idx),*];
            /// Names of the compensator states.
            pub const COMPENSATOR_STATE_NAMES: [&str; NZ] = [#(#comp_names),*];
            /// zeta' = A zeta + B w: A (row-major rows).
            pub const A: [[f64; NZ]; NZ] = [#(#a_rows),*];
            /// zeta' = A zeta + B w: B (row-major rows).
            pub const B: [[f64; NU]; NZ] = [#(#b_rows),*];

            /// The plant input u: prolonged inputs from their compensator state, the others equal to the new input.
            #[inline]
            pub fn plant_input(#u_xe: &nalgebra::SVector<f64, NX>, #u_w: &nalgebra::SVector<f64, NU>) -> nalgebra::SVector<f64, PLANT_NU> {
                nalgebra::SVector::<f64, PLANT_NU>::from_column_slice(&[#(#u_elems),*])
            }

            /// The compensator dynamics zeta' = A zeta + B w.
            #[inline]
            pub fn compensator_xdot(#z_xe: &nalgebra::SVector<f64, NX>, #z_w: &nalgebra::SVector<f64, NU>) -> nalgebra::SVector<f64, NZ> {
                nalgebra::SVector::<f64, NZ>::from_column_slice(&[#(#z_elems),*])
            }

            /// The plant state x: the first [`PLANT_NX`] components of x_e.
            #[inline]
            pub fn plant_state(xe: &nalgebra::SVector<f64, NX>) -> nalgebra::SVector<f64, PLANT_NX> {
                xe.fixed_rows::<PLANT_NX>(0).into_owned()
            }

            /// The extended state x_e = (x, zeta).
            #[inline]
            pub fn extended_state(x: &nalgebra::SVector<f64, PLANT_NX>, zeta: &nalgebra::SVector<f64, NZ>) -> nalgebra::SVector<f64, NX> {
                let mut xe = nalgebra::SVector::<f64, NX>::zeros();
                xe.fixed_rows_mut::<PLANT_NX>(0).copy_from(x);
                xe.fixed_rows_mut::<NZ>(PLANT_NX).copy_from(zeta);
                xe
            }
        }
    }
}
