//! The `feedlin-codegen` command-line contracts (DESIGN.md sections 4 and 4b): help and version everywhere, exit 0/1/2, locations of spec errors, `--json` on stdout, `emit` writing nothing on error, `new` templates that check.
//! Runs the binary only, so no symbolica in this test process.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c
}

fn bin_no_args() -> std::process::Output {
    bin().output().unwrap()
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
    assert_eq!(v["plant"]["undefined_where"], "cos(theta) = 0");
    assert_eq!(v["full"]["zero_dynamics"]["minimum_phase"], true);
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

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn every_subcommand_answers_help_and_version_with_exit_0() {
    for sub in ["check", "emit", "report", "new", "completions"] {
        for flag in ["--help", "-h"] {
            let out = bin().args([sub, flag]).output().unwrap();
            let s = text(&out.stdout);
            assert_eq!(out.status.code(), Some(0), "{sub} {flag}");
            assert!(
                s.contains("Usage: feedlin-codegen ") && s.contains("Examples:"),
                "{sub}: {s}"
            );
        }
    }
    let out = bin().arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let out = bin().arg("--version").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(
        text(&out.stdout).trim(),
        format!("feedlin-codegen {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn usage_errors_exit_2_with_a_reason_and_a_hint() {
    // No arguments at all: the help on stderr, exit 2 (as cargo does).
    let out = bin_no_args();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("Usage:") && out.stdout.is_empty());
    let cases: Vec<Vec<&str>> = vec![
        vec!["bogus"],
        vec!["check"],
        vec!["emit", "models/trirotor.toml"],
        vec!["emit", "models/trirotor.toml", "--out-dir", ""],
        vec!["check", "models/trirotor.toml", "--out-dir", "x"],
        vec!["report"],
        vec!["report", "models/trirotor.toml", "models/maglev.toml"],
        vec!["new"],
        vec!["new", "Bad-Name", "--dir", "/nonexistent-feedlin"],
        vec!["new", "fn", "--dir", "/nonexistent-feedlin"],
        vec![
            "new",
            "ok_name",
            "--siso",
            "--mimo",
            "--dir",
            "/nonexistent-feedlin",
        ],
        vec!["completions", "nosuchshell"],
    ];
    for args in cases {
        let out = bin().args(&args).output().unwrap();
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.lines()
                .next()
                .unwrap_or_default()
                .starts_with("error: "),
            "{args:?}: {err}"
        );
        assert!(err.contains("--help"), "{args:?}: no hint in {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    assert!(!Path::new("/nonexistent-feedlin").exists());
}

#[test]
fn check_json_is_one_document_with_located_diagnostics() {
    let bad = err_fixtures()
        .into_iter()
        .find(|p| p.ends_with("unknown_symbol.toml"))
        .unwrap();
    let out = bin()
        .args(["check", "models/maglev.toml", "--json"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(v["ok"], false);
    assert_eq!(v["models"][0]["model"], "maglev");
    let d = &v["diagnostics"][0];
    assert_eq!(d["severity"], "error");
    assert_eq!(
        d["kind"], "unknown_symbol",
        "the diagnostic's kind is machine-readable"
    );
    assert!(d["path"].as_str().unwrap().ends_with("unknown_symbol.toml"));
    assert!(d["line"].as_u64().unwrap() > 0 && d["col"].as_u64().unwrap() > 0);
    let out = bin()
        .args(["check", "models/maglev.toml", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["models"][0]["relative_degrees"], serde_json::json!([3]));
}

#[test]
fn new_writes_templates_that_check_and_refuses_to_overwrite() {
    let dir = std::env::temp_dir().join(format!("feedlin-new-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for kind in ["--siso", "--mimo", "--actuators"] {
        let name = format!("t_{}", kind.trim_start_matches("--"));
        let out = bin()
            .args(["new", &name, kind, "--dir"])
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        let spec = dir.join(format!("{name}.toml"));
        let out = bin().args(["check", "--json"]).arg(&spec).output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{kind}: {}", text(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["ok"], true);
        assert!(
            v["diagnostics"].as_array().unwrap().is_empty(),
            "{kind}: {v}"
        );
        if kind == "--actuators" {
            assert!(v["models"][0]["full_relative_degrees"].is_array());
        }
    }
    let spec = dir.join("t_siso.toml");
    std::fs::write(&spec, "# mine\n").unwrap();
    let out = bin()
        .args(["new", "t_siso", "--dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("already exists"));
    assert_eq!(std::fs::read_to_string(&spec).unwrap(), "# mine\n");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn completions_name_every_subcommand() {
    let out = bin().args(["completions", "bash"]).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let s = text(&out.stdout);
    for sub in ["check", "emit", "report", "new"] {
        assert!(s.contains(sub), "{sub}");
    }
}

#[test]
fn symbolica_terms_are_one_line_of_ours_instead_of_its_banner() {
    let out = bin()
        .args(["check", "models/trirotor.toml"])
        .env_remove("SYMBOLICA_LICENSE")
        .env_remove("SYMBOLICA_HIDE_BANNER")
        .output()
        .unwrap();
    assert!(out.status.success());
    let stderr = text(&out.stderr);
    let mentions: Vec<&str> = stderr
        .lines()
        .filter(|l| l.to_lowercase().contains("symbolica"))
        .collect();
    assert_eq!(
        mentions.len(),
        1,
        "one line about symbolica, not its banner:\n{stderr}"
    );
    assert!(mentions[0].contains("non-commercial") && mentions[0].contains("SYMBOLICA_LICENSE"));
}

#[test]
fn check_warns_but_accepts_a_plant_that_is_not_minimum_phase() {
    let out = bin().args(["check", "models/pvtol.toml"]).output().unwrap();
    assert!(out.status.success(), "a warning does not fail");
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("warning: the plant is not minimum phase")
            && stderr.contains("models/pvtol.toml:"),
        "{stderr}"
    );
}

#[test]
fn a_generator_waiting_on_the_symbolica_lock_says_so_after_a_second() {
    // This process holds the lock file (it never uses symbolica); a `check` run started meanwhile must say what it waits for.
    let dir = std::env::temp_dir().join(format!("feedlin-lockwait-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("feedlin-symbolica.lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .unwrap();
    f.lock().unwrap();
    let child = bin()
        .args(["check", "models/pmsm.toml"])
        .env("FEEDLIN_LOCK_DIR", &dir)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    f.unlock().unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let line = format!(
        "waiting for another feedlin-codegen process to release {}",
        path.display()
    );
    assert_eq!(err.matches(&line).count(), 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
