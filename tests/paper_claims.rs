//! The paper's claims (shared/paper-claims.md) as tests on the tri-rotor scenario of trirotor-reference.md section 6 and on arm_servo; run with `cargo test --release -- --test-threads=1`.

use feedlin::sim::{simulate, Case, Config, Run};

fn tri() -> &'static dyn feedlin::Model {
    feedlin::find("trirotor").expect("trirotor is compiled in")
}

fn run(case: Case, edit: impl FnOnce(&mut Config)) -> Run {
    let m = tri();
    let mut cfg = Config::new(m, case);
    edit(&mut cfg);
    simulate(m, &cfg).expect("simulation runs")
}

/// Largest reference step |r_i - y_i(0)| of a run.
fn largest_step(r: &Run) -> f64 {
    r.y[0]
        .iter()
        .zip(&r.y_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// max over the common samples of |y_a,i - y_b,i|, divided by output i's reference step, worst output.
fn worst_relative_gap(a: &Run, b: &Run) -> f64 {
    let k = a.t.len().min(b.t.len());
    assert!(k > 1);
    (0..a.y_ref.len())
        .map(|i| {
            let step = (a.y_ref[i] - a.y[0][i]).abs();
            (0..k)
                .map(|s| (a.y[s][i] - b.y[s][i]).abs())
                .fold(0.0, f64::max)
                / step
        })
        .fold(0.0, f64::max)
}

#[test]
fn claim1_case1_without_actuators_converges_within_2_percent_of_largest_step() {
    let r = run(Case::PlantOnly, |_| {});
    let s = &r.summary;
    assert!(!s.diverged && !s.singular, "{s:?}");
    assert!(
        s.final_error < 0.02 * largest_step(&r),
        "final error {} after 15 s",
        s.final_error
    );
    assert!(s.settling_time_s.is_some(), "{s:?}");
}

#[test]
fn claim1_case2_ignored_actuators_diverge_while_case1_does_not() {
    let r = run(Case::ActuatorsIgnored, |_| {});
    let s = &r.summary;
    eprintln!("case 2 diverged at {:?} s: {:?}", s.t_diverged, s.message);
    assert!(s.diverged, "{s:?}");
    let t = s.t_diverged.expect("divergence time");
    assert!(t > 0.0 && t < 15.0);
    assert!(!run(Case::PlantOnly, |_| {}).summary.diverged);
}

#[test]
fn reference_section7_case2_is_stable_when_servo_lag_equals_motor_lag() {
    // trirotor-reference.md section 7: stable when tau_s <= tau_m; servo lag drives the failure.
    let m = tri();
    let r = run(Case::ActuatorsIgnored, |c| {
        c.set_param(m, "tau_s", 0.05).unwrap()
    });
    assert!(!r.summary.diverged, "{:?}", r.summary);
}

#[test]
fn claim2_case3_stays_within_20_percent_of_step_of_case1_and_approaches_it_as_c_grows() {
    // Metric: for each output, max over time of |y_case3 - y_case1| divided by that output's
    // reference step; worst output. The actuators start at hover trim, not at the first
    // command, so Case 3 lags Case 1 by the inner loop's time constant 1/c at the start; the
    // deviation should therefore fall roughly as 1/c. Asserted: at the paper's c = 150 below
    // 20 % (Case 2 on the same metric exceeds 100 %), and at c = 1000 below a quarter of the
    // c = 150 value (1/c scaling would give 0.15).
    let r1 = run(Case::PlantOnly, |_| {});
    let r3 = run(Case::TwoStage, |_| {});
    assert!(!r3.summary.diverged && !r3.summary.singular);
    let gap = worst_relative_gap(&r1, &r3);
    let gap_hi = worst_relative_gap(&r1, &run(Case::TwoStage, |c| c.inner_gain = 1000.0));
    eprintln!(
        "case 3 vs case 1, worst max|y3 - y1| / step: c = 150: {gap:.4}, c = 1000: {gap_hi:.4}"
    );
    assert!(gap < 0.2, "gap {gap}");
    assert!(gap_hi < 0.25 * gap, "c = 150: {gap}, c = 1000: {gap_hi}");
    // Without the inner loop (Case 2) the same metric is far larger, so the metric discriminates.
    let r2 = run(Case::ActuatorsIgnored, |_| {});
    assert!(worst_relative_gap(&r1, &r2) > 1.0);
}

#[test]
fn claim3_larger_inner_gain_shrinks_inner_tracking_error() {
    let lo = run(Case::TwoStage, |c| c.inner_gain = 100.0)
        .summary
        .inner_error_max
        .unwrap();
    let hi = run(Case::TwoStage, |c| c.inner_gain = 400.0)
        .summary
        .inner_error_max
        .unwrap();
    eprintln!("max |y_a - y_d| after 0.05 s: c = 100: {lo:.4e}, c = 400: {hi:.4e}");
    // After 0.05 s the inner error is what is left of the initial mismatch, decaying as
    // exp(-c t), plus the tracking lag ~ y_d' / c: both shrink with c, so four times the gain must
    // at least halve it.
    assert!(hi < 0.5 * lo, "c=100: {lo}, c=400: {hi}");
}

#[test]
fn claim5_case4_from_rest_is_singular_while_case3_from_rest_runs() {
    let r4 = run(Case::Classical, |c| c.from_rest = true);
    assert!(r4.summary.singular, "{:?}", r4.summary);
    assert!(
        r4.t.is_empty(),
        "no sample may be produced at a singular start"
    );
    assert!(r4.summary.final_error.is_finite());
    let r3 = run(Case::TwoStage, |c| c.from_rest = true);
    let s = &r3.summary;
    assert!(!s.singular && !s.diverged, "{s:?}");
    assert!(s.final_error < 0.02 * largest_step(&r3), "{s:?}");
}

#[test]
fn claim5_case4_converges_from_trim() {
    // The 1/s^3 loops are slower than the 1/s^2 ones (their weight has a double zero at wc/4),
    // so Case 4 is given 60 s.
    let r = run(Case::Classical, |c| c.t_end = 60.0);
    let s = &r.summary;
    assert!(!s.diverged && !s.singular, "{s:?}");
    assert!(s.final_error < 0.02 * largest_step(&r), "{s:?}");
}

#[test]
fn claim7_case3_settles_faster_than_case4() {
    let s3 = run(Case::TwoStage, |c| c.t_end = 60.0).summary;
    let s4 = run(Case::Classical, |c| c.t_end = 60.0).summary;
    eprintln!(
        "settling: case 3 {:?} s, case 4 {:?} s",
        s3.settling_time_s, s4.settling_time_s
    );
    let (t3, t4) = (s3.settling_time_s.unwrap(), s4.settling_time_s.unwrap());
    assert!(t3 < t4, "case 3 {t3} s, case 4 {t4} s");
}

#[test]
fn arm_servo_case3_with_command_filter_tracks_case1() {
    // Actuator relative degree 2: y_d'' comes from the command filter (sim module doc).
    let m = feedlin::find("arm_servo").unwrap();
    let go = |case: Case, tau: f64| {
        let mut c = Config::new(m, case);
        c.filter_tau = tau;
        simulate(m, &c).unwrap()
    };
    let r1 = go(Case::PlantOnly, 0.005);
    let r3 = go(Case::TwoStage, 0.005);
    assert!(!r3.summary.diverged && !r3.summary.singular);
    let gap = worst_relative_gap(&r1, &r3);
    eprintln!("arm_servo case 3 vs case 1: {gap:.3e}");
    assert!(gap < 0.05, "{gap}");
    // A slower filter passes a laggier y_d'', so the inner error grows with tau_f.
    let fast = r3.summary.inner_error_max.unwrap();
    let slow = go(Case::TwoStage, 0.05).summary.inner_error_max.unwrap();
    eprintln!("arm_servo inner error: tau_f 0.005: {fast:.3e}, 0.05: {slow:.3e}");
    assert!(fast < slow);
}

#[test]
fn cli_prints_json_summary_as_last_stdout_line() {
    let dir = std::env::temp_dir().join(format!("feedlin-sim-cli-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args([
            "simulate",
            "trirotor",
            "--case",
            "4",
            "--from-rest",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    let last = stdout.lines().last().expect("some stdout");
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    for k in [
        "case",
        "diverged",
        "t_diverged",
        "settling_time_s",
        "final_error",
        "singular",
    ] {
        assert!(v.get(k).is_some(), "missing {k} in {last}");
    }
    assert_eq!(v["singular"], true);
    assert_eq!(v["case"], 4);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be evaluated"));
    assert!(!stdout.to_lowercase().contains("nan"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args([
            "simulate", "trirotor", "--case", "1", "--t-end", "2", "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(v["diverged"], false);
    assert!(v["final_error"].is_number());
    let csv = std::fs::read_to_string(dir.join("case1.csv")).unwrap();
    assert!(csv.starts_with("t [s],out_phi,"));
    assert!(dir.join("case1.svg").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
