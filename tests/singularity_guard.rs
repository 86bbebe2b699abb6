//! The laws' singularity guard on every shape of beta: one-input plants, diagonal and dense beta, denominators in det beta and extended
//! plants refuse near their singular set (`Err(Singular)` with the margin), ordinary states do not, and every `Ok` law is backward-stable.

use feedlin::{Args, Function, LawError, Model, System, MODELS};

fn model(name: &str) -> &'static dyn Model {
    *MODELS
        .iter()
        .find(|m| m.info().name == name)
        .unwrap_or_else(|| panic!("model {name} is bundled"))
}

/// The state of `name` with the named entries set (others 0), parameters at their defaults.
fn state(m: &dyn Model, set: &[(&str, f64)]) -> Vec<f64> {
    let info = m.info();
    let mut x = vec![0.0; info.state_names.len()];
    for &(n, v) in set {
        let i = info
            .state_names
            .iter()
            .position(|s| *s == n)
            .unwrap_or_else(|| panic!("{}: no state {n}", info.name));
        x[i] = v;
    }
    x
}

fn law(m: &dyn Model, x: &[f64], v: &[f64]) -> Result<Vec<f64>, LawError> {
    let info = m.info();
    let mut u = vec![0.0; info.input_names.len()];
    let a = Args {
        x,
        xa: &[],
        u: &[],
        xdot: &[],
        v,
        p: info.param_defaults,
    };
    m.call_fn(Function::Law(System::Plant), &a, &mut u)?;
    Ok(u)
}

fn margin(m: &dyn Model, x: &[f64]) -> f64 {
    let info = m.info();
    let a = Args {
        x,
        xa: &[],
        u: &[],
        xdot: &[],
        v: &[],
        p: info.param_defaults,
    };
    let mut out = [0.0];
    m.call_fn(Function::SingularityMargin(System::Plant), &a, &mut out)
        .expect("the margin evaluates");
    out[0]
}

fn assert_singular(name: &str, set: &[(&str, f64)]) {
    let m = model(name);
    let x = state(m, set);
    let v = vec![0.3; m.info().output_names.len()];
    match law(m, &x, &v) {
        Err(LawError::Singular { margin: mg }) => {
            assert!(
                mg < feedlin_model::SINGULARITY_TOLERANCE,
                "{name} {set:?}: margin {mg}"
            );
            assert_eq!(
                mg,
                margin(m, &x),
                "{name}: the error carries singularity_margin's value"
            );
        }
        other => panic!("{name} at {set:?}: expected Singular, got {other:?}"),
    }
}

fn assert_regular(name: &str, set: &[(&str, f64)]) {
    let m = model(name);
    let x = state(m, set);
    let v = vec![0.3; m.info().output_names.len()];
    let u = law(m, &x, &v).unwrap_or_else(|e| panic!("{name} at {set:?}: {e}"));
    assert!(u.iter().all(|u| u.is_finite()));
    assert!(
        margin(m, &x) > 1e-6,
        "{name} at {set:?}: margin {}",
        margin(m, &x)
    );
}

#[test]
fn one_input_ball_and_beam_refuses_at_r_1e_200_and_answers_at_an_ordinary_state() {
    // det beta = 2 B r dtheta: the 1 x 1 pivot ratio is 1 for any nonzero value, so only the factors can see this.
    assert_singular("ball_beam", &[("r", 1e-200), ("dtheta", 1.0)]);
    assert_singular("ball_beam", &[("r", 0.5), ("dtheta", 0.0)]);
    assert_singular("ball_beam", &[]);
    assert_regular("ball_beam", &[("r", 0.5), ("dtheta", 1.0)]);
}

#[test]
fn cart_pole_refuses_with_the_pole_horizontal_and_answers_at_0_3_rad() {
    assert_singular("cart_pole", &[("theta", std::f64::consts::FRAC_PI_2)]);
    assert_regular("cart_pole", &[("theta", 0.3)]);
}

#[test]
fn extended_quadrotor_refuses_at_thrust_1e_13_and_answers_at_hover_thrust() {
    // The dynamic extension's det beta carries the thrust state T as a factor.
    let m = model("quadrotor");
    assert!(
        m.info().state_names.contains(&"T"),
        "the quadrotor is extended by its thrust T"
    );
    assert_singular("quadrotor", &[("T", 1e-13)]);
    assert_regular("quadrotor", &[("T", 4.6), ("phi", 0.1), ("theta", -0.1)]);
}

#[test]
fn pvtol_with_constant_det_beta_answers_everywhere_it_is_finite() {
    assert_regular("pvtol", &[("theta", 0.4)]);
    assert_regular("pvtol", &[("theta", std::f64::consts::FRAC_PI_2)]);
}

#[test]
fn denominator_factors_are_reported_as_undefined_not_singular() {
    let info = model("cart_pole").info();
    assert!(
        !info.singular_set.contains("sin(theta)"),
        "the singular set holds only positive-exponent factors: {}",
        info.singular_set
    );
    assert!(
        info.singular_set.contains("cos(theta)"),
        "{}",
        info.singular_set
    );
    assert!(
        info.undefined_where.contains("sin(theta)"),
        "{}",
        info.undefined_where
    );
}

/// |beta u + b - v| relative to |b| + |v| + |beta| |u| (infinity norms) at x, evaluated with the table's b and beta.
fn backward_error(m: &dyn Model, x: &[f64], v: &[f64], u: &[f64]) -> f64 {
    let info = m.info();
    let ny = info.output_names.len();
    let a = Args {
        x,
        xa: &[],
        u: &[],
        xdot: &[],
        v: &[],
        p: info.param_defaults,
    };
    let mut b = vec![0.0; ny];
    let mut beta = vec![0.0; ny * u.len()];
    m.call_fn(Function::B(System::Plant), &a, &mut b)
        .expect("b");
    m.call_fn(Function::Beta(System::Plant), &a, &mut beta)
        .expect("beta");
    let amax = |s: &[f64]| s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let row_sum = (0..ny)
        .map(|i| {
            (0..u.len())
                .map(|j| beta[i * u.len() + j].abs())
                .sum::<f64>()
        })
        .fold(0.0f64, f64::max);
    let res: Vec<f64> = (0..ny)
        .map(|i| {
            (0..u.len())
                .map(|j| beta[i * u.len() + j] * u[j])
                .sum::<f64>()
                + b[i]
                - v[i]
        })
        .collect();
    amax(&res) / (amax(&b) + amax(v) + row_sum * amax(u))
}

#[test]
fn every_ok_plant_law_is_backward_stable_at_random_states() {
    let mut rng = feedlin::verify::Rng(0x0B57_AB1E);
    let mut oks = 0;
    for m in MODELS {
        let info = m.info();
        let mut worst = 0.0f64;
        for _ in 0..300 {
            let x: Vec<f64> = (0..info.state_names.len())
                .map(|_| 3.0 * rng.uniform() - 1.5)
                .collect();
            let v: Vec<f64> = (0..info.output_names.len())
                .map(|_| 2.0 * rng.uniform() - 1.0)
                .collect();
            if let Ok(u) = law(*m, &x, &v) {
                oks += 1;
                worst = worst.max(backward_error(*m, &x, &v, &u));
            }
        }
        assert!(worst < 1e-10, "{}: backward error {worst:e}", info.name);
    }
    assert!(oks > 1000, "most random states are regular ({oks} Ok laws)");
}

#[test]
fn a_run_that_steps_across_the_singular_set_ends_singular_and_not_internally_stable() {
    // The ball and beam's rate dtheta passes through 0 between two samples; no sample is near enough for the guard, det beta changes sign.
    let dir = std::env::temp_dir().join(format!("feedlin-bb-cross-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(["simulate", "ball_beam", "--case", "1", "--out-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "a singular run is a result");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["singular"], true, "{summary}");
    assert_eq!(summary["internal_stable"], false, "{summary}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("det beta changed sign"));
    let _ = std::fs::remove_dir_all(&dir);
}
