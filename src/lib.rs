//! feedlin runtime: drives the generated laws of any model that implements [`Model`] generically (evaluation, verification against finite differences, simulation) and holds the numerical tools around them.
//! The bundled models come with the default feature `bundled`; a downstream crate turns it off and passes its own `MODELS`.

#[cfg(feature = "cli")]
pub mod cli;
pub mod control;
pub mod estimate;
pub mod eval;
pub mod integrate;
/// Plants loaded at run time: a spec generated in-process, its code compiled to machine code at load time (feature `generator`).
#[cfg(feature = "generator")]
pub mod loaded;
pub mod plot;
pub mod point;
pub mod sim;
pub mod solve;
pub mod verify;

pub use feedlin_model::{
    self as model, Along, Arg, Args, Check, Estimation, FnInfo, Function, LawError, Measurement,
    Model, ModelInfo, System, Wrt,
};
pub use nalgebra;

/// The bundled models of this repository's models/ (feature `bundled`, on by default).
#[cfg(feature = "bundled")]
pub use feedlin_generated::MODELS;

/// The bundled model of this name.
#[cfg(feature = "bundled")]
pub fn find(name: &str) -> Option<&'static dyn Model> {
    find_in(MODELS, name)
}

/// The model of this name in a list of models (a downstream crate's `MODELS`, for example).
pub fn find_in(models: &[&'static dyn Model], name: &str) -> Option<&'static dyn Model> {
    models.iter().copied().find(|m| m.info().name == name)
}
