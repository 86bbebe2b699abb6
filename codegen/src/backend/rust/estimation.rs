//! The `feedlin_model::Model::estimation` method of a model with measurements: the sensors and noise intensities the runtime's filter
//! reads.

use crate::front::model::Model;

/// The `feedlin_model::Model::estimation` method of a model with measurements (nothing for the others, whose code stays as it was).
pub(crate) fn model_method(m: &Model) -> proc_macro2::TokenStream {
    use proc_macro2::Literal;
    use quote::quote;
    let Some(est) = &m.estimation else {
        return quote!();
    };
    let sensors = est.measurements.iter().map(|s| {
        let (name, expr, sd) = (&s.name, &s.text, Literal::f64_suffixed(s.sd));
        quote!(::feedlin_model::Measurement { name: #name, expr: #expr, sd: #sd })
    });
    let noise = est.process_noise.iter().map(|&(i, q)| {
        let (i, q) = (Literal::usize_unsuffixed(i), Literal::f64_suffixed(q));
        quote!((#i, #q))
    });
    quote! {
        fn estimation(&self) -> Option<&'static ::feedlin_model::Estimation> {
            static ESTIMATION: ::feedlin_model::Estimation = ::feedlin_model::Estimation {
                measurements: &[#(#sensors),*],
                process_noise: &[#(#noise),*],
            };
            Some(&ESTIMATION)
        }
    }
}
