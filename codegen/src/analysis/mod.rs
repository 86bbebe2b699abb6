//! Numeric analysis of a derivation and its description for people: the zero dynamics at the operating point ([`zero_dynamics`]) and
//! the report ([`report`]).

pub mod determinant;
pub mod observability;
pub mod report;
pub mod zero_dynamics;
