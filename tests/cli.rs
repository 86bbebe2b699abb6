//! The `feedlin` command-line contracts (DESIGN.md sections 4 and 4b): help and version everywhere, exit 0/1/2, refused runs, `--json`, run records that repeat the run, figures, and the program name of a renamed binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn feedlin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(args)
        .output()
        .unwrap()
}

fn bin_no_args() -> Output {
    feedlin(&[])
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn json_line(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

const SUBCOMMANDS: [&str; 6] = [
    "models",
    "eval",
    "verify",
    "simulate",
    "sweep",
    "completions",
];

#[test]
fn every_subcommand_answers_help_with_examples_and_exit_0() {
    for flag in ["--help", "-h"] {
        let out = feedlin(&[flag]);
        assert_eq!(out.status.code(), Some(0));
        assert!(text(&out.stdout).contains("Examples:"));
        for sub in SUBCOMMANDS {
            let out = feedlin(&[sub, flag]);
            let s = text(&out.stdout);
            assert_eq!(
                out.status.code(),
                Some(0),
                "{sub} {flag}: {}",
                text(&out.stderr)
            );
            assert!(
                s.contains("Usage: feedlin ") && s.contains("Examples:"),
                "{sub} {flag}: {s}"
            );
        }
    }
    let out = feedlin(&["help", "simulate"]);
    assert_eq!(out.status.code(), Some(0));
    let out = feedlin(&["--version"]);
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(
        text(&out.stdout).trim(),
        format!("feedlin {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn usage_errors_exit_2_with_a_reason_and_a_hint_and_create_nothing() {
    let dir = tmp("usage");
    let d = dir.to_str().unwrap();
    // No arguments at all: the help on stderr, exit 2 (as cargo does).
    let out = bin_no_args();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("Usage:") && out.stdout.is_empty());
    let cases: Vec<Vec<&str>> = vec![
        vec!["bogus"],
        vec!["eval"],
        vec!["eval", "nosuch", "--at", "p.json"],
        vec!["verify", "nosuch"],
        vec!["simulate", "nosuch", "--case", "1", "--out-dir", d],
        vec!["simulate", "trirotor", "--out-dir", d],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--all",
            "--out-dir",
            d,
        ],
        vec!["simulate", "trirotor", "--case", "3"],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--dt",
            "1e-300",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--t-end",
            "1e6",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--c",
            "nan",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--c",
            "inf",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--c",
            "-1",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--filter-tau",
            "0",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--model-error",
            "nan",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "3",
            "--model-error",
            "-100",
            "--out-dir",
            d,
        ],
        vec!["simulate", "trirotor", "--case", "3", "--out-dir", ""],
        vec!["simulate", "trirotor", "--case", "2.5", "--out-dir", d],
        vec!["simulate", "trirotor", "--case", "5", "--out-dir", d],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--param",
            "nosuch=1",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--param",
            "tau_m=nan",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--wc",
            "1,2",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--wc",
            "1,1,1,1,1,nan",
            "--out-dir",
            d,
        ],
        vec![
            "simulate",
            "trirotor",
            "--case",
            "1",
            "--format",
            "gif",
            "--out-dir",
            d,
        ],
        vec!["simulate", "two_link_arm", "--case", "3", "--out-dir", d],
        vec!["sweep", "two_link_arm", "--out-dir", d],
        vec!["completions", "nosuchshell"],
    ];
    for args in cases {
        let out = feedlin(&args);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let first = err.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("error: ") && first.len() > 10,
            "{args:?}: {err}"
        );
        assert!(err.contains("--help"), "{args:?}: no hint in {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
        assert!(!dir.exists(), "{args:?} created {d}");
    }
}

#[test]
fn models_lists_one_name_per_line_and_as_json() {
    let out = feedlin(&["models"]);
    assert!(out.status.success());
    let names: Vec<String> = text(&out.stdout).lines().map(String::from).collect();
    assert!(names.contains(&"trirotor".to_string()));
    let out = feedlin(&["models", "--json"]);
    let v = json_line(text(&out.stdout).trim());
    let json_names: Vec<&str> = v["models"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(json_names, names);
}

#[test]
fn verify_json_is_one_document_and_passes() {
    let out = feedlin(&["verify", "flexible_joint", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v = json_line(text(&out.stdout).trim());
    assert_eq!(v["ok"], true);
    let rows = v["rows"].as_array().unwrap();
    assert!(
        !rows.is_empty()
            && rows
                .iter()
                .all(|r| r["passed"] == true && r["model"] == "flexible_joint")
    );
}

#[test]
fn eval_of_an_unreadable_point_is_a_failure_not_a_usage_error() {
    let out = feedlin(&["eval", "trirotor", "--at", "/nonexistent/point.json"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains("cannot read"));
}

/// Reads the run record of a simulate folder.
fn record(dir: &Path, name: &str) -> serde_json::Value {
    json_line(&std::fs::read_to_string(dir.join(name)).unwrap())
}

#[test]
fn simulate_writes_csv_figure_and_a_record_that_repeats_the_run() {
    let dir = tmp("record");
    let d = dir.to_str().unwrap();
    let out = feedlin(&[
        "simulate",
        "trirotor",
        "--case",
        "3",
        "--t-end",
        "2",
        "--param",
        "tau_s=0.08",
        "--model-error",
        "2",
        "--out",
        d,
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let last = json_line(text(&out.stdout).lines().last().unwrap());
    assert_eq!(last["case"], 3);
    for f in ["case3.csv", "case3.svg", "case3.json", "summary.json"] {
        assert!(dir.join(f).exists(), "missing {f}");
    }
    let rec = record(&dir, "summary.json");
    assert_eq!(rec["case"], 3);
    assert_eq!(rec["diverged"], last["diverged"]);
    assert_eq!(rec["model"], "trirotor");
    assert_eq!(rec["config"]["parameters"]["plant"]["tau_s"], 0.08);
    assert_eq!(rec["config"]["parameters"]["overrides"]["tau_s"], 0.08);
    assert_eq!(rec["config"]["parameters"]["model_error_pct"], 2.0);
    assert_eq!(rec["config"]["integrator"]["method"], "rk4");
    assert_eq!(
        rec["provenance"]["feedlin_version"],
        env!("CARGO_PKG_VERSION")
    );
    assert!(rec["provenance"]["model_fingerprint"]
        .as_str()
        .unwrap()
        .starts_with("fnv1a64:"));
    assert_eq!(rec["provenance"]["spec_path"], "models/trirotor.toml");
    // The recorded command, run again into another folder, gives the same trajectory byte for byte.
    let again = tmp("record-again");
    let mut args: Vec<String> = rec["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    args.extend(["--out-dir".into(), again.display().to_string()]);
    let out = Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(&args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(dir.join("case3.csv")).unwrap(),
        std::fs::read(again.join("case3.csv")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&again);
}

#[test]
fn simulate_json_prints_one_document_and_a_diverged_run_exits_0() {
    let dir = tmp("json");
    let out = feedlin(&[
        "simulate",
        "trirotor",
        "--case",
        "2",
        "--t-end",
        "3",
        "--json",
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    assert_eq!(s.lines().count(), 1, "{s}");
    let v = json_line(s.trim());
    assert_eq!(v["diverged"], true);
    assert!(v["t_diverged"].is_number());
    assert_eq!(v["config"]["case"], 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn simulate_all_draws_png_figures_and_skips_cases_the_model_cannot_run() {
    let dir = tmp("png");
    let out = feedlin(&[
        "simulate",
        "flexible_joint",
        "--all",
        "--t-end",
        "1",
        "--format",
        "png",
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    let last = json_line(s.lines().last().unwrap());
    assert_eq!(last["case"], "all");
    assert_eq!(
        last["cases"].as_array().unwrap().len(),
        1,
        "flexible_joint has no actuators: case 1 only"
    );
    for f in ["case1.png", "comparison.png"] {
        let b = std::fs::read(dir.join(f)).unwrap();
        assert_eq!(&b[..4], b"\x89PNG", "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_writes_grids_and_a_record() {
    let dir = tmp("sweep");
    let out = feedlin(&[
        "sweep",
        "trirotor",
        "--t-end",
        "0.3",
        "--json",
        "--out-dir",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v = json_line(text(&out.stdout).trim());
    let grids = v["grids"].as_array().unwrap();
    assert_eq!(grids.len(), 3);
    for g in grids {
        let (nx, ny) = (
            g["xs"].as_array().unwrap().len(),
            g["ys"].as_array().unwrap().len(),
        );
        assert_eq!(g["cells"].as_array().unwrap().len(), nx * ny);
        let name = g["name"].as_str().unwrap();
        assert!(
            dir.join(format!("{name}.csv")).exists() && dir.join(format!("{name}.svg")).exists()
        );
    }
    assert_eq!(record(&dir, "summary.json")["grids"], v["grids"]);
    // Not a terminal: no progress bar or carriage returns on stderr.
    assert!(!text(&out.stderr).contains('\r'));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn completions_are_generated_for_the_programs_name() {
    let out = feedlin(&["completions", "bash"]);
    assert_eq!(out.status.code(), Some(0));
    let s = text(&out.stdout);
    assert!(s.contains("feedlin") && s.contains("simulate") && s.contains("trirotor"));
}

#[test]
fn a_renamed_binary_shows_its_own_name() {
    let dir = tmp("renamed");
    std::fs::create_dir_all(&dir).unwrap();
    let exe = dir.join(format!("mytool{}", std::env::consts::EXE_SUFFIX));
    std::fs::copy(env!("CARGO_BIN_EXE_feedlin"), &exe).unwrap();
    let out = Command::new(&exe)
        .args(["simulate", "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(text(&out.stdout).contains("Usage: mytool simulate"));
    let out = Command::new(&exe).arg("--version").output().unwrap();
    assert!(text(&out.stdout).starts_with("mytool "));
    let _ = std::fs::remove_dir_all(&dir);
}
