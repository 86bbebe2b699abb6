//! Backends: each turns the lowered functions of a model into something that runs: the Rust module ([`rust`]), the C99 header and
//! source ([`c`]), and the instruction program the run-time evaluator interprets ([`program`], for specs loaded without compiling).

pub mod c;
pub mod program;
pub mod rust;
