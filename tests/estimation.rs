//! The loop closed on an extended Kalman filter's estimate (issue 35): the generated estimator functions pass verify, the loop on the
//! estimate converges where the state-feedback loop does with only some states measured, a campaign's NEES lies in its chi-square
//! band, and the noise seed reproduces a run.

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
