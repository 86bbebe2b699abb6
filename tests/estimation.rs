//! The loop closed on an extended Kalman filter's estimate (issue 35): the generated estimator functions pass verify, the loop on the
//! estimate converges where the state-feedback loop does with only some states measured, a campaign's NEES lies in its chi-square
//! band, and the noise seed reproduces a run. A campaign on the estimate reports each state's RMS error, pooled over its runs so a
//! merge of its shards gives the same; `simulate --replay` of one of its runs reproduces that run's filter; and a plant none of
//! the bundled models is (tests/specs/polar_arm.toml, encoders only), loaded with `--spec`, does all of this too.

use feedlin::sim::estimated::configure;
use feedlin::sim::{montecarlo, simulate, Case, Config};
use feedlin::{Function, Model, MODELS};

fn model(name: &str) -> &'static dyn Model {
    *MODELS
        .iter()
        .find(|m| m.info().name == name)
        .expect("bundled model")
}

fn on_estimate(m: &dyn Model, case: Case, seed: u64) -> Config {
    let mut cfg = Config::new(m, case);
    configure(m, &mut cfg, None, None, Some(seed), &[]).unwrap();
    cfg
}

#[test]
fn verify_passes_on_the_estimator_functions_of_every_model_that_has_them() {
    let with: Vec<&dyn Model> = MODELS
        .iter()
        .copied()
        .filter(|m| m.estimation().is_some())
        .collect();
    assert!(
        with.len() >= 2,
        "the tri-rotor and the encoder arm declare [measurements]"
    );
    for m in with {
        let info = m.info();
        for f in [
            Function::Meas,
            Function::MeasJacobian,
            Function::XdotJacobian,
        ] {
            assert!(info.index(f).is_some(), "{}: no {}", info.name, f.name());
        }
        let rows = feedlin::verify::verify(m, 25, 0xE5_7135).unwrap();
        for name in ["meas_jacobian", "xdot_jacobian"] {
            let row = rows
                .iter()
                .find(|r| r.function == name)
                .unwrap_or_else(|| panic!("{}: {name} is not verified", info.name));
            assert!(
                row.checks > 0 && row.passed(),
                "{}: {name} worst relative error {:.3e}",
                info.name,
                row.worst
            );
        }
    }
    // A model without measurements keeps its table: none of the three functions.
    let plain = model("pendulum_motor");
    assert!(plain.estimation().is_none() && plain.info().index(Function::Meas).is_none());
}

#[test]
fn with_only_the_angles_measured_the_loop_on_the_estimate_converges_where_the_state_feedback_loop_does(
) {
    let m = model("arm3_friction");
    // Converged: the final error below a campaign's default tolerance (0.1) after 15 s, for both loops.
    let mut sf = Config::new(m, Case::PlantOnly);
    sf.t_end = 15.0;
    let truth = simulate(m, &sf).unwrap();
    assert!(
        !truth.summary.diverged && truth.summary.final_error < 0.1,
        "{:?}",
        truth.summary
    );
    let mut cfg = on_estimate(m, Case::PlantOnly, 7);
    cfg.t_end = 15.0;
    let run = simulate(m, &cfg).unwrap();
    let s = &run.summary;
    assert!(!s.diverged && !s.singular && s.internal_stable, "{s:?}");
    // The torque disturbances keep the joints moving a little, so the error is small but not the noise-free loop's.
    assert!(
        s.final_error < 0.1,
        "final error {} on the estimate",
        s.final_error
    );
    let e = s.estimation.as_ref().expect("estimation summary");
    assert_eq!((e.states, e.measurements), (6, 3));
    // The rates are not measured, yet estimated: their RMS error is far below the 0.1 rad/s prior.
    for (name, rms) in &e.rms_error {
        assert!(rms.is_finite() && *rms < 0.05, "{name}: rms {rms}");
    }
    let tr = run.estimate.as_ref().unwrap();
    assert_eq!(tr.x_hat.len(), run.t.len());
}

#[test]
fn the_trirotor_two_stage_law_flies_on_the_estimate() {
    let m = model("trirotor");
    let truth = simulate(m, &Config::new(m, Case::TwoStage)).unwrap();
    let run = simulate(m, &on_estimate(m, Case::TwoStage, 3)).unwrap();
    let s = &run.summary;
    assert!(
        !truth.summary.diverged && !s.diverged && !s.singular,
        "{s:?}"
    );
    assert!(
        s.final_error < 0.1,
        "final error {} on the estimate (state feedback: {})",
        s.final_error,
        truth.summary.final_error
    );
    let e = s.estimation.as_ref().unwrap();
    // Body velocities are not measured; the filter infers them from position.
    let v = e.rms_error.iter().find(|(n, _)| n == "vx").unwrap().1;
    assert!(v < 0.2, "vx rms error {v}");
}

#[test]
fn a_campaigns_nees_lies_in_its_95_percent_band() {
    let m = model("arm3_friction");
    let base = on_estimate(m, Case::PlantOnly, 11);
    let runs = 24;
    let nees: Vec<f64> = (0..runs)
        .map(|i| {
            montecarlo::run_one(m, &base, &[], 5, 0.1, i)
                .unwrap()
                .nees_mean
                .expect("a run on the estimate has a NEES")
        })
        .collect();
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    let (lo, hi) = montecarlo::nees_band95(nees.len(), 6);
    assert!(lo < 6.0 && 6.0 < hi, "the band [{lo}, {hi}] holds n = 6");
    assert!(
        mean >= lo && mean <= hi,
        "run- and time-averaged NEES {mean} outside [{lo}, {hi}]"
    );
    // Different runs drew different noise.
    assert!(nees.windows(2).any(|w| w[0] != w[1]));
}

#[test]
fn a_filter_that_underestimates_the_process_noise_fails_the_nees_band() {
    // The same campaign with the plant's disturbances 10x what the filter assumes (its process noise is the spec's): the test
    // above must be able to fail, and does here.
    let m = model("arm3_friction");
    let mut base = on_estimate(m, Case::PlantOnly, 11);
    let c = m.info().param_names.iter().position(|p| *p == "c").unwrap();
    // Friction 40x in the plant only: a model error the filter does not know of.
    base.plant_params[c] *= 40.0;
    let runs = 24;
    let mean = (0..runs)
        .map(|i| {
            montecarlo::run_one(m, &base, &[], 5, 0.1, i)
                .unwrap()
                .nees_mean
                .unwrap()
        })
        .sum::<f64>()
        / runs as f64;
    let (_, hi) = montecarlo::nees_band95(runs as usize, 6);
    assert!(
        mean > hi,
        "NEES {mean} of a mismatched filter should exceed the band's top {hi}"
    );
}

#[test]
fn the_noise_seed_makes_runs_reproducible() {
    let m = model("arm3_friction");
    let a = simulate(m, &on_estimate(m, Case::PlantOnly, 42)).unwrap();
    let b = simulate(m, &on_estimate(m, Case::PlantOnly, 42)).unwrap();
    let c = simulate(m, &on_estimate(m, Case::PlantOnly, 43)).unwrap();
    assert_eq!(a.x, b.x);
    assert_eq!(a.summary, b.summary);
    assert_ne!(a.x, c.x, "another seed, other noise");
}

#[test]
fn estimator_usage_errors_exit_2() {
    let bin = env!("CARGO_BIN_EXE_feedlin");
    let dir = std::env::temp_dir().join(format!("feedlin-est-usage-{}", std::process::id()));
    for args in [
        vec![
            "simulate",
            "pendulum_motor",
            "--case",
            "1",
            "--estimator",
            "ekf",
        ],
        vec![
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--estimator",
            "ekf",
            "--measurement-rate",
            "0",
        ],
        vec![
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--estimator",
            "ekf",
            "--measurement-rate",
            "5000",
        ],
        vec![
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--measurement-rate",
            "100",
        ],
        vec![
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--estimator",
            "ekf",
            "--sample-rate",
            "100",
        ],
        vec![
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--estimator",
            "ekf",
            "--initial-estimate",
            "nope=1",
        ],
    ] {
        let out = std::process::Command::new(bin)
            .args(&args)
            .arg("--out-dir")
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!dir.exists(), "{args:?} wrote {}", dir.display());
    }
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_feedlin")
}

/// Runs the binary, asserts it succeeded, returns stdout.
fn feedlin_ok(args: &[String]) -> String {
    let out = std::process::Command::new(bin())
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "feedlin {} exited {:?}:\n{}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-est-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json_file(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Every file of a folder by name.
fn files(d: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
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

/// runs.csv as (header, rows of cells).
fn csv(d: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(d.join("runs.csv")).unwrap();
    let mut lines = text.lines();
    let split = |l: &str| l.split(',').map(String::from).collect::<Vec<_>>();
    let header = split(lines.next().unwrap());
    (header, lines.map(split).collect())
}

/// A short arm3_friction campaign on the estimate; every run gets its run record (--worst = --runs).
const CAMPAIGN: &[&str] = &[
    "montecarlo",
    "arm3_friction",
    "--case",
    "1",
    "--runs",
    "7",
    "--seed",
    "4",
    "--t-end",
    "2",
    "--estimator",
    "ekf",
    "--worst",
    "7",
];

fn campaign(extra: &[&str], out: &std::path::Path) -> String {
    let mut a = args(CAMPAIGN);
    a.extend(args(extra));
    a.push("--out-dir".into());
    a.push(out.display().to_string());
    feedlin_ok(&a)
}

#[test]
fn a_campaigns_estimation_block_has_every_states_pooled_rms_error_and_its_merged_shards_give_the_same(
) {
    let states = model("arm3_friction").info().state_names;
    let whole = tmp("whole");
    campaign(&["--threads", "2"], &whole);
    let shards: Vec<_> = (0..3).map(|i| tmp(&format!("shard{i}"))).collect();
    for (i, d) in shards.iter().enumerate() {
        campaign(&["--shard", &format!("{i}/3"), "--threads", "1"], d);
    }
    let merged = tmp("merged");
    let mut m = vec!["montecarlo-merge".to_string()];
    m.extend(shards.iter().rev().map(|d| d.display().to_string()));
    m.extend(["--out-dir".to_string(), merged.display().to_string()]);
    feedlin_ok(&m);

    let s = json_file(&whole.join("summary.json"));
    let e = &s["estimation"];
    let rms = e["rms_error"].as_object().expect("estimation.rms_error");
    assert_eq!(
        rms.keys().collect::<std::collections::BTreeSet<_>>(),
        states
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .iter()
            .collect(),
        "one rms_error per state"
    );
    for k in [
        "nees_mean",
        "nis_mean",
        "nees_band95",
        "nees_consistent",
        "states",
        "measurements",
    ] {
        assert!(!e[k].is_null(), "estimation.{k} is missing");
    }
    // Sharded and merged: the same files, byte for byte (so the same rms_error, exactly).
    let (a, b) = (files(&whole), files(&merged));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(
            bytes == &b[name],
            "{name} differs between the unsharded and the merged campaign"
        );
    }
    // The value is what the per-run records give: the RMS over every update of every run.
    let (header, rows) = csv(&whole);
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("runs.csv has no {name}"))
    };
    let mut total_updates = 0u64;
    for (i, name) in states.iter().enumerate() {
        let (mut sq, mut k) = (0.0, 0.0);
        for r in 0..7 {
            let rec = json_file(&whole.join(format!("run-{r:06}.json")));
            let re = &rec["result"]["estimation"];
            let u = re["updates"].as_u64().expect("a run record's updates");
            let v = re["rms_error"][*name]
                .as_f64()
                .expect("a run record's rms_error");
            // runs.csv holds the same per-run numbers.
            let row = rows.iter().find(|c| c[0] == r.to_string()).unwrap();
            assert_eq!(row[col("updates")].parse::<u64>().unwrap(), u);
            assert_eq!(
                row[col(&format!("rms_error.{name}"))]
                    .parse::<f64>()
                    .unwrap(),
                v
            );
            sq += u as f64 * v * v;
            k += u as f64;
            if i == 0 {
                total_updates += u;
            }
        }
        let want = (sq / k).sqrt();
        let got = rms[*name].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want,
            "{name}: summary {got}, from the run records {want}"
        );
        assert!(got > 0.0 && got.is_finite());
    }
    assert_eq!(e["updates"].as_u64(), Some(total_updates));
    for d in shards.iter().chain([&whole, &merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn simulate_replay_of_a_campaign_run_on_the_estimate_reproduces_its_filter() {
    let d = tmp("replay-campaign");
    campaign(&[], &d);
    let (header, rows) = csv(&d);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for run in [2u64, 5] {
        let file = d.join(format!("run-{run:06}.json"));
        let rec = json_file(&file);
        let cmd: Vec<String> = rec["command"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .map(|a| {
                if a == format!("run-{run:06}.json") {
                    file.display().to_string()
                } else {
                    a
                }
            })
            .collect();
        let out = tmp(&format!("replayed{run}"));
        let mut a = cmd.clone();
        a.extend(["--out-dir".to_string(), out.display().to_string()]);
        let line: serde_json::Value =
            serde_json::from_str(feedlin_ok(&a).lines().last().unwrap()).unwrap();
        let got = &line["estimation"];
        // The campaign's row (the NEES and NIS columns runs.csv has always had) and the run record's result.
        let row = rows.iter().find(|c| c[0] == run.to_string()).unwrap();
        let nees: f64 = row[col("nees_mean")].parse().unwrap();
        let nis: f64 = row[col("nis_mean")].parse().unwrap();
        assert_eq!(
            got["nees_mean"].as_f64(),
            Some(nees),
            "run {run}: the replay's NEES"
        );
        assert_eq!(
            got["nis_mean"].as_f64(),
            Some(nis),
            "run {run}: the replay's NIS"
        );
        assert_eq!(
            got["rms_error"], rec["result"]["estimation"]["rms_error"],
            "run {run}"
        );
        assert_eq!(
            line["final_error"], rec["result"]["final_error"],
            "run {run}"
        );
        // The run's own noise, not the campaign's --noise-seed.
        assert_eq!(got["noise_seed"], rec["estimator"]["noise_seed"]);
        assert_ne!(got["noise_seed"], serde_json::json!(1));
        let _ = std::fs::remove_dir_all(&out);
    }
    // A run record whose estimator settings are damaged is refused (exit 2, naming the key), not run with other noise.
    let file = d.join("run-000002.json");
    let mut rec = json_file(&file);
    rec["estimator"]["noise_seed"] = serde_json::json!(-3);
    let bad = d.join("bad.json");
    std::fs::write(&bad, rec.to_string()).unwrap();
    let out = tmp("replay-bad");
    let o = std::process::Command::new(bin())
        .args([
            "simulate",
            "arm3_friction",
            "--case",
            "1",
            "--estimator",
            "ekf",
            "--replay",
        ])
        .arg(&bad)
        .arg("--out-dir")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("estimator.noise_seed"), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// The unseen plant: a polar (revolute-prismatic) arm, angle and radius measured, neither rate.
const POLAR: &str = "tests/specs/polar_arm.toml";

#[test]
fn on_an_unseen_plant_loaded_from_its_spec_with_encoders_only_the_estimator_passes_verify_converges_and_is_consistent(
) {
    // Not one of the bundled models.
    assert!(MODELS.iter().all(|m| m.info().name != "polar_arm"));
    // The Jacobians against finite differences.
    let v: serde_json::Value =
        serde_json::from_str(&feedlin_ok(&args(&["verify", "--spec", POLAR, "--json"]))).unwrap();
    for f in ["meas_jacobian", "xdot_jacobian"] {
        let row = v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["function"] == f)
            .unwrap_or_else(|| panic!("{f} is not verified"));
        assert!(
            row["checks"].as_u64().unwrap() > 0 && row["passed"] == true,
            "{row}"
        );
    }
    // Two of four states measured, and the report finds the linearisation observable.
    let rep: serde_json::Value =
        serde_json::from_str(&feedlin_ok(&args(&["report", "--spec", POLAR, "--json"]))).unwrap();
    assert_eq!(
        rep["estimation"]["measurements"].as_array().unwrap().len(),
        2
    );
    assert_eq!(rep["estimation"]["observability"]["observable"], true);

    // The loop closed on the estimate converges where the state-feedback loop does.
    let sim = |extra: &[&str], name: &str| -> serde_json::Value {
        let out = tmp(name);
        let mut a = args(&["simulate", "--spec", POLAR, "--case", "1"]);
        a.extend(args(extra));
        a.extend(["--out-dir".to_string(), out.display().to_string()]);
        let line = feedlin_ok(&a);
        let _ = std::fs::remove_dir_all(&out);
        serde_json::from_str(line.lines().last().unwrap()).unwrap()
    };
    let truth = sim(&[], "polar-sf");
    let est = sim(&["--estimator", "ekf", "--noise-seed", "9"], "polar-ekf");
    for (what, s) in [("state feedback", &truth), ("estimate", &est)] {
        assert!(
            s["diverged"] == false && s["singular"] == false && s["internal_stable"] == true,
            "{what}: {s}"
        );
        let fe = s["final_error"].as_f64().unwrap();
        assert!(fe < 0.05, "{what}: final error {fe}");
    }
    // The same transient: each output's tracking RMS within 5 % of the state-feedback loop's.
    for (a, b) in truth["tracking_rms"]
        .as_array()
        .unwrap()
        .iter()
        .zip(est["tracking_rms"].as_array().unwrap())
    {
        let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
        assert!(
            (a - b).abs() < 0.05 * a,
            "tracking rms {b} on the estimate, {a} on the state"
        );
    }
    // The unmeasured rates are estimated well inside the 0.1 prior.
    for rate in ["w", "v"] {
        let r = est["estimation"]["rms_error"][rate].as_f64().unwrap();
        assert!(r < 0.02, "{rate}: rms error {r}");
    }

    // A campaign (the spec's dispersed initial states, each run its own noise and initial estimate error): NEES in its band.
    let d = tmp("polar-mc");
    let mut a = args(&[
        "montecarlo",
        "--spec",
        POLAR,
        "--case",
        "1",
        "--estimator",
        "ekf",
        "--runs",
        "30",
        "--seed",
        "3",
    ]);
    a.extend(["--out-dir".to_string(), d.display().to_string()]);
    feedlin_ok(&a);
    let s = json_file(&d.join("summary.json"));
    let e = &s["estimation"];
    let (lo, hi) = (
        e["nees_band95"][0].as_f64().unwrap(),
        e["nees_band95"][1].as_f64().unwrap(),
    );
    let nees = e["nees_mean"].as_f64().unwrap();
    assert!(lo < 4.0 && 4.0 < hi, "the band [{lo}, {hi}] holds n = 4");
    assert!(
        nees >= lo && nees <= hi && e["nees_consistent"] == true,
        "NEES {nees} outside [{lo}, {hi}]"
    );
    assert_eq!(e["runs_with_estimate"], 30);
    assert_eq!(e["rms_error"].as_object().unwrap().len(), 4);
    let _ = std::fs::remove_dir_all(&d);
}
