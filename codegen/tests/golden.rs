//! Golden tests: emitted code for a small fixture spec, and the rendered diagnostics of every spec error kind (UPDATE_GOLDEN=1 rewrites the goldens).

use feedlin_codegen::{error::Problem, generate, symbolic::cas::Cas};
use std::path::{Path, PathBuf};

fn fixtures(kind: &str) -> Vec<PathBuf> {
    feedlin_codegen::spec_files(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(kind),
    )
    .unwrap()
}

fn compare(path: &Path, actual: &str) -> Result<(), String> {
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(path, actual).unwrap();
        return Ok(());
    }
    let expected = std::fs::read_to_string(path)
        .map_err(|e| {
            format!(
                "{}: {e} (run with UPDATE_GOLDEN=1 to create it)",
                path.display()
            )
        })?
        .replace("\r\n", "\n");
    if expected == actual {
        return Ok(());
    }
    let line = expected
        .lines()
        .zip(actual.lines())
        .position(|(a, b)| a != b)
        .unwrap_or(expected.lines().count().min(actual.lines().count()));
    Err(format!(
        "{} differs from the golden at line {}:\n  golden: {:?}\n  actual: {:?}\n(rerun with UPDATE_GOLDEN=1 if the change is intended, after the finite-difference tests pass)",
        path.display(),
        line + 1,
        expected.lines().nth(line),
        actual.lines().nth(line)
    ))
}

fn display(p: &Path) -> String {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    p.strip_prefix(&base).unwrap().display().to_string()
}

#[test]
fn emitted_code_of_the_fixture_matches_its_golden() {
    let cas = Cas::acquire().unwrap();
    for spec in fixtures("ok") {
        let text = std::fs::read_to_string(&spec).unwrap();
        let g = generate(&display(&spec), &text, &cas).unwrap_or_else(|e| panic!("{e}"));
        compare(&spec.with_extension("rs"), &g.code).unwrap();
    }
}

#[test]
fn every_spec_error_kind_renders_its_golden_message_and_location() {
    let cas = Cas::acquire().unwrap();
    let mut failures = vec![];
    for spec in fixtures("err") {
        let bytes = std::fs::read(&spec).unwrap();
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let decoded = feedlin_codegen::decode(&display(&spec), &bytes);
        let rendered = match decoded.and_then(|t| generate(&display(&spec), &t, &cas)) {
            Err(e) => e.to_string(),
            // A spec whose only finding is a warning (reference map not inverting the drive) renders the warning.
            Ok(g) if !g.warnings.is_empty() => g.warnings.iter().map(|w| w.to_string()).collect(),
            Ok(_) => {
                failures.push(format!("{} was accepted", spec.display()));
                continue;
            }
        };
        let expected_line = text
            .lines()
            .next()
            .and_then(|l| l.rsplit_once("reported at line "))
            .map(|(_, n)| {
                n.split(|c: char| !c.is_ascii_digit())
                    .next()
                    .unwrap_or("")
                    .to_string()
            });
        let located = rendered
            .lines()
            .find(|l| l.trim_start().starts_with("-->"))
            .unwrap_or("");
        if let Some(n) = expected_line.filter(|n| !n.is_empty()) {
            let at = located.rsplit(':').nth(1).unwrap_or("");
            // The fixture names the line its author expected; the generator may point at the entry itself rather than its table header one line above.
            let (want, got): (i64, i64) = (n.parse().unwrap(), at.parse().unwrap_or(-100));
            if (want - got).abs() > 1 {
                failures.push(format!(
                    "{}: reported at line {got}, fixture expects {want}\n{rendered}",
                    spec.display()
                ));
            }
        }
        if let Err(e) = compare(&spec.with_extension("stderr"), &rendered) {
            failures.push(e);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn all_errors_of_a_file_are_reported_at_once() {
    let cas = Cas::acquire().unwrap();
    let text = "[states]\nx = \"pos\"\nx = \"dup\"\n";
    // Invalid TOML (duplicate key) stops at the parser; use distinct faults instead.
    let _ = text;
    let text = "[parameters]\nk = 1\n[states]\nx = \"pos\"\nv = \"vel\"\n[inputs]\nu = \"force\"\n[dynamics]\nx = \"v + q\"\nv = \"u + (\"\n[outputs]\ny = \"x\"\n";
    let e = generate("multi.toml", text, &cas)
        .err()
        .expect("two faults");
    assert_eq!(e.0.len(), 2, "{e}");
    assert!(
        matches!(&e.0[0].problem, Problem::UnknownSymbol { symbol, .. } if symbol == "q")
            && e.0[0].loc.line == 9,
        "{e}"
    );
    assert!(
        matches!(e.0[1].problem, Problem::Syntax { .. }) && e.0[1].loc.line == 10,
        "{e}"
    );
}
