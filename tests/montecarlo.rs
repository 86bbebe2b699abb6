//! `feedlin montecarlo` and `montecarlo-merge` (issue 21): sharded and merged campaigns equal the unsharded one byte for byte, results
//! do not depend on the thread count, a worst run replays alone with `simulate --replay` (bit for bit: drawn values are parsed exactly),
//! the summary's statistics follow from the rows, and every bundled model runs a campaign.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn feedlin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(args)
        .output()
        .expect("feedlin runs")
}

fn ok(args: &[&str]) -> String {
    let o = feedlin(args);
    assert!(
        o.status.success(),
        "feedlin {} exited {:?}:\n{}",
        args.join(" "),
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-mc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Every file of a folder by name.
fn files(d: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(d)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn summary(d: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
}

/// A short tri-rotor Case 3 campaign (the spec's dispersions): 3 s, so some runs have not settled and the worst list is mixed.
const CAMPAIGN: &[&str] = &[
    "montecarlo",
    "trirotor",
    "--case",
    "3",
    "--runs",
    "14",
    "--seed",
    "11",
    "--t-end",
    "3",
    "--tol",
    "0.3",
    "--worst",
    "4",
];

fn with(base: &[&str], extra: &[&str], out: &Path) -> Vec<String> {
    let mut v: Vec<String> = base.iter().map(|s| s.to_string()).collect();
    v.extend(extra.iter().map(|s| s.to_string()));
    v.push("--out-dir".into());
    v.push(out.display().to_string());
    v
}

fn run(args: &[String]) -> String {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&a)
}

#[test]
fn sharded_and_merged_campaign_equals_the_unsharded_one_byte_for_byte_whatever_the_threads() {
    let whole = dir("whole");
    run(&with(CAMPAIGN, &["--threads", "2"], &whole));
    let one_thread = dir("one-thread");
    run(&with(CAMPAIGN, &["--threads", "1"], &one_thread));
    assert_eq!(
        files(&whole),
        files(&one_thread),
        "thread count changed a file"
    );

    let shards: Vec<PathBuf> = (0..3).map(|i| dir(&format!("shard{i}"))).collect();
    for (i, s) in shards.iter().enumerate() {
        let spec = format!("{i}/3");
        run(&with(CAMPAIGN, &["--shard", &spec, "--threads", "1"], s));
        let sm = summary(s);
        assert_eq!(sm["shard"], serde_json::json!([i, 3]));
        assert_eq!(sm["runs_here"], (14 - i as u64).div_ceil(3));
    }
    let merged = dir("merged");
    let mut m: Vec<String> = vec!["montecarlo-merge".into()];
    // Shards in another order than their index: the merge sorts by run.
    for s in [&shards[2], &shards[0], &shards[1]] {
        m.push(s.display().to_string());
    }
    m.push("--out-dir".into());
    m.push(merged.display().to_string());
    run(&m);
    let (a, b) = (files(&whole), files(&merged));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(
            bytes == &b[name],
            "{name} differs between the unsharded and the merged campaign"
        );
    }
    // Each shard's rows are the unsharded campaign's rows of its runs.
    let whole_csv = std::fs::read_to_string(whole.join("runs.csv")).unwrap();
    let whole_rows: Vec<&str> = whole_csv.lines().skip(1).collect();
    for (i, s) in shards.iter().enumerate() {
        let text = std::fs::read_to_string(s.join("runs.csv")).unwrap();
        for (k, row) in text.lines().skip(1).enumerate() {
            assert_eq!(row, whole_rows[i + 3 * k], "shard {i} row {k}");
        }
    }

    // A missing shard is an error, not a smaller campaign.
    let partial = dir("partial");
    let o = feedlin(&[
        "montecarlo-merge",
        &shards[0].display().to_string(),
        &shards[1].display().to_string(),
        "--out-dir",
        &partial.display().to_string(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The same shard twice is an error too.
    let o = feedlin(&[
        "montecarlo-merge",
        &shards[0].display().to_string(),
        &shards[0].display().to_string(),
        &shards[1].display().to_string(),
        &shards[2].display().to_string(),
        "--out-dir",
        &partial.display().to_string(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    for d in shards.iter().chain([&whole, &one_thread, &merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn two_runs_per_thread_on_the_lane_kernels_write_the_same_files_as_one_at_a_time() {
    // Wide dispersions, so that some pairs run on lanes and some fall back (a run that diverges or stops as singular ends its pair's
    // lane run), and an odd count, so that the last run has no partner; the shard too.
    let mut base: Vec<&str> = [CAMPAIGN, &["--disperse-params", "40"]].concat();
    let runs = base.iter().position(|a| *a == "--runs").unwrap() + 1;
    base[runs] = "17";
    for extra in [&[][..], &["--shard", "1/2"]] {
        let (one, two) = (dir("lanes1"), dir("lanes2"));
        run(&with(
            &base,
            &[extra, &["--lanes", "1", "--threads", "2"]].concat(),
            &one,
        ));
        run(&with(
            &base,
            &[extra, &["--lanes", "2", "--threads", "2"]].concat(),
            &two,
        ));
        let (a, b) = (files(&one), files(&two));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (name, bytes) in &a {
            assert!(
                bytes == &b[name],
                "{name} differs between --lanes 1 and --lanes 2 ({extra:?})"
            );
        }
        let f = &summary(&one)["failures"];
        if extra.is_empty() {
            assert!(
                f["diverged"].as_u64().unwrap() + f["singular"].as_u64().unwrap() > 0,
                "the campaign has runs that end early: {f}"
            );
        }
        let _ = (std::fs::remove_dir_all(&one), std::fs::remove_dir_all(&two));
    }
    // A model without lane kernels runs the same way with either setting.
    let (p1, p2) = (dir("pvtol-lanes1"), dir("pvtol-lanes2"));
    for (lanes, d) in [("1", &p1), ("2", &p2)] {
        ok(&[
            "montecarlo",
            "pvtol",
            "--case",
            "1",
            "--runs",
            "3",
            "--lanes",
            lanes,
            "--out-dir",
            &d.display().to_string(),
        ]);
    }
    assert!(
        files(&p1) == files(&p2),
        "pvtol's campaign files depend on --lanes"
    );
    let o = feedlin(&[
        "montecarlo",
        "trirotor",
        "--case",
        "3",
        "--runs",
        "2",
        "--lanes",
        "3",
        "--out-dir",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2), "--lanes 3 is a usage error");
    let _ = (std::fs::remove_dir_all(&p1), std::fs::remove_dir_all(&p2));
}

#[test]
fn summary_statistics_follow_from_the_rows_and_the_wilson_interval_holds_the_estimate() {
    let d = dir("stats");
    run(&with(CAMPAIGN, &[], &d));
    let s = summary(&d);
    let csv = std::fs::read_to_string(d.join("runs.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 14);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i.to_string(), "rows in run order");
    }
    let successes = rows.iter().filter(|r| r[col("success")] == "true").count();
    assert_eq!(s["success_count"], successes);
    let p = s["success_probability"].as_f64().unwrap();
    assert_eq!(p, successes as f64 / 14.0);
    let w = s["success_wilson95"].as_array().unwrap();
    let (lo, hi) = (w[0].as_f64().unwrap(), w[1].as_f64().unwrap());
    assert!(
        0.0 <= lo && lo <= p && p <= hi && hi <= 1.0,
        "[{lo}, {hi}] around {p}"
    );
    // A run succeeds exactly when it is not diverged, not singular, internally stable and its final error is below tol.
    for r in &rows {
        let fe: Option<f64> = r[col("final_error")].parse().ok();
        let expect = r[col("diverged")] == "false"
            && r[col("singular")] == "false"
            && r[col("internal_stable")] == "true"
            && fe.is_some_and(|e| e < 0.3);
        assert_eq!(r[col("success")] == "true", expect, "{r:?}");
    }
    // The spec's dispersions are the draw columns, and the tri-rotor's factors vary from run to run.
    let names: Vec<&str> = s["dispersions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["name"].as_str().unwrap())
        .collect();
    assert_eq!(&header[11..], &names[..]);
    assert!(
        names.contains(&"tau_m") && names.contains(&"kf"),
        "{names:?}"
    );
    let taum: Vec<&str> = rows.iter().map(|r| r[col("tau_m")]).collect();
    assert!(taum.windows(2).any(|w| w[0] != w[1]));
    assert!(s["success_criterion"].as_str().unwrap().contains("tol"));
    assert_eq!(s["provenance"]["spec_hash"].as_str().unwrap().len(), 8 + 16);
    assert_eq!(s["worst"].as_array().unwrap().len(), 4);
    for f in ["histogram.svg", "scatter.svg", "runs.csv"] {
        assert!(d.join(f).exists(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn worst_run_replays_alone_with_the_same_result() {
    let d = dir("replay");
    run(&with(CAMPAIGN, &[], &d));
    let s = summary(&d);
    let worst = &s["worst"][0];
    let cmd: Vec<String> = worst["replay_command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let file = worst["replay_file"].as_str().unwrap();
    assert!(d.join(file).exists());
    let out = dir("replayed");
    let mut args: Vec<String> = cmd
        .iter()
        .map(|a| {
            if a == file {
                d.join(file).display().to_string()
            } else {
                a.clone()
            }
        })
        .collect();
    args.push("--out-dir".into());
    args.push(out.display().to_string());
    let stdout = run(&args);
    let line: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    for k in [
        "diverged",
        "singular",
        "internal_stable",
        "settling_time_s",
        "t_diverged",
        "final_error",
    ] {
        assert_eq!(
            line[k], worst[k],
            "{k}: replay {} vs campaign {}",
            line[k], worst[k]
        );
    }
    // The replayed run's record names the parameters the campaign drew.
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for (name, d) in worst["drawn"].as_object().unwrap() {
        if let Some(p) = rec["config"]["parameters"]["plant"].get(name) {
            assert_eq!(p, &d["value"], "{name}");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn every_bundled_model_runs_a_campaign_and_says_what_it_disperses() {
    let models = ok(&["models"]);
    for m in models.lines().map(str::trim).filter(|m| !m.is_empty()) {
        let d = dir(&format!("model-{m}"));
        let stdout = ok(&[
            "montecarlo",
            m,
            "--case",
            "1",
            "--runs",
            "3",
            "--t-end",
            "1",
            "--disperse-params",
            "5",
            "--out-dir",
            &d.display().to_string(),
        ]);
        let digest: serde_json::Value =
            serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        assert_eq!(digest["runs_here"], 3, "{m}");
        let s = summary(&d);
        assert!(!s["dispersion_note"].as_str().unwrap().is_empty(), "{m}");
        assert!(
            !s["dispersions"].as_array().unwrap().is_empty(),
            "{m}: --disperse-params disperses every parameter"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn usage_errors_exit_2() {
    let d = dir("usage").display().to_string();
    for args in [
        vec![
            "montecarlo",
            "trirotor",
            "--case",
            "3",
            "--shard",
            "3/3",
            "--out-dir",
            &d,
        ],
        vec![
            "montecarlo",
            "trirotor",
            "--case",
            "3",
            "--shard",
            "x",
            "--out-dir",
            &d,
        ],
        vec!["montecarlo", "pvtol", "--case", "3", "--out-dir", &d],
        vec![
            "montecarlo",
            "trirotor",
            "--case",
            "3",
            "--runs",
            "0",
            "--out-dir",
            &d,
        ],
    ] {
        assert_eq!(feedlin(&args).status.code(), Some(2), "{args:?}");
    }
}

#[test]
fn replay_reproduces_a_run_whose_drawn_values_need_exact_float_parsing() {
    // Run 3348 of this 30 s campaign draws Ix = 0.014414000350613597, which serde_json's default (fast) float parser reads one ulp
    // low; the replay then differed from the campaign's row in the 15th digit. The run alone, as shard 3348 of 10000.
    let d = dir("exact");
    let mut args = with(
        &[
            "montecarlo",
            "trirotor",
            "--case",
            "3",
            "--runs",
            "10000",
            "--seed",
            "1",
            "--integral",
            "--t-end",
            "30",
            "--threads",
            "1",
            "--shard",
            "3348/10000",
            "--worst",
            "1",
        ],
        &[],
        &d,
    );
    run(&args);
    let worst = &summary(&d)["worst"][0];
    assert_eq!(worst["run"], 3348);
    let file = d.join(worst["replay_file"].as_str().unwrap());
    // Every number of the run file reads back as the value its text denotes.
    let text = std::fs::read_to_string(&file).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let ix = v["plant_parameters"]["Ix"].as_f64().unwrap();
    let printed = serde_json::to_string(&v["plant_parameters"]["Ix"]).unwrap();
    assert_eq!(ix.to_bits(), printed.parse::<f64>().unwrap().to_bits());
    let out = dir("exact-replay");
    args = worst["replay_command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .map(|a| {
            if a.starts_with("run-") {
                file.display().to_string()
            } else {
                a
            }
        })
        .collect();
    args.push("--out-dir".into());
    args.push(out.display().to_string());
    let stdout = run(&args);
    let line: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    for k in ["diverged", "t_diverged", "final_error", "inner_error_max"] {
        assert_eq!(
            line[k], worst[k],
            "{k}: replay {} vs campaign {}",
            line[k], worst[k]
        );
    }
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&out);
}
