//! Dynamic extension (issue 12): a quadrotor written independently of models/quadrotor.toml gets its thrust prolonged by two integrators automatically,
//! the bundled spec's stated [extension] agrees with the automatic algorithm, and a stated extension that leaves beta singular is a located spec error.

use feedlin_codegen::{error::Problem, generate, symbolic::cas::Cas};
use std::path::Path;

fn fixture(rel: &str) -> (String, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    (rel.to_string(), std::fs::read_to_string(path).unwrap())
}

fn bundled() -> (String, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/quadrotor.toml");
    (
        "models/quadrotor.toml".into(),
        std::fs::read_to_string(path).unwrap(),
    )
}

#[test]
fn an_independently_written_quadrotor_gets_thrust_prolonged_by_two_and_degrees_4_4_4_2() {
    let cas = Cas::acquire().unwrap();
    let (path, text) = fixture("tests/fixtures/extension/quadcopter_alt.toml");
    let g = generate(&path, &text, &cas).unwrap_or_else(|e| panic!("{e}"));
    let x = g
        .report
        .extension
        .as_ref()
        .expect("the plant's beta is singular everywhere, so it is extended");
    assert!(!x.stated);
    let counts: Vec<(&str, usize)> = x
        .integrators
        .iter()
        .map(|(n, k)| (n.as_str(), *k))
        .collect();
    assert_eq!(counts, [("Mx", 0), ("My", 0), ("Mz", 0), ("F", 2)]);
    assert_eq!(x.plant_relative_degrees, [2, 2, 2, 2]);
    assert_eq!(x.plant_rank, 2);
    assert_eq!(x.plant_nx + x.compensator.len(), 14);
    let comp: Vec<&str> = x.compensator.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(comp, ["F", "F_dot"]);
    assert_eq!(x.new_inputs, ["Mx", "My", "Mz", "F_ddot"]);
    assert_eq!(g.report.plant.relative_degrees, [4, 4, 4, 2]);
    assert_eq!(g.report.plant.zero_dynamics_dim, 0);
    // The singular set holds thrust = 0: F is a state factor of det beta with a positive power.
    assert!(
        g.report
            .plant
            .factors
            .iter()
            .any(|(f, p, s)| f == "F" && *p > 0 && *s),
        "det beta = {}",
        g.report.plant.det_factored
    );
    assert!(g.code.contains("pub mod extension"));
    let json = g.report.json();
    assert_eq!(json["extension"]["extended_states"], 14);
    assert_eq!(json["extension"]["steps"].as_array().unwrap().len(), 2);
}

#[test]
fn the_bundled_quadrotor_states_the_extension_the_automatic_algorithm_finds() {
    let cas = Cas::acquire().unwrap();
    let (path, text) = bundled();
    let g = generate(&path, &text, &cas).unwrap_or_else(|e| panic!("{e}"));
    let x = g.report.extension.as_ref().unwrap();
    assert!(x.stated);
    // The automatic algorithm ran too; a different choice would be a warning.
    assert_eq!(x.steps.len(), 2, "automatic steps: {:?}", x.steps);
    assert!(g.warnings.is_empty(), "{:?}", g.warnings);
    assert_eq!(x.summary(), "T prolonged by 2 integrators");
    assert_eq!(g.report.plant.relative_degrees, [4, 4, 4, 2]);
}

#[test]
fn a_stated_extension_that_leaves_beta_singular_is_an_error_at_the_extension_table() {
    let cas = Cas::acquire().unwrap();
    let (_, text) = bundled();
    let one = text.replace("\nT = 2 ", "\nT = 1 ");
    assert_ne!(one, text, "the bundled spec states `T = 2 ` in [extension]");
    let e = generate("quadrotor.toml", &one, &cas)
        .err()
        .expect("one integrator is not enough");
    let d = &e.0[0];
    assert!(
        matches!(d.problem, Problem::ExtendedSingularEverywhere),
        "{e}"
    );
    assert_eq!(d.loc.line_text.trim(), "[extension]", "{e}");
    assert!(
        d.notes
            .iter()
            .any(|n| n.contains("T = 1") && n.contains("[3, 3, 3, 2]")),
        "{e}"
    );
}

#[test]
fn an_extension_entry_for_an_unknown_input_is_located() {
    let cas = Cas::acquire().unwrap();
    let (_, text) = bundled();
    let bad = text.replace("\nT = 2 ", "\nthrust = 2 ");
    let e = generate("quadrotor.toml", &bad, &cas)
        .err()
        .expect("unknown input");
    assert!(
        matches!(&e.0[0].problem, Problem::ExtensionUnknownInput { name } if name == "thrust"),
        "{e}"
    );
    assert!(e.0[0].loc.line_text.starts_with("thrust = 2"), "{e}");
}
