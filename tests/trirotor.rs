//! The tri-rotor reference model (shared/trirotor-reference.md): relative degrees, the closed-form determinants at random states, and the singular sets the paper names.

use feedlin::eval::call;
use feedlin::verify::Rng;
use feedlin::Args;
use feedlin::{Function, System};

fn model() -> &'static dyn feedlin::Model {
    feedlin::find("trirotor").expect("models/trirotor.toml is compiled in")
}

#[test]
fn relative_degrees_are_two_for_the_plant_and_three_with_actuators() {
    let i = model().info();
    assert_eq!(i.relative_degrees, &[2; 6]);
    assert_eq!(i.full_relative_degrees, &[3; 6]);
    assert_eq!(i.zero_dynamics_dim, 0);
    assert!(i.has_c1c2);
}

#[test]
fn names_follow_the_reference_order() {
    let i = model().info();
    assert_eq!(
        i.state_names,
        &["vx", "vy", "vz", "wx", "wy", "wz", "phi", "theta", "psi", "x", "y", "z"]
    );
    assert_eq!(
        i.input_names,
        &["rho1", "rho2", "rho3", "rho4", "rho5", "rho6"]
    );
    assert_eq!(
        i.actuator_state_names,
        &["wm1", "wm2", "wm3", "as1", "as2", "as3"]
    );
    assert_eq!(
        i.param_names,
        &["g", "M", "l", "Ix", "Iy", "Iz", "kf", "kt", "tau_m", "tau_s"]
    );
}

#[test]
fn determinants_match_the_reference_closed_forms_at_random_states() {
    let m = model();
    let i = m.info();
    let pv = |n: &str| i.param_defaults[i.param_names.iter().position(|p| *p == n).unwrap()];
    let (mm, l, ix, iy, iz, kf, tm, ts) = (
        pv("M"),
        pv("l"),
        pv("Ix"),
        pv("Iy"),
        pv("Iz"),
        pv("kf"),
        pv("tau_m"),
        pv("tau_s"),
    );
    let mut rng = Rng(7);
    for _ in 0..200 {
        let x: Vec<f64> = (0..12)
            .map(|k| {
                if (6..9).contains(&k) {
                    rng.range(-1.2, 1.2)
                } else {
                    rng.range(-3.0, 3.0)
                }
            })
            .collect();
        let xa: Vec<f64> = (0..6)
            .map(|k| {
                if k < 3 {
                    rng.range(1.0, 1500.0)
                } else {
                    rng.range(-0.5, 0.5)
                }
            })
            .collect();
        let a = Args {
            x: &x,
            xa: &xa,
            p: i.param_defaults,
            ..Default::default()
        };
        let cth = x[7].cos();
        let det = call(m, Function::DetBeta(System::Plant), &a).unwrap()[0];
        let want = 27.0 * kf.powi(6) * l.powi(3) / (4.0 * mm.powi(3) * ix * iy * iz * cth);
        assert!(
            (det - want).abs() <= 1e-10 * want.abs(),
            "det beta {det} vs closed form {want}"
        );
        // The determinant of the generated beta itself, by elimination, agrees too.
        let beta = call(m, Function::Beta(System::Plant), &a).unwrap();
        let lu = feedlin::solve::determinant(&beta, 6);
        assert!(
            (lu - want).abs() <= 1e-8 * want.abs(),
            "det of generated beta {lu} vs {want}"
        );
        let w = xa[0] * xa[1] * xa[2];
        let detf = call(m, Function::DetBeta(System::Full), &a).unwrap()[0];
        let wantf = -54.0 * kf.powi(6) * l.powi(3) * w.powi(3)
            / (mm.powi(3) * ix * iy * iz * tm.powi(3) * ts.powi(3) * cth);
        assert!(
            (detf - wantf).abs() <= 1e-10 * wantf.abs(),
            "det beta_f {detf} vs closed form {wantf}"
        );
        let betaf = call(m, Function::Beta(System::Full), &a).unwrap();
        let luf = feedlin::solve::determinant(&betaf, 6);
        assert!(
            (luf - wantf).abs() <= 1e-7 * wantf.abs(),
            "det of generated beta_f {luf} vs {wantf}"
        );
    }
}

#[test]
fn singular_sets_are_the_ones_the_paper_names() {
    // Eq. 35: beta is nonsingular everywhere; cos(theta) = 0 is where Psi (and so beta) is undefined: a denominator factor of det beta.
    let i = model().info();
    assert!(
        i.singular_set.starts_with("never singular"),
        "{}",
        i.singular_set
    );
    assert_eq!(i.undefined_where, "cos(theta) = 0");
    assert_eq!(i.full_undefined_where, "cos(theta) = 0");
    for s in ["wm1 = 0", "wm2 = 0", "wm3 = 0"] {
        assert!(
            i.full_singular_set.contains(s),
            "full singular set `{}` lacks `{s}`",
            i.full_singular_set
        );
    }
    assert_eq!(
        i.full_singular_set.matches(" or ").count(),
        2,
        "{}",
        i.full_singular_set
    );
}

#[test]
fn laws_refuse_to_evaluate_on_the_singular_set_instead_of_returning_nan() {
    let m = model();
    let i = m.info();
    let x = [0.0; 12];
    let v = [0.1; 6];
    let rest = [0.0; 6];
    let a = Args {
        x: &x,
        xa: &rest,
        v: &v,
        p: i.param_defaults,
        ..Default::default()
    };
    assert!(
        call(m, Function::Law(System::Plant), &a).is_ok(),
        "the plant law exists with the motors stopped"
    );
    let e = call(m, Function::Law(System::Full), &a).unwrap_err();
    assert!(e.contains("singular") || e.contains("finite"), "{e}");
    let mut x90 = [0.0; 12];
    x90[7] = std::f64::consts::FRAC_PI_2;
    let a = Args {
        x: &x90,
        v: &v,
        p: i.param_defaults,
        ..Default::default()
    };
    assert!(
        call(m, Function::Law(System::Plant), &a).is_err(),
        "cos(theta) = 0 must be refused"
    );
    assert!(call(m, Function::SingularityMargin(System::Plant), &a).unwrap()[0] < 1e-12);
}
