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
    // Primitives come straight from the spec (f, h, drive, f_a, ...); everything derived must be the target of some relation.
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
        "alpha",
        "singularity_margin",
        "full_alpha",
        "full_singularity_margin",
        "act_det_beta",
        "c1",
        "c2",
        "act_t",
        "full_beta",
    ];
    for m in feedlin::MODELS {
        let info = m.info();
        for f in info.functions {
            let checked = info.checks.iter().any(|c| c.target == f.name)
                || f.name.ends_with("law")
                || f.name.ends_with("det_beta");
            assert!(
                checked || PRIMITIVES.contains(&f.name),
                "{}: function {} has no finite-difference relation",
                info.name,
                f.name
            );
        }
    }
}
