//! Hostile command lines and files on the newest surfaces (issue 31): numeric flags out of range, `montecarlo-merge` of doctored
//! `runs.csv` files, output folders in the way or reused, `--replay` files with bad fields. Nothing may be silently wrong: a usage error
//! exits 2 naming the flag or the file and key, a failure exits 1 naming the file (and line), and neither leaves files behind.
//! `FEEDLIN_BIN` runs these against another build (an older binary fails them).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> PathBuf {
    std::env::var_os("FEEDLIN_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_feedlin")))
}

fn feedlin(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("feedlin runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn names(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// No number in a message runs to 20 digits or more (a 301-digit 1e300).
fn no_long_numbers(s: &str) -> bool {
    let mut run = 0;
    for c in s.chars() {
        run = if c.is_ascii_digit() { run + 1 } else { 0 };
        if run >= 20 {
            return false;
        }
    }
    true
}

#[test]
fn numeric_flags_out_of_range_are_usage_errors_naming_the_flag_and_create_nothing() {
    let d = tmp("flags");
    let ds = d.to_str().unwrap();
    let sim = |extra: &[&'static str]| {
        let mut v = vec!["simulate", "cart_pole", "--case", "1"];
        v.extend_from_slice(extra);
        v
    };
    let mc = |extra: &[&'static str]| {
        let mut v = vec!["montecarlo", "cart_pole", "--case", "1"];
        v.extend_from_slice(extra);
        v
    };
    let cases: Vec<(Vec<&str>, &str)> = vec![
        // Used to hang: the sampled loop ran 1e301 control updates.
        (sim(&["--sample-rate", "1e300"]), "--sample-rate"),
        (sim(&["--sample-rate", "1e-300"]), "--sample-rate"),
        // Used to fail (exit 1) with a 301-digit crossover.
        (sim(&["--wc", "1e300"]), "--wc"),
        // 1e300 typed out: the message must not echo 301 digits.
        (
            sim(&[
                "--wc",
                Box::leak(format!("1{}", "0".repeat(300)).into_boxed_str()),
            ]),
            "--wc",
        ),
        // Used to diverge at t = 0 and report a final error of 0.
        (sim(&["--initial", "theta=1e308"]), "--initial"),
        (sim(&["--target", "angle=1e9"]), "--target"),
        (sim(&["--dt", "1e300"]), "--dt"),
        (sim(&["--c", "1e300"]), "--c"),
        (sim(&["--model-error", "1e300"]), "--model-error"),
        (sim(&["--param", "m=1e300"]), "--param"),
        (sim(&["--filter-tau", "1e-300"]), "--filter-tau"),
        (sim(&["--t-end", "inf"]), "--t-end"),
        (mc(&["--runs", "100000000"]), "--runs"),
        (mc(&["--threads", "0"]), "--threads"),
        (mc(&["--disperse-params", "50"]), "--disperse-params"),
        (mc(&["--disperse-params", "nan"]), "--disperse-params"),
    ];
    for (mut args, flag) in cases {
        args.extend_from_slice(&["--out-dir", ds]);
        let started = std::time::Instant::now();
        let mut child = Command::new(bin())
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        while child.try_wait().unwrap().is_none() {
            if started.elapsed().as_secs() > 20 {
                let _ = child.kill();
                panic!("{args:?} still running after 20 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let o = child.wait_with_output().unwrap();
        let e = err(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            e.contains(flag),
            "{args:?}: the message names no {flag}: {e}"
        );
        assert!(no_long_numbers(&e), "{args:?}: {e}");
        assert!(!d.exists(), "{args:?} created {ds}");
    }
}

#[test]
fn a_run_stopped_before_its_first_sample_reports_no_final_error() {
    // r = 5000 is within the state limit but 5000 from the reference: the run stops at t = 0, with no sample to measure.
    let d = tmp("t0");
    let o = feedlin(&[
        "simulate",
        "ball_beam",
        "--case",
        "1",
        "--initial",
        "r=5000",
        "--out-dir",
        d.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let s: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(s["diverged"], true);
    assert_eq!(s["t_diverged"], 0.0);
    assert!(
        s["final_error"].is_null(),
        "final_error {}",
        s["final_error"]
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Two shards of a small campaign, for the merge tests.
fn shards(root: &Path) -> [PathBuf; 2] {
    let s = [root.join("s0"), root.join("s1")];
    for (i, d) in s.iter().enumerate() {
        let shard = format!("{i}/2");
        let o = feedlin(&[
            "montecarlo",
            "cart_pole",
            "--case",
            "1",
            "--runs",
            "8",
            "--seed",
            "3",
            "--t-end",
            "0.5",
            "--disperse-params",
            "10",
            "--shard",
            &shard,
            "--out-dir",
            d.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    }
    s
}

#[test]
fn merge_refuses_doctored_rows_naming_the_file_and_line_and_writes_nothing() {
    let root = tmp("merge");
    let [s0, s1] = shards(&root);
    let csv = s0.join("runs.csv");
    let original = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = original.lines().collect();
    let cell = |row: usize, col: usize, v: &str| -> String {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        let mut c: Vec<&str> = lines[row].split(',').collect();
        c[col] = v;
        l[row] = c.join(",");
        l.join("\n") + "\n"
    };
    let extra = {
        let mut l = lines.clone();
        l.insert(2, lines[1]);
        l.join("\n") + "\n"
    };
    let moved = cell(1, 0, "9");
    let flagged = {
        let mut c: Vec<&str> = lines[1].split(',').collect();
        c[1] = "true";
        c[2] = "diverged";
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[1] = c.join(",");
        l.join("\n") + "\n"
    };
    // (doctored file, what the message must say): every one used to merge (exit 0), count twice, or fail naming no file.
    let cases = [
        (cell(1, 8, "NaN"), "final_error"),
        (cell(1, 8, "inf"), "final_error"),
        (cell(1, 8, "-1"), "negative"),
        (cell(1, 11, "x"), "not a number"),
        (flagged, "success is true but the reason is `diverged`"),
        (extra, "duplicate"),
        (moved, "out of range"),
        (cell(1, 0, "1"), "not a run of shard 0/2"),
    ];
    let out = root.join("out");
    for (text, want) in cases {
        std::fs::write(&csv, &text).unwrap();
        let o = feedlin(&[
            "montecarlo-merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
        ]);
        let e = err(&o);
        assert_eq!(o.status.code(), Some(1), "{want}: {e}");
        assert!(
            e.contains(&format!("{}:2:", csv.display()))
                || e.contains(&format!("{}:3:", csv.display())),
            "{want}: no file:line in {e}"
        );
        assert!(e.contains(want), "{want}: {e}");
        assert!(!out.exists(), "{want}: the merge wrote {}", out.display());
    }
    std::fs::write(&csv, &original).unwrap();
    let o = feedlin(&[
        "montecarlo-merge",
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "the untouched shards merge: {}",
        err(&o)
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_folder_in_the_way_fails_before_anything_is_written() {
    let d = tmp("inway");
    std::fs::create_dir_all(d.join("summary.json")).unwrap();
    for args in [
        vec![
            "montecarlo",
            "cart_pole",
            "--case",
            "1",
            "--runs",
            "4",
            "--t-end",
            "0.5",
        ],
        vec!["simulate", "cart_pole", "--case", "1", "--t-end", "0.5"],
    ] {
        let mut a = args.clone();
        a.extend_from_slice(&["--out-dir", d.to_str().unwrap()]);
        let o = feedlin(&a);
        let e = err(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(
            e.contains(&d.join("summary.json").display().to_string()),
            "{args:?}: {e}"
        );
        assert_eq!(names(&d), ["summary.json"], "{args:?} left files behind");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_reused_out_dir_holds_only_the_new_runs_files_and_keeps_the_users() {
    let d = tmp("reuse");
    let ds = d.to_str().unwrap();
    let mc = |runs: &str, worst: &str| {
        let o = feedlin(&[
            "montecarlo",
            "cart_pole",
            "--case",
            "1",
            "--runs",
            runs,
            "--worst",
            worst,
            "--t-end",
            "0.5",
            "--disperse-params",
            "10",
            "--out-dir",
            ds,
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    };
    mc("12", "6");
    std::fs::write(d.join("notes.txt"), "mine").unwrap();
    mc("3", "2");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
    let mut want: Vec<String> = s["files"]["worst_runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    want.extend(
        [
            "histogram.svg",
            "notes.txt",
            "runs.csv",
            "scatter.svg",
            "summary.json",
        ]
        .map(String::from),
    );
    want.sort();
    assert_eq!(
        names(&d),
        want,
        "the first campaign's run files stayed beside the second's summary"
    );
    // simulate --all, then one case: the other cases' files and the comparison go.
    let s = tmp("reuse-sim");
    let ss = s.to_str().unwrap();
    for case in [["--all"].as_slice(), ["--case", "1"].as_slice()] {
        let mut a = vec![
            "simulate",
            "pendulum_motor",
            "--t-end",
            "0.5",
            "--out-dir",
            ss,
        ];
        a.extend_from_slice(case);
        let o = feedlin(&a);
        assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    }
    assert_eq!(
        names(&s),
        ["case1.csv", "case1.json", "case1.svg", "summary.json"]
    );
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&s);
}

#[test]
fn replay_files_with_bad_fields_are_usage_errors_naming_file_and_key_and_create_nothing() {
    let root = tmp("replay");
    let mcd = root.join("mc");
    let o = feedlin(&[
        "montecarlo",
        "cart_pole",
        "--case",
        "1",
        "--runs",
        "2",
        "--worst",
        "1",
        "--t-end",
        "0.5",
        "--out-dir",
        mcd.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    let file = names(&mcd)
        .into_iter()
        .find(|n| n.starts_with("run-"))
        .unwrap();
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mcd.join(&file)).unwrap()).unwrap();
    let bad = root.join("bad.json");
    let out = root.join("out");
    let cases: [(&str, serde_json::Value, &str); 6] = [
        (
            "initial",
            serde_json::json!({"theta": "abc"}),
            "initial.theta",
        ),
        ("initial", serde_json::Value::Null, "initial"),
        ("initial", serde_json::json!([1, 2]), "initial"),
        (
            "initial",
            serde_json::json!({"nosuch": 1}),
            "initial.nosuch",
        ),
        (
            "plant_parameters",
            serde_json::json!({"m": 1}),
            "plant_parameters",
        ),
        (
            "controller_parameters",
            serde_json::json!("x"),
            "controller_parameters",
        ),
    ];
    for (key, value, names_key) in cases {
        let mut v = good.clone();
        v[key] = value.clone();
        std::fs::write(&bad, v.to_string()).unwrap();
        let o = feedlin(&[
            "simulate",
            "cart_pole",
            "--case",
            "1",
            "--replay",
            bad.to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
        ]);
        let e = err(&o);
        assert_eq!(o.status.code(), Some(2), "{key} = {value}: {e}");
        assert!(
            e.contains(&bad.display().to_string()) && e.contains(names_key),
            "{key} = {value}: {e}"
        );
        assert!(
            !out.exists(),
            "{key} = {value}: a refused replay created {}",
            out.display()
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_campaign_rate_line_never_prints_nan_or_inf() {
    let d = tmp("rate");
    let o = feedlin(&[
        "montecarlo",
        "cart_pole",
        "--case",
        "1",
        "--runs",
        "1",
        "--t-end",
        "0.01",
        "--out-dir",
        d.to_str().unwrap(),
    ]);
    let e = err(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    let line = e
        .lines()
        .find(|l| l.contains("runs in"))
        .expect("the rate line");
    assert!(!line.contains("NaN") && !line.contains("inf"), "{line}");
    let _ = std::fs::remove_dir_all(&d);
}
