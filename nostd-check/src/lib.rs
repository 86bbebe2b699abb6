//! The tri-rotor's laws as a firmware crate gets them: emitted `--standalone --no-std`, in f64 ([`f64`]) and f32 ([`f32`]), compiled under `#![no_std]`.
//! `tests/nostd.rs` of the workspace compares them with the std build.

#![no_std]

/// The laws in double precision.
pub mod f64 {
    include!(concat!(env!("OUT_DIR"), "/f64/feedlin_models.rs"));
}

/// The laws in single precision.
pub mod f32 {
    include!(concat!(env!("OUT_DIR"), "/f32/feedlin_models.rs"));
}
