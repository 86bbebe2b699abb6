//! Benchmark: nanoseconds per call of the generated laws (a table on stdout). Run with `cargo bench --bench laws`.
//! Timings are medians of repeated batches in one run; compare rows with each other, not with other machines.

use feedlin::verify::{Rng, Sample};
use std::hint::black_box;
use std::time::Instant;

fn median_ns(mut f: impl FnMut(), calls: usize) -> f64 {
    let mut v: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                f();
            }
            t.elapsed().as_nanos() as f64 / calls as f64
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    println!("{:<16} {:<40} {:>10}", "model", "function", "ns/call");
    for m in feedlin::MODELS {
        let info = m.info();
        let s = Sample::random(*m, &mut Rng(3));
        let a = s.args();
        let idx = info.function("law").unwrap();
        let mut out = vec![0.0; info.input_names.len()];
        let ns = median_ns(
            || black_box(m.call(idx, black_box(&a), &mut out)).unwrap(),
            20_000,
        );
        println!(
            "{:<16} {:<40} {:>10.1}",
            info.name, "law (through the slice interface)", ns
        );
        if info.has_actuators {
            let idx = info.function("full_law").unwrap();
            let mut out = vec![0.0; info.actuator_input_names.len()];
            // The classical law is undefined where a motor is stopped; random samples have positive actuator states.
            if m.call(idx, &a, &mut out).is_ok() {
                let ns = median_ns(
                    || black_box(m.call(idx, black_box(&a), &mut out)).unwrap(),
                    20_000,
                );
                println!(
                    "{:<16} {:<40} {:>10.1}",
                    info.name, "full_law, classical (slice interface)", ns
                );
            }
        }
    }
    // Typed, allocation-free path of the tri-rotor: the two-stage step and the classical law.
    use feedlin_generated::trirotor as tr;
    use nalgebra::SVector;
    let p = tr::Params::default();
    let mut rng = Rng(5);
    let x = SVector::<f64, 12>::from_fn(|_, _| rng.signed(0.1, 0.5));
    let xa = SVector::<f64, 6>::from_fn(|i, _| {
        if i < 3 {
            rng.range(500.0, 700.0)
        } else {
            rng.range(0.0, 0.1)
        }
    });
    let v = SVector::<f64, 6>::from_fn(|_, _| rng.signed(0.1, 1.0));
    let vdot = SVector::<f64, 6>::from_fn(|_, _| rng.signed(0.1, 1.0));
    let ns = median_ns(|| drop(black_box(tr::law(black_box(&x), &p, &v))), 50_000);
    println!("{:<16} {:<40} {:>10.1}", "trirotor", "law (typed)", ns);
    let two_stage = || {
        // Outer law, u' = beta^-1 (v' - b' - beta' u) from the directional derivatives, reference and its rate, inner first-order backstepping.
        // b and beta once: the outer law and u' share them (benches/vs_casadi.rs times the same step against CasADi).
        // b, beta, b', beta' in one function, the reference with its Jacobian, the inner law with the actuator's diagonal beta_a.
        let (b, beta, b_dot, beta_dot) = tr::b_beta_rates(&x, &xa, &p);
        // One factorisation of beta for u and u'.
        let (u, lu) = tr::beta_factor_solve(&beta, &(v - b)).unwrap();
        let udot = lu.solve(&(vdot - b_dot - beta_dot * u)).unwrap();
        let (yd, jac) = tr::reference_with_jacobian(&u, &p);
        let va = jac * udot - (xa - yd) * 150.0;
        tr::act_law(&xa, &p, &va).unwrap()
    };
    let ns = median_ns(
        || {
            black_box(two_stage());
        },
        20_000,
    );
    println!(
        "{:<16} {:<40} {:>10.1}",
        "trirotor", "two-stage step (outer + u' + inner, typed)", ns
    );
    let ns = median_ns(
        || drop(black_box(tr::full_law(black_box(&x), &xa, &p, &v))),
        20_000,
    );
    println!(
        "{:<16} {:<40} {:>10.1}",
        "trirotor", "classical full_law (typed)", ns
    );
}
