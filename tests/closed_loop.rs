//! Verification level 2: with u from the generated law, the integrated output of every model obeys y^(r) = v.
//! With constant v from the normal-form state T(x0), each output must follow the polynomial y0 + y0' t + ... + v t^r / r!.

use feedlin::eval::call;
use feedlin::integrate::{rk4, Span};
use feedlin::Args;
use feedlin::{Function, System};

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

#[test]
fn the_plant_law_makes_each_output_an_integrator_chain_driven_by_v() {
    for m in feedlin::MODELS {
        let info = m.info();
        let p = info.param_defaults.to_vec();
        let nx = info.state_names.len();
        let nu = info.input_names.len();
        // A generic state away from singular sets; angles small. A spec's scenario start overrides it where given: a plant whose
        // generic state is outside its physical domain (the reactor at c_B = 0.25 needs a negative dilution) starts where it operates.
        let mut x0: Vec<f64> = (0..nx).map(|i| 0.2 + 0.05 * i as f64).collect();
        if let Some(sc) = info.scenario {
            for &(i, v) in sc.initial {
                x0[i] = v;
            }
        }
        // Small v over a short horizon keeps the state away from singular sets the chain could drive into (maglev: zero coil current).
        let v: Vec<f64> = (0..nu).map(|i| 0.05 - 0.03 * i as f64).collect();
        let t0 = call(
            *m,
            Function::T(System::Plant),
            &Args {
                x: &x0,
                p: &p,
                ..Default::default()
            },
        )
        .unwrap();
        let mut rhs = |_t: f64, x: &[f64], dx: &mut [f64]| -> Result<(), String> {
            let u = call(
                *m,
                Function::Law(System::Plant),
                &Args {
                    x,
                    v: &v,
                    p: &p,
                    ..Default::default()
                },
            )?;
            let xd = call(
                *m,
                Function::Xdot,
                &Args {
                    x,
                    u: &u,
                    p: &p,
                    ..Default::default()
                },
            )?;
            dx.copy_from_slice(&xd);
            Ok(())
        };
        let traj = rk4(&mut rhs, &x0, &Span::new(0.0, 0.2, 0.005), 1e-4, None).unwrap();
        assert!(traj.event.is_none(), "{}: {:?}", info.name, traj.event);
        // Compare where beta is still well conditioned: some plants head for their singular set under constant v (maglev's coil current falls to zero).
        // |det beta| relative to its initial value measures this for SISO plants too, where a pivot ratio is always 1.
        let margin = |x: &[f64]| {
            call(
                *m,
                Function::DetBeta(System::Plant),
                &Args {
                    x,
                    p: &p,
                    ..Default::default()
                },
            )
            .unwrap()[0]
                .abs()
        };
        let m0 = margin(&x0);
        let last = traj
            .x
            .iter()
            .position(|x| margin(x) < 0.3 * m0)
            .unwrap_or(traj.x.len())
            .saturating_sub(1);
        assert!(
            traj.t[last] >= 0.02,
            "{}: beta degenerates within {} s",
            info.name,
            traj.t[last]
        );
        let (t_end, xe) = (traj.t[last], &traj.x[last]);
        let y = call(
            *m,
            Function::H,
            &Args {
                x: xe,
                p: &p,
                ..Default::default()
            },
        )
        .unwrap();
        let mut row = 0;
        for (i, &r) in info.relative_degrees.iter().enumerate() {
            let mut expect = v[i] * t_end.powi(r as i32) / factorial(r);
            for k in 0..r {
                expect += t0[row + k] * t_end.powi(k as i32) / factorial(k);
            }
            row += r;
            assert!(
                (y[i] - expect).abs() < 1e-8 * (1.0 + expect.abs()),
                "{} output {}: y = {} but the chain of {} integrators gives {}",
                info.name,
                info.output_names[i],
                y[i],
                r,
                expect
            );
        }
    }
}
