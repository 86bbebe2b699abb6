//! The front end: the spec's TOML read into located tables ([`spec`]), then resolved into the validated [`model::Model`] every later
//! stage works on (names, expressions parsed and substituted, scenario, dispersions, mechanics tables, measurements).

pub mod measurements;
pub mod model;
pub mod spec;
