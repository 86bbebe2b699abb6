//! The tri-rotor's laws emitted `--standalone --no-std` (crate feedlin-nostd-check, compiled under `#![no_std]`) against the std build,
//! and the f32 emission's accuracy against f64.

use feedlin::verify::Rng;
use feedlin_generated::trirotor as std_build;
use feedlin_nostd_check::{f32 as single, f64 as double};
use nalgebra::SVector;

/// A flight-like state away from the singular sets: Euler angles (states 6-8) below 0.6 rad, rates, speeds and positions moderate, motors spinning.
fn state(rng: &mut Rng) -> (SVector<f64, 12>, SVector<f64, 6>, SVector<f64, 6>) {
    let x = SVector::<f64, 12>::from_fn(|i, _| {
        if (6..9).contains(&i) {
            rng.signed(0.0, 0.6)
        } else {
            rng.signed(0.0, 2.0)
        }
    });
    let xa = SVector::<f64, 6>::from_fn(|i, _| {
        if i < 3 {
            rng.range(300.0, 900.0)
        } else {
            rng.signed(0.0, 0.3)
        }
    });
    let v = SVector::<f64, 6>::from_fn(|_, _| rng.signed(0.0, 3.0));
    (x, xa, v)
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[test]
fn no_std_standalone_laws_agree_with_the_std_build_to_1e_12() {
    let (p, pn) = (
        std_build::Params::default(),
        double::trirotor::Params::default(),
    );
    assert_eq!(
        p.to_array(),
        pn.to_array(),
        "both builds read the same spec defaults"
    );
    let mut rng = Rng(7);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let (x, xa, v) = state(&mut rng);
        let (b, beta) = std_build::b_beta(&x, &p);
        let (bn, betan) = double::trirotor::b_beta(&x, &pn);
        worst = worst
            .max(rel(bn.as_slice(), b.as_slice()))
            .max(rel(betan.as_slice(), beta.as_slice()));
        let u = std_build::law(&x, &p, &v).expect("flight states are regular");
        let un = double::trirotor::law(&x, &pn, &v).expect("flight states are regular");
        worst = worst.max(rel(un.as_slice(), u.as_slice()));
        let uf = std_build::full_law(&x, &xa, &p, &v).expect("spinning motors are regular");
        let ufn =
            double::trirotor::full_law(&x, &xa, &pn, &v).expect("spinning motors are regular");
        worst = worst.max(rel(ufn.as_slice(), uf.as_slice()));
    }
    assert!(
        worst <= 1e-12,
        "no_std build differs from the std build by {worst:e} relative"
    );
}

#[test]
fn no_std_law_refuses_the_singular_set_like_the_std_build() {
    let p = double::trirotor::Params::default();
    let mut x = SVector::<f64, 12>::zeros();
    x[7] = std::f64::consts::FRAC_PI_2; // theta = pi/2: cos(theta) = 0
    let v = SVector::<f64, 6>::zeros();
    assert!(double::trirotor::law(&x, &p, &v).is_err());
    assert!(std_build::law(&x, &std_build::Params::default(), &v).is_err());
}

#[test]
fn f32_law_stays_close_to_f64_at_1000_flight_states() {
    let p = std_build::Params::default();
    let p32 = single::trirotor::Params::from_slice(&p.to_array().map(|v| v as f32));
    let mut rng = Rng(11);
    let mut errs = vec![];
    for _ in 0..1000 {
        let (x, _, v) = state(&mut rng);
        let u = std_build::law(&x, &p, &v).expect("flight states are regular");
        let u32 = single::trirotor::law(&x.map(|v| v as f32), &p32, &v.map(|v| v as f32))
            .expect("flight states are regular in f32 too");
        let u32: Vec<f64> = u32.iter().map(|&v| f64::from(v)).collect();
        errs.push(rel(&u32, u.as_slice()));
    }
    errs.sort_by(f64::total_cmp);
    let (median, worst) = (errs[errs.len() / 2], errs[errs.len() - 1]);
    println!("f32 law against f64 at 1000 flight states: median relative error {median:.2e}, worst {worst:.2e}");
    // Single precision carries about 6e-8 relative; the law's conditioning may amplify it, but not to a thousandth.
    assert!(
        worst < 1e-3,
        "f32 law is off by {worst:e} relative (median {median:e})"
    );
}
