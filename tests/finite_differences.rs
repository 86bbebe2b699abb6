//! Verification level 1: every generated function of every compiled-in model agrees with central finite differences of what it was derived from (no per-model code, so a new spec in models/ is covered automatically).

#[test]
fn every_generated_function_of_every_model_matches_finite_differences() {
    let mut failures = vec![];
    for m in feedlin::MODELS {
        let rows = feedlin::verify::verify(*m, 25, 0xC0FFEE)
            .unwrap_or_else(|e| panic!("{}: {e}", m.info().name));
        assert!(!rows.is_empty(), "{}: no checks ran", m.info().name);
        for r in rows.iter().filter(|r| !r.passed()) {
            failures.push(format!(
                "{} {}: worst relative error {:.3e} against {}",
                m.info().name,
                r.function,
                r.worst,
                r.against
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_function_in_the_table_is_checked_or_is_a_spec_primitive() {
    // Primitives come straight from the spec (f, h, drive, f_a, ...) or are the inputs of the relations; everything derived must have a row in the verification.
    const PRIMITIVES: &[&str] = &[
        "f",
        "xdot",
        "h",
        "drive",
        "fa",
        "ga",
        "big_f",
        "big_g",
        "reference",
        "act_t",
        "meas",
    ];
    for m in feedlin::MODELS {
        let info = m.info();
        let rows = feedlin::verify::verify(*m, 2, 1).unwrap();
        for f in info.functions {
            let checked = rows.iter().any(|r| r.function == f.name || r.function.split(", ").any(|n| n == f.name))
                // The margin is a property of beta, not a derived quantity with a finite-difference counterpart.
                || f.name.ends_with("singularity_margin")
                // With every relative degree 1, T is h itself (no Lie derivative below the degree): the spec's outputs.
                || (f.name == "t" && info.relative_degrees.iter().all(|&r| r == 1));
            assert!(
                checked || PRIMITIVES.contains(&f.name),
                "{}: function {} has no verification relation",
                info.name,
                f.name
            );
        }
    }
}
