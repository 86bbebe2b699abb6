//! Property of every compiled-in model: a control law (`law`, `alpha` and their full-system and actuator variants, the functions that return
//! `Result`) never returns `Ok` with a non-finite value, at random states and on the singular sets (states at 0, at +-pi/2 where cos vanishes,
//! at pi, and at extreme magnitudes where products overflow), with parameters at and around their defaults.
//! The plain functions (f, b, beta, ...) return whatever f64 arithmetic gives; the laws are the boundary that must refuse.

use feedlin::{Args, MODELS};

/// The toolkit's deterministic generator (SplitMix64), so a failure reproduces, plus the values laws typically become singular at.
struct Rng(feedlin::verify::Rng);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0.uniform()
    }

    /// A coordinate: random, or one of the values on which laws typically become singular.
    fn coordinate(&mut self) -> f64 {
        const SPECIAL: &[f64] = &[
            0.0,
            -0.0,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            1e-300,
            -1e-300,
            1e6,
            -1e6,
            1e154,
        ];
        if self.unit() < 0.4 {
            SPECIAL[(self.unit() * SPECIAL.len() as f64) as usize % SPECIAL.len()]
        } else {
            6.0 * self.unit() - 3.0
        }
    }
}

#[test]
fn no_law_returns_ok_with_a_non_finite_value_even_on_singular_sets() {
    let mut rng = Rng(feedlin::verify::Rng(0x00F1_A7E5));
    let mut calls = 0usize;
    let mut oks = 0usize;
    let mut failures = vec![];
    for model in MODELS {
        let info = model.info();
        let nx = info.state_names.len();
        let na = info.actuator_state_names.len();
        let nu = info.input_names.len().max(info.actuator_input_names.len());
        let ny = info
            .output_names
            .len()
            .max(info.actuator_output_names.len());
        for trial in 0..400 {
            let x: Vec<f64> = (0..nx).map(|_| rng.coordinate()).collect();
            let xa: Vec<f64> = (0..na).map(|_| rng.coordinate()).collect();
            let u: Vec<f64> = (0..nu).map(|_| rng.coordinate()).collect();
            let xdot: Vec<f64> = (0..nx).map(|_| rng.coordinate()).collect();
            let v: Vec<f64> = (0..ny).map(|_| rng.coordinate()).collect();
            // Half the trials at the defaults, half with every parameter scaled by 0.5..2.
            let p: Vec<f64> = info
                .param_defaults
                .iter()
                .map(|d| {
                    if trial % 2 == 0 {
                        *d
                    } else {
                        d * (0.5 + 1.5 * rng.unit())
                    }
                })
                .collect();
            let args = Args {
                x: &x,
                xa: &xa,
                u: &u,
                xdot: &xdot,
                v: &v,
                p: &p,
            };
            let laws = info
                .functions
                .iter()
                .enumerate()
                .filter(|(_, f)| f.name.ends_with("law") || f.name.ends_with("alpha"));
            for (fi, f) in laws {
                let mut out = vec![0.0; f.rows * f.cols];
                calls += 1;
                if model.call(fi, &args, &mut out).is_ok() {
                    oks += 1;
                    if let Some(bad) = out.iter().find(|o| !o.is_finite()) {
                        failures.push(format!(
                            "{}::{} returned Ok({bad}) at x = {x:?}, xa = {xa:?}, p = {p:?}",
                            info.name, f.name
                        ));
                    }
                }
            }
        }
    }
    eprintln!(
        "{calls} law calls over {} models, {oks} returned Ok",
        MODELS.len()
    );
    assert!(
        oks > calls / 4,
        "too few calls succeeded ({oks} of {calls}) for the property to say much"
    );
    failures.truncate(20);
    assert!(
        failures.is_empty(),
        "{} failures, first ones:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
