//! Verdicts you can fly on (issue 18): `simulate` watches every state (`internal_stable`, `state_max_abs`), takes its defaults from the model being run,
//! starts and tracks what `--initial` and `--target` say (recorded and repeated), and says when a reference is not an equilibrium of the plant.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn feedlin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-verdicts-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Runs `simulate` with `args` into a fresh folder; returns the last stdout line (the summary), the record and stderr.
fn simulate(name: &str, args: &[&str]) -> (serde_json::Value, serde_json::Value, String, PathBuf) {
    let dir = tmp(name);
    let mut all = vec!["simulate"];
    all.extend(args);
    all.extend(["--out-dir", dir.to_str().unwrap()]);
    let out = feedlin(&all);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{args:?}: {}",
        text(&out.stderr)
    );
    let stdout = text(&out.stdout);
    let last = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let rec =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (last, rec, text(&out.stderr), dir)
}

fn names(v: &serde_json::Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

/// The model's state names from `eval`-free ground truth: the CSV header of a run (`NAME [unit]` columns between the outputs and the inputs).
fn csv_header(dir: &Path, case: u8) -> String {
    let csv = std::fs::read_to_string(dir.join(format!("case{case}.csv"))).unwrap();
    csv.lines().next().unwrap().to_string()
}

#[test]
fn pvtol_default_run_is_not_internally_stable_and_never_settled_while_the_trirotor_case3_is() {
    let (pv, _, err, dir) = simulate("pvtol", &["pvtol", "--case", "1"]);
    assert_eq!(pv["internal_stable"], false, "{pv}");
    assert!(pv["settling_time_s"].is_null(), "{pv}");
    // The roll angle is what ran away while the outputs x and z tracked: it ends far beyond both.
    let max = |n: &str| pv["state_max_abs"][n].as_f64().unwrap();
    assert!(
        max("theta") > 10.0 * max("x").max(max("z")),
        "{}",
        pv["state_max_abs"]
    );
    assert!(pv["final_error"].as_f64().unwrap() < 0.1, "{pv}");
    assert!(err.contains("theta"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    let (tri, _, _, dir) = simulate("tri3", &["trirotor", "--case", "3"]);
    assert_eq!(tri["internal_stable"], true, "{tri}");
    assert_eq!(tri["diverged"], false);
    assert!(tri["settling_time_s"].as_f64().is_some(), "{tri}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn state_max_abs_names_every_plant_state_and_matches_the_csv() {
    let (s, _, _, dir) = simulate("maxabs", &["trirotor", "--case", "1", "--t-end", "2"]);
    let header = csv_header(&dir, 1);
    let csv = std::fs::read_to_string(dir.join("case1.csv")).unwrap();
    let cols: Vec<&str> = header.split(',').collect();
    let max = s["state_max_abs"].as_object().unwrap();
    assert_eq!(max.len(), 12, "{max:?}");
    for (name, v) in max {
        // The column `name [unit]` of the CSV: its largest |value| is the summary's (to the CSV's 10 digits).
        let j = cols
            .iter()
            .position(|c| c.split(' ').next() == Some(name.as_str()) && c.contains('['))
            .unwrap_or_else(|| panic!("no column for state {name} in {header}"));
        let from_csv = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(j).unwrap().parse::<f64>().unwrap().abs())
            .fold(0.0, f64::max);
        let v = v.as_f64().unwrap();
        assert!(
            (v - from_csv).abs() <= 1e-8 * v.max(1e-300),
            "{name}: {v} vs {from_csv}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn defaults_come_from_the_model_being_run_not_the_first_model() {
    // pvtol's [scenario] says t_end = 10; trirotor's says 15; the first model alphabetically (arm_servo) has none.
    let (_, pv, _, d1) = simulate("tend-pvtol", &["pvtol", "--case", "1", "--dt", "0.01"]);
    let (_, tri, _, d2) = simulate("tend-tri", &["trirotor", "--case", "1", "--dt", "0.01"]);
    let (pv_t, tri_t) = (
        pv["config"]["t_end"].as_f64().unwrap(),
        tri["config"]["t_end"].as_f64().unwrap(),
    );
    assert_ne!(pv_t, tri_t);
    assert_eq!(pv_t, 10.0);
    assert_eq!(tri_t, 15.0);
    // The run lasted that long.
    let last_t = |d: &Path| {
        let csv = std::fs::read_to_string(d.join("case1.csv")).unwrap();
        let l = csv.lines().last().unwrap().to_string();
        l.split(',').next().unwrap().parse::<f64>().unwrap()
    };
    assert!((last_t(&d1) - 10.0).abs() < 1e-9 && (last_t(&d2) - 15.0).abs() < 1e-9);
    let help = text(&feedlin(&["simulate", "--help"]).stdout);
    assert!(
        help.contains("default: from the model's [scenario]"),
        "{help}"
    );
    let _ = std::fs::remove_dir_all(&d1);
    let _ = std::fs::remove_dir_all(&d2);
}

#[test]
fn initial_and_target_override_the_scenario_are_recorded_and_the_replay_gives_the_same_csv() {
    let (s, rec, _, dir) = simulate(
        "override",
        &[
            "pvtol",
            "--case",
            "1",
            "--t-end",
            "2",
            "--initial",
            "z=0.5",
            "--initial",
            "theta=-0.1",
            "--target",
            "out_z=0.7",
        ],
    );
    assert_eq!(s["reference_reachable"], true);
    let cfg = &rec["config"];
    assert_eq!(cfg["initial_state"]["z"], 0.5);
    assert_eq!(cfg["initial_state"]["theta"], -0.1);
    assert_eq!(names(&cfg["initial_state"]).len(), 6);
    assert_eq!(cfg["reference"]["out_z"], 0.7);
    // The spec's reference for the output not overridden stays.
    assert_eq!(cfg["reference"]["out_x"], 1.0);
    assert_eq!(rec["initial_state"], cfg["initial_state"]);
    assert_eq!(cfg["reference_shape"], "step");
    // The CSV starts where --initial said.
    let header = csv_header(&dir, 1);
    let csv = std::fs::read_to_string(dir.join("case1.csv")).unwrap();
    let first: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    let col = |n: &str| {
        header
            .split(',')
            .position(|c| c.starts_with(&format!("{n} [")))
            .unwrap()
    };
    assert_eq!(first[col("z")], 0.5);
    assert_eq!(first[col("theta")], -0.1);
    let cmd: Vec<String> = rec["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    let joined = cmd.join(" ");
    assert!(
        joined.contains("--initial z=0.5")
            && joined.contains("--initial theta=-0.1")
            && joined.contains("--target out_z=0.7"),
        "{joined}"
    );
    let again = tmp("override-again");
    let mut args = cmd.clone();
    args.extend(["--out-dir".into(), again.display().to_string()]);
    let out = Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(&args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read(dir.join("case1.csv")).unwrap(),
        std::fs::read(again.join("case1.csv")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&again);
}

#[test]
fn unknown_initial_or_target_names_are_usage_errors_listing_the_valid_names() {
    let dir = tmp("unknown");
    let d = dir.to_str().unwrap();
    for (flag, bad, valid) in [
        ("--initial", "nosuch=1", "theta"),
        ("--target", "theta=1", "out_x"),
    ] {
        let out = feedlin(&[
            "simulate",
            "pvtol",
            "--case",
            "1",
            flag,
            bad,
            "--out-dir",
            d,
        ]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(valid) && err.contains("--help"), "{err}");
        assert!(!dir.exists());
    }
}

#[test]
fn a_target_with_no_equilibrium_found_is_run_with_a_warning_and_reference_reachable_null() {
    let (s, rec, err, dir) = simulate(
        "unreachable",
        &[
            "cart_pole",
            "--case",
            "1",
            "--t-end",
            "3",
            "--target",
            "angle=0.2",
        ],
    );
    // Not found is not proven absent: null, and the warning says what was tried.
    assert!(s["reference_reachable"].is_null(), "{s}");
    assert!(rec["config"]["reference_reachable"].is_null());
    assert!(rec["config"]["equilibrium"].is_null());
    assert!(
        err.contains("warning")
            && err.contains("no equilibrium")
            && err.contains("none found from"),
        "{err}"
    );
    assert!(
        !err.contains("does not exist") && !err.contains("no state and input give"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    // Without --target the default step is chosen so that it is reachable, and the run says how.
    let (s, rec, err, dir) = simulate(
        "default-reachable",
        &["cart_pole", "--case", "1", "--t-end", "3"],
    );
    assert_eq!(s["reference_reachable"], true, "{s}");
    assert!(
        err.contains("no equilibrium") && err.contains("instead"),
        "{err}"
    );
    // The held reference keeps every state near the start: the cart does not run off.
    assert!(s["state_max_abs"]["s"].as_f64().unwrap() < 1.0, "{s}");
    assert!(rec["config"]["equilibrium"]["state"].is_object());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `feedlin eval MODEL --at` a point written to a temporary file.
fn eval(model: &str, point: serde_json::Value) -> serde_json::Value {
    let dir = tmp(&format!("eval-{model}"));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("point.json");
    std::fs::write(&p, point.to_string()).unwrap();
    let out = feedlin(&["eval", model, "--at", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
    serde_json::from_str(text(&out.stdout).trim()).unwrap()
}

fn trirotor_point() -> serde_json::Value {
    serde_json::json!({"states": {"vx": 0, "vy": 0, "vz": 0, "wx": 0.1, "wy": 0, "wz": 0, "phi": 0.2, "theta": -0.2, "psi": 0.3, "x": 1, "y": -1, "z": 3},
                       "actuator_states": [614.7, 614.7, 614.7, 0.0538, 0.0538, 0.0538]})
}

#[test]
fn eval_reports_t_alpha_margin_and_singular_for_plant_and_full() {
    let pv = eval(
        "pvtol",
        serde_json::json!({"states": [0.1, 0.2, 0.3, 0.0, 0.4, 0.1]}),
    );
    let plant = &pv["plant"];
    for k in [
        "b",
        "beta",
        "det_beta",
        "relative_degrees",
        "t",
        "alpha",
        "singularity_margin",
        "singular",
    ] {
        assert!(plant.get(k).is_some(), "pvtol plant lacks {k}: {pv}");
    }
    // T is the outputs and their first derivatives: x, vx, z, vz.
    let t: Vec<f64> = plant["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(t, vec![0.1, 0.2, 0.3, 0.0]);
    assert_eq!(plant["singular"], false);
    assert!(plant.get("law").is_none(), "no v, no law: {pv}");
    // alpha = -beta^-1 b.
    let b: Vec<f64> = plant["b"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let beta: Vec<Vec<f64>> = plant["beta"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let alpha: Vec<f64> = plant["alpha"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for i in 0..2 {
        let r = beta[i][0] * alpha[0] + beta[i][1] * alpha[1] + b[i];
        assert!(r.abs() < 1e-12, "row {i}: beta alpha + b = {r}");
    }
    let tri = eval("trirotor", trirotor_point());
    for sys in ["plant", "full"] {
        for k in [
            "b",
            "beta",
            "det_beta",
            "t",
            "alpha",
            "singularity_margin",
            "singular",
        ] {
            assert!(tri[sys].get(k).is_some(), "trirotor {sys} lacks {k}");
        }
        assert_eq!(tri[sys]["singular"], false);
        assert!(tri[sys]["singularity_margin"].as_f64().unwrap() > 0.0);
    }
    assert!(tri["full"].get("n").is_some() && tri["full"].get("c1").is_some());
    assert_eq!(tri["full"]["t"].as_array().unwrap().len(), 18);
}

#[test]
fn eval_gives_the_law_for_v_and_its_refusal_on_the_singular_set() {
    let mut p = trirotor_point();
    p["v"] = serde_json::json!([0.1, 0, 0, 0, 0, 0.2]);
    p["v_full"] = serde_json::json!([0, 0, 0, 0, 0, 0]);
    let tri = eval("trirotor", p);
    let u = |sys: &str| -> Vec<f64> {
        tri[sys]["law"]["u"]
            .as_array()
            .unwrap_or_else(|| panic!("{sys}: {tri}"))
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    assert_eq!(u("plant").len(), 6);
    assert_eq!(u("full").len(), 6);
    // With v = 0 the full law is alpha_f.
    let alpha_f: Vec<f64> = tri["full"]["alpha"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(u("full"), alpha_f);
    // The ball and beam at rest: det beta = 2 B r dtheta = 0, so the law refuses with its margin.
    let bb = eval(
        "ball_beam",
        serde_json::json!({"states": [0.5, 0, 0, 0], "v": [1.0]}),
    );
    assert_eq!(bb["plant"]["singular"], true, "{bb}");
    assert_eq!(bb["plant"]["law"]["error"], "singular", "{bb}");
    assert!(bb["plant"]["law"]["margin"].is_number());
    assert!(bb["plant"]["alpha"].is_null());
}
