//! `[uncertainty]` entries whose draws could leave the quantity's domain are refused at their line (issue 31 item 3): a parameter
//! keeps its sign, a normal factor is not truncated noticeably, nothing beyond a million times nominal or the state limit.

use feedlin_codegen::generate;
use feedlin_codegen::symbolic::cas::Cas;

fn cart_pole_with(uncertainty: &str) -> String {
    let base = std::fs::read_to_string(format!(
        "{}/../models/cart_pole.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let i = base
        .find("[uncertainty]")
        .expect("cart_pole has [uncertainty]");
    // Keep everything before the table, then ours (the bundled table is the last one of the file).
    let rest = &base[i..];
    let end = rest[1..].find("\n[").map_or(base.len(), |j| i + 1 + j + 1);
    format!(
        "{}[uncertainty]\n{uncertainty}\n{}",
        &base[..i],
        &base[end.min(base.len())..]
    )
}

/// The error text for one `[uncertainty]` body, or None where it builds.
fn refusal(uncertainty: &str) -> Option<String> {
    let cas = Cas::acquire().unwrap();
    generate("cart_pole.toml", &cart_pole_with(uncertainty), &cas)
        .err()
        .map(|e| e.to_string())
}

#[test]
fn dispersions_that_can_flip_a_sign_or_leave_the_domain_are_refused_at_their_line() {
    for (entry, says) in [
        ("M = { uniform = [-1, 1] }", "not positive"),
        ("l = { uniform = [0, 0] }", "not positive"),
        ("l = { normal = [-1, 0] }", "mean factor -1 is not positive"),
        (
            "M = { normal = [1, 1e308] }",
            "more than a third of the mean",
        ),
        ("M = { normal = [1, 0.5] }", "more than a third of the mean"),
        ("m = { uniform = [0.5, 1e7] }", "beyond 1e6"),
        ("\"initial.theta\" = { normal = [0, 1e5] }", "state limit"),
    ] {
        let err = refusal(entry).unwrap_or_else(|| panic!("{entry} must be refused"));
        assert!(err.contains(says), "{entry}: {err}");
        assert!(err.contains("dispersion"), "{entry}: {err}");
        let text = cart_pole_with(entry);
        let line = text.lines().position(|l| l == entry).unwrap() + 1;
        assert!(
            err.contains(&format!("cart_pole.toml:{line}:")),
            "{entry} at line {line}: {err}"
        );
    }
}

#[test]
fn dispersions_that_keep_every_draw_in_the_domain_build() {
    for entry in [
        "M = { normal = [1, 0.3] }",
        "l = { uniform = [0.5, 2.0] }",
        "\"initial.theta\" = { uniform = [-0.3, 0.3] }",
    ] {
        assert_eq!(refusal(entry), None, "{entry}");
    }
}
