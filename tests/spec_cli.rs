//! `feedlin eval|verify|simulate|sweep|montecarlo|report --spec PATH.toml` (DESIGN.md 4d): a spec generated in-process gives the
//! outputs of the compiled model (the tri-rotor's Cases 1, 3, 4 summaries to 1e-9; diverging Case 2 see below), a refused spec the located message of
//! `feedlin-codegen check` with exit 2 and nothing written, and run records name the spec file, its hash and `--spec` in their command.
//! Run with `--test-threads=1` (the generator's symbolica runs unlicensed: one process at a time; the lock makes the others wait).

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

fn feedlin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-spec-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn last_json(s: &str) -> Value {
    serde_json::from_str(s.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

/// Numbers equal to `tol` relative (of the larger magnitude, floored at 1e-12), everything else equal; keys in `skip` ignored.
fn close(a: &Value, b: &Value, tol: f64, skip: &[&str], at: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= tol * x.abs().max(y.abs()).max(1e-12),
                "{at}: {x} vs {y}"
            );
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                if !skip.contains(&k.as_str()) {
                    close(v, &y[k], tol, skip, &format!("{at}.{k}"));
                }
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (v, w)) in x.iter().zip(y).enumerate() {
                close(v, w, tol, skip, &format!("{at}[{i}]"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

#[test]
fn a_loaded_trirotor_simulates_cases_1_to_4_as_the_compiled_one_to_1e_9() {
    for case in ["1", "2", "3", "4"] {
        let (dc, dl) = (tmp(&format!("c{case}")), tmp(&format!("l{case}")));
        let c = last_json(&ok(&feedlin(&[
            "simulate",
            "trirotor",
            "--case",
            case,
            "--out-dir",
            dc.to_str().unwrap(),
        ])));
        let l = last_json(&ok(&feedlin(&[
            "simulate",
            "--spec",
            "models/trirotor.toml",
            "--case",
            case,
            "--out-dir",
            dl.to_str().unwrap(),
        ])));
        // A diverged run (the paper's Case 2: the classical law blows up under actuator lag) magnifies the last-bit differences of the
        // interpreter's sine (libm's, not the compiled kernels') in the maxima it reaches after the blow-up: there the verdict and the
        // time of divergence agree exactly and the rest to 1e-5 (measured: 5.4e-7); every run that stays bounded agrees to 1e-9 (7e-12).
        let tol = if c["diverged"] == true {
            assert_eq!(
                (&l["diverged"], &l["t_diverged"]),
                (&c["diverged"], &c["t_diverged"]),
                "case {case}"
            );
            1e-5
        } else {
            1e-9
        };
        close(
            &l,
            &c,
            tol,
            &["out_dir", "csv", "plot", "figure", "files"],
            &format!("case {case}"),
        );
        let rec: Value =
            serde_json::from_str(&std::fs::read_to_string(dl.join("summary.json")).unwrap())
                .unwrap();
        let text = rec.to_string();
        assert!(
            text.contains("\"--spec\",\"models/trirotor.toml\""),
            "the record's command names the spec: {text}"
        );
        let crec: Value =
            serde_json::from_str(&std::fs::read_to_string(dc.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(rec["provenance"]["spec_path"], "models/trirotor.toml");
        assert_eq!(
            rec["provenance"]["spec_hash"],
            crec["provenance"]["spec_hash"]
        );
    }
}

#[test]
fn eval_and_report_of_a_spec_are_those_of_the_compiled_model() {
    let d = tmp("eval");
    std::fs::create_dir_all(&d).unwrap();
    let at = d.join("point.json");
    std::fs::write(&at, r#"{"states": [0.1, -0.2, 0.3, 0.05, 0.1, -0.1, 0.2, 0.1, 0.3, -0.2, 0.1, 0.05], "actuator_states": [600, 610, 590, 0.02, 0.03, 0.01], "v": [0.1, 0.2, 0.3, 0.1, 0.2, 0.3], "v_full": [0.1, 0.2, 0.3, 0.1, 0.2, 0.3]}"#).unwrap();
    let at = at.to_str().unwrap();
    let c = last_json(&ok(&feedlin(&["eval", "trirotor", "--at", at])));
    let l = last_json(&ok(&feedlin(&[
        "eval",
        "--spec",
        "models/trirotor.toml",
        "--at",
        at,
    ])));
    close(&l, &c, 1e-12, &[], "eval");
    let c = ok(&feedlin(&["report", "trirotor", "--json"]));
    let l = ok(&feedlin(&[
        "report",
        "--spec",
        "models/trirotor.toml",
        "--json",
    ]));
    assert_eq!(l, c, "report --json");
    assert_eq!(
        ok(&feedlin(&["report", "--spec", "models/trirotor.toml"])),
        ok(&feedlin(&["report", "trirotor"]))
    );
    let v = ok(&feedlin(&[
        "verify",
        "--spec",
        "models/pendulum_motor.toml",
        "--json",
    ]));
    assert!(v.contains("pendulum_motor"), "{v}");
}

#[test]
fn a_refused_spec_exits_2_with_the_located_message_and_writes_nothing() {
    let d = tmp("bad");
    std::fs::create_dir_all(&d).unwrap();
    let spec = d.join("bad.toml");
    std::fs::write(&spec, "[parameters]\nm = 1.0\n[states]\nx = \"position [m]\"\n[inputs]\nu = \"force [N]\"\n[dynamics]\nx = \"u*q\"\n[outputs]\ny = \"x\"\n").unwrap();
    let out_dir = d.join("out");
    let spec = spec.to_str().unwrap();
    for args in [
        vec![
            "simulate",
            "--spec",
            spec,
            "--case",
            "1",
            "--out-dir",
            out_dir.to_str().unwrap(),
        ],
        vec!["eval", "--spec", spec, "--at", "nowhere.json"],
        vec!["report", "--spec", spec],
    ] {
        let out = feedlin(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&format!("{spec}:8:")), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    assert!(!out_dir.exists(), "nothing written");
    let check = Command::new(
        PathBuf::from(env!("CARGO_BIN_EXE_feedlin")).with_file_name("feedlin-codegen"),
    )
    .args(["check", spec])
    .output()
    .unwrap();
    let ours = feedlin(&["report", "--spec", spec]);
    let (a, b) = (
        String::from_utf8_lossy(&check.stderr),
        String::from_utf8_lossy(&ours.stderr),
    );
    let located = |s: &str| {
        s.lines()
            .filter(|l| !l.starts_with("note: feedlin's generator"))
            .map(String::from)
            .collect::<Vec<_>>()
    };
    assert_eq!(
        located(&b),
        located(&a),
        "the same message as feedlin-codegen check"
    );
    let out = feedlin(&["eval", "trirotor", "--spec", spec, "--at", "x.json"]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "MODEL and --spec together are a usage error"
    );
}
