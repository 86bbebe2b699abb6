//! Backends: each prints the lowered functions of a model in one language, the Rust module ([`rust`]) and the C99 header and source
//! ([`c`]).

pub mod c;
pub mod rust;
