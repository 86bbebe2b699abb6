//! The compiled-in models: one module per `models/*.toml`, generated at build time by `feedlin-codegen` into OUT_DIR, plus the interface the runtime uses to drive any of them generically.
//!
//! Each model module has typed, allocation-free functions on fixed-size nalgebra types (`f`, `g`, `h`, `t`, `b`, `beta`, `law`, ...), a `Params` struct with the spec's defaults, and a registry entry `MODEL` implementing [`Model`], which evaluates the same functions through slices.
//! The interface lives in `feedlin-model`; this crate is a user of `feedlin_codegen::Builder` like any other.

pub use feedlin_model::{
    margin, nalgebra, solve, Args, Check, FnInfo, Function, LawError, Limit, LimitOn, Model,
    ModelInfo, Scenario, System, SINGULARITY_TOLERANCE,
};

feedlin_model::include_models!();

/// A compiled-in model by name.
pub fn find(name: &str) -> Option<&'static dyn Model> {
    MODELS.iter().copied().find(|m| m.info().name == name)
}

/// The golden fixture of `codegen/tests/fixtures/ok/`, compiled against this interface with warnings denied: emitted code must build cleanly (STYLE.md level 2).
#[cfg(test)]
#[deny(warnings)]
#[allow(
    non_snake_case,
    clippy::all,
    reason = "generated code: spec names and long expressions"
)]
pub mod golden_pendulum {
    include!("../../codegen/tests/fixtures/ok/pendulum.rs");

    #[test]
    fn golden_fixture_compiles_without_warnings_and_its_law_linearises() {
        let p = Params::default();
        let x = ::feedlin_model::nalgebra::SVector::<f64, NX>::new(0.3, -0.2);
        let v = ::feedlin_model::nalgebra::SVector::<f64, 1>::new(0.7);
        let u = law(&x, &p, &v).unwrap();
        // theta'' = omega' from the dynamics must equal v.
        let xd = xdot(&x, &u, &p);
        assert!(
            (xd[1] - v[0]).abs() < 1e-12,
            "theta'' = {} but v = {}",
            xd[1],
            v[0]
        );
    }
}
