//! feedlin runtime: drives the compiled-in generated laws of every model generically (evaluation, verification against finite differences, simulation) and holds the numerical tools around them.

#[cfg(feature = "cli")]
pub mod cli;
pub mod eval;
pub mod integrate;
pub mod lqr;
pub mod lsdp;
pub mod plot;
pub mod point;
pub mod riccati;
pub mod sim;
pub mod statespace;
pub mod verify;

pub use feedlin_generated::{find, Args, LawError, Model, MODELS};
