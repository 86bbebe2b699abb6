//! Verdicts at the operating point the user declared (issue 30): every equilibrium the search finds, "none found" never called
//! "none exists", the cause of a bound violation named from the normal-form coordinates, verdicts that do not depend on the run
//! length, and default crossovers from the plant's own time scale.

use std::path::PathBuf;
use std::process::{Command, Output};

fn feedlin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(args)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-oppoints-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `simulate` into a fresh folder; the summary (last stdout line), the record and stderr.
fn simulate(name: &str, args: &[&str]) -> (serde_json::Value, serde_json::Value, String) {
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
    let _ = std::fs::remove_dir_all(&dir);
    (last, rec, text(&out.stderr))
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn pmsm_equilibrium_across_the_singular_set_is_found_not_declared_absent() {
    // i_d = 40 A lies beyond the singular set i_d = psi / (L_q - L_d) = 33.3 A from the start at i_d = 0; the equilibrium exists:
    // i_q from the torque balance 1.5 p (psi + (L_d - L_q) i_d) i_q = T_L, v = (R i_d, R i_q) at rest.
    let (s, rec, err) = simulate(
        "pmsm-across",
        &[
            "pmsm",
            "--case",
            "1",
            "--t-end",
            "0.5",
            "--initial",
            "i_q=0.1667",
            "--target",
            "y_id=40",
        ],
    );
    assert_eq!(s["reference_reachable"], true, "{s}\n{err}");
    let eq = &rec["config"]["equilibrium"];
    let (p, psi, dl, tl, r) = (4.0, 0.1, 0.002 - 0.005, 0.1, 0.5);
    let iq = tl / (1.5 * p * (psi + dl * 40.0));
    assert!((num(&eq["state"]["i_d"]) - 40.0).abs() < 1e-8, "{eq}");
    assert!(
        (num(&eq["state"]["i_q"]) - iq).abs() < 1e-8,
        "{eq} against {iq}"
    );
    assert!((num(&eq["input"]["v_d"]) - r * 40.0).abs() < 1e-6, "{eq}");
    assert!(!err.contains("no equilibrium"), "{err}");
}

#[test]
fn pmsm_speed_step_is_internally_stable_whatever_the_run_length_and_settles() {
    // theta integrates the speed output: it grows linearly by design and is exempt, named in the summary.
    for t_end in ["2", "15"] {
        let (s, _, err) = simulate(
            &format!("pmsm-speed-{t_end}"),
            &[
                "pmsm",
                "--case",
                "1",
                "--t-end",
                t_end,
                "--target",
                "y_speed=100",
                "--wc",
                "20,100",
            ],
        );
        assert_eq!(s["internal_stable"], true, "t_end {t_end}: {s}\n{err}");
        assert_eq!(s["diverged"], false, "{s}");
        assert!(
            s["settling_time_s"].is_number(),
            "a run that tracks gets its settling time: {s}"
        );
        assert_eq!(
            s["integrating_states"]["theta"], "the integral of output y_speed",
            "{s}"
        );
    }
}

#[test]
fn a_divergence_names_what_the_state_is_to_the_loop() {
    // The PMSM at a crossover far too slow for its load torque: the speed (an output) runs off; the loop is blamed, not the zero dynamics.
    // Started off rest (no current to hold the load torque), so the speed runs off before the loop acts.
    let (s, _, err) = simulate(
        "pmsm-slow",
        &[
            "pmsm",
            "--case",
            "1",
            "--wc",
            "0.05,0.05",
            "--t-end",
            "15",
            "--initial",
            "i_q=0",
        ],
    );
    assert_eq!(
        s["diverged"], true,
        "the test needs a run that diverges: {s}\n{err}"
    );
    let msg = err
        .lines()
        .find(|l| l.contains("diverged"))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(!msg.contains("internal dynamics are unstable"), "{msg}");
    assert!(
        msg.contains("y_speed") || msg.contains("outer loop did not track"),
        "{msg}"
    );
    // The PVTOL's roll angle is an internal state: there the zero dynamics are blamed.
    let (s, _, err) = simulate("pvtol-roll", &["pvtol", "--case", "1"]);
    assert_eq!(s["diverged"], true, "{s}");
    let msg = err
        .lines()
        .find(|l| l.contains("left its bound"))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(
        msg.contains("state theta") && msg.contains("an internal state (zero dynamics)"),
        "{msg}"
    );
}

#[test]
fn reactor_report_lists_both_branches_and_judges_the_declared_one() {
    let out = feedlin(&["report", "van_de_vusse", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let eqs = r["plant"]["equilibria"]
        .as_array()
        .expect("equilibria listed");
    assert_eq!(eqs.len(), 2, "{eqs:?}");
    let z = &r["plant"]["zero_dynamics"];
    assert!((num(&z["equilibrium"]["c_A"]) - 5.0).abs() < 1e-9, "{z}");
    assert_eq!(z["minimum_phase"], true);
    // The simulation from the scenario's start on the stable branch converges there.
    let (s, rec, _) = simulate("vdv", &["van_de_vusse", "--case", "1"]);
    assert_eq!(s["internal_stable"], true, "{s}");
    assert!(
        (num(&rec["config"]["equilibrium"]["state"]["c_A"]) - 5.0).abs() < 1e-8,
        "{rec}"
    );
}

#[test]
fn default_crossover_follows_the_plant_and_is_printed() {
    // The reactor's rates are tens per hour: its default crossover is far above 1 (per hour here), and --wc overrides it.
    let (s, _, _) = simulate("vdv-wc", &["van_de_vusse", "--case", "1"]);
    let wc = num(&s["crossover"][0]);
    assert!(wc > 10.0, "{s}");
    let (s, _, _) = simulate("vdv-wc-flag", &["van_de_vusse", "--case", "1", "--wc", "3"]);
    assert_eq!(num(&s["crossover"][0]), 3.0);
    // The tri-rotor's spec names every crossover: those stay.
    let (s, _, _) = simulate("tri-wc", &["trirotor", "--case", "1", "--t-end", "0.5"]);
    assert_eq!(
        s["crossover"],
        serde_json::json!([2.0, 2.0, 2.0, 1.0, 1.0, 1.0]),
        "{s}"
    );
}

#[test]
fn a_default_step_whose_equilibrium_is_singular_says_so() {
    // The ball and beam at rest: its equilibrium has dtheta = 0, in the singular set 2 B dtheta r = 0.
    let (_, rec, err) = simulate("bb-default", &["ball_beam", "--case", "1", "--t-end", "1"]);
    assert!(
        err.contains("cannot be evaluated at the equilibrium"),
        "{err}"
    );
    let w = rec["warnings"].to_string();
    assert!(w.contains("cannot be evaluated at the equilibrium"), "{w}");
}
