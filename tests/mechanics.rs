//! A plant written from its energies generates the same laws as the same plant written by hand: models/arm_lagrange.toml (Euler-Lagrange,
//! issue 19) against models/arm_servo.toml (hand-inverted mass matrix), every generated function of the table at random states.

use feedlin::model::Rng;
use feedlin::{Args, Model};

fn model(name: &str) -> &'static dyn Model {
    feedlin::find(name).unwrap_or_else(|| panic!("model {name} is bundled"))
}

#[test]
fn arm_from_its_energies_equals_the_hand_derived_arm_in_every_function() {
    let (lag, hand) = (model("arm_lagrange"), model("arm_servo"));
    let (il, ih) = (lag.info(), hand.info());
    assert_eq!(
        il.state_names, ih.state_names,
        "same states in the same order"
    );
    assert_eq!(il.param_names, ih.param_names, "same parameters");
    let mut rng = Rng(0xA12_0019);
    let mut draw = |n: usize, s: f64| -> Vec<f64> {
        (0..n).map(|_| s * (2.0 * rng.uniform() - 1.0)).collect()
    };
    let mut compared = 0;
    for _ in 0..40 {
        let x = draw(il.state_names.len(), 1.2);
        // Actuator torques near what the arm needs, so the full-system functions see ordinary values.
        let xa = draw(il.actuator_state_names.len(), 10.0);
        let u = draw(il.input_names.len(), 10.0);
        let xdot = draw(il.state_names.len(), 2.0);
        // Every system of the arm (plant, actuators, full) has two outputs, so every law takes two virtual inputs.
        let v = draw(il.output_names.len(), 3.0);
        for (fi, f) in il.functions.iter().enumerate() {
            let Some(hi) = ih.index(f.id) else { continue };
            let args = |p| Args {
                x: &x,
                xa: &xa,
                u: &u,
                xdot: &xdot,
                v: &v,
                p,
            };
            let mut a = vec![0.0; f.rows * f.cols];
            let mut b = vec![0.0; f.rows * f.cols];
            let ra = lag.call(fi, &args(il.param_defaults), &mut a);
            let rb = hand.call(hi, &args(ih.param_defaults), &mut b);
            match (ra, rb) {
                (Ok(()), Ok(())) => {
                    for (k, (p, q)) in a.iter().zip(&b).enumerate() {
                        let scale = b.iter().fold(1.0f64, |m, y| m.max(y.abs()));
                        assert!(
                            (p - q).abs() <= 1e-12 * scale,
                            "{}[{k}]: {p} from the energies against {q} by hand",
                            f.name
                        );
                    }
                    compared += 1;
                }
                (Err(e), Err(g)) => assert_eq!(
                    format!("{e:?}").split('(').next(),
                    format!("{g:?}").split('(').next(),
                    "{}",
                    f.name
                ),
                (ra, rb) => panic!(
                    "{}: {ra:?} from the energies against {rb:?} by hand",
                    f.name
                ),
            }
        }
    }
    assert!(compared > 40 * 10, "most functions compared ({compared})");
}
