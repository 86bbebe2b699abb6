//! The lane sine and cosine of the f64 Rust output (issue 23): a function takes the sin and cos of all its angles that are inputs in
//! one `let ([s0, ..], [c0, ..]) = sincos_lanes([x_theta, ..]);` after its input loads (codegen/src/backend/rust/mod.rs `Cx::lower_stmts`), and
//! each module that does so carries one private copy of the text of codegen/src/backend/rust/sincos_lanes.rs ([`imp`]).

use proc_macro2::TokenStream;

/// The emitted text: `sincos_lanes`, its kernels and the cold path with std's `sin_cos`.
const TEXT: &str = include_str!("sincos_lanes.rs");

/// The cold path's call with std, and its replacement for no_std output (the libm crate, as the rest of that output calls it).
const STD_CALL: &str = "x[i].sin_cos()";
const LIBM_CALL: &str = "libm::sincos(x[i])";

/// The helper's items for one module; `libm`: the cold path calls the libm crate's `sincos` instead of std.
pub(crate) fn helper_tokens(libm: bool) -> TokenStream {
    assert_eq!(
        TEXT.matches(STD_CALL).count(),
        1,
        "one cold call in sincos_lanes.rs"
    );
    let text = if libm {
        TEXT.replace(STD_CALL, LIBM_CALL)
    } else {
        TEXT.to_string()
    };
    text.parse()
        .expect("codegen/src/backend/rust/sincos_lanes.rs is valid Rust")
}

/// The helper exactly as the std output emits it, compiled into the generator so that tests can evaluate it (codegen/tests/sincos_lanes.rs).
#[doc(hidden)]
pub mod imp {
    include!("sincos_lanes.rs");

    /// `sincos_lanes` for tests, behind a call.
    pub fn lanes<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
        sincos_lanes(x)
    }
}
