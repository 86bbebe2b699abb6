//! The `feedlin-codegen` command-line contracts (DESIGN.md section 4): exit status and locations of spec errors, `report --json` on stdout, `emit` writing nothing on error.
//! Runs the binary only, so no symbolica in this test process.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c
}

fn err_fixtures() -> Vec<PathBuf> {
    feedlin_codegen::spec_files(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/err"))
        .unwrap()
}

#[test]
fn check_exits_1_with_a_path_line_col_location_for_every_spec_error() {
    for spec in err_fixtures() {
        let out = bin().arg("check").arg(&spec).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let is_warning_only = stderr.contains("warning:") && !stderr.contains("error:");
        if is_warning_only {
            assert!(
                out.status.success(),
                "{}: a warning must not fail",
                spec.display()
            );
            continue;
        }
        assert_eq!(out.status.code(), Some(1), "{}: {stderr}", spec.display());
        let name = spec.file_name().unwrap().to_string_lossy().to_string();
        let loc = stderr
            .lines()
            .find(|l| l.contains("--> ") && l.contains(&name))
            .unwrap_or_else(|| panic!("{}: no location in {stderr}", spec.display()));
        let tail: Vec<&str> = loc.rsplitn(3, ':').collect();
        assert!(
            tail.len() == 3
                && tail[0].trim().parse::<usize>().is_ok()
                && tail[1].parse::<usize>().is_ok(),
            "{}: location `{loc}` is not PATH:LINE:COL",
            spec.display()
        );
    }
}

#[test]
fn check_accepts_every_bundled_model() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let specs = feedlin_codegen::spec_files(&dir).unwrap();
    assert!(!specs.is_empty());
    let out = bin().arg("check").args(&specs).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn report_json_prints_one_json_object_on_stdout() {
    let out = bin()
        .args(["report", "models/trirotor.toml", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON object");
    assert_eq!(
        v["plant"]["relative_degrees"],
        serde_json::json!([2, 2, 2, 2, 2, 2])
    );
    assert_eq!(
        v["full"]["relative_degrees"],
        serde_json::json!([3, 3, 3, 3, 3, 3])
    );
    assert_eq!(v["plant"]["singular_set"], "cos(theta) = 0");
    assert!(v["operation_counts"]
        .as_array()
        .is_some_and(|a| !a.is_empty()));
}

#[test]
fn emit_writes_nothing_when_any_spec_fails() {
    let dir = std::env::temp_dir().join(format!("feedlin-emit-err-{}", std::process::id()));
    let bad = err_fixtures()
        .into_iter()
        .find(|p| p.ends_with("unknown_symbol.toml"))
        .unwrap();
    let out = bin()
        .arg("emit")
        .arg("models/two_link_arm.toml")
        .arg(&bad)
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        !dir.exists() || std::fs::read_dir(&dir).unwrap().next().is_none(),
        "files were written despite the error"
    );
}
