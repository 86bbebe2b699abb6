//! Benchmark: the tri-rotor's b_beta, full_b_beta, law and full_law loaded at run time (`feedlin::loaded`: the instruction-list
//! interpreter, loaded with `FEEDLIN_JIT=0`, and the native code feedlin-jit compiles at load time) against the compiled Rust
//! functions, on one thread, round-robin in one run: nanoseconds per call, a table on stdout.
//! Run with `cargo bench --bench evaluator` (or build it with `cargo test --release --workspace --bench evaluator --no-run`).

use feedlin::verify::Rng;
use feedlin::{Args, Model};
use feedlin_generated::trirotor as tr;
use nalgebra::SVector;
use std::hint::black_box;
use std::time::Instant;

fn ns_per_call(f: &mut dyn FnMut(), calls: usize) -> f64 {
    let t = Instant::now();
    for _ in 0..calls {
        f();
    }
    t.elapsed().as_nanos() as f64 / calls as f64
}

fn main() {
    let spec = std::path::Path::new("models/trirotor.toml");
    // One thread: nothing else reads the variable while it is set.
    std::env::set_var("FEEDLIN_JIT", "0");
    let t = Instant::now();
    let l = feedlin::loaded::load(spec)
        .expect("the bundled tri-rotor loads")
        .model;
    let interpreted_ms = t.elapsed().as_secs_f64() * 1e3;
    std::env::remove_var("FEEDLIN_JIT");
    let t = Instant::now();
    let j = feedlin::loaded::load(spec)
        .expect("the bundled tri-rotor loads")
        .model;
    eprintln!(
        "loaded models/trirotor.toml in {interpreted_ms:.0} ms (interpreter), {:.0} ms with the JIT ({} blocks native)",
        t.elapsed().as_secs_f64() * 1e3,
        j.program().native_blocks()
    );
    assert_eq!(
        l.program().native_blocks(),
        0,
        "FEEDLIN_JIT=0 keeps the interpreter"
    );
    // The JIT's share of a load: compiling the same program again (best of 5).
    let jit_ms = (0..5)
        .map(|_| {
            let t = Instant::now();
            drop(feedlin_jit::compile(l.program()).expect("the host has a Cranelift backend"));
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min);
    eprintln!("compiling its blocks with Cranelift: {jit_ms:.1} ms");
    for (name, r) in l.program().extra() {
        if let feedlin_model::program::Body::Eval(b) = &r.body {
            let mut ops = std::collections::BTreeMap::new();
            for r in b.runs {
                *ops.entry(format!("{:?}", r.op)).or_insert(0) += r.len;
            }
            eprintln!(
                "{name}: {} instructions in {} runs, {} constants, {} loads, {} registers: {ops:?}",
                b.code.len(),
                b.runs.len(),
                b.consts.len(),
                b.loads.len(),
                b.registers
            );
        }
    }
    let p = tr::Params::default();
    let pv = p.to_array();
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
    let a = Args {
        x: x.as_slice(),
        xa: xa.as_slice(),
        v: v.as_slice(),
        p: &pv,
        ..Args::default()
    };
    let info = l.info();
    let (bb, fbb) = (l.extra("b_beta").unwrap(), l.extra("full_b_beta").unwrap());
    let (law, full_law) = (
        info.function("law").unwrap(),
        info.function("full_law").unwrap(),
    );
    let compiled = feedlin::find("trirotor").unwrap();
    let mut out = [0.0; 42];
    let mut u = [0.0; 6];
    type Case<'a> = (
        &'a str,
        Box<dyn FnMut() + 'a>,
        Box<dyn FnMut() + 'a>,
        Box<dyn FnMut() + 'a>,
        Box<dyn FnMut() + 'a>,
    );
    let mut cases: Vec<Case> = vec![
        (
            "b_beta",
            Box::new(|| {
                black_box(tr::b_beta(black_box(&x), &p));
            }),
            Box::new(|| {
                drop(black_box(compiled.call_fn(
                    feedlin::Function::B(feedlin::System::Plant),
                    black_box(&a),
                    &mut [0.0; 6],
                )))
            }),
            Box::new(|| drop(black_box(l.call_extra(bb, black_box(&a), &mut out[..42])))),
            Box::new(|| drop(black_box(j.call_extra(bb, black_box(&a), &mut [0.0; 42])))),
        ),
        (
            "full_b_beta",
            Box::new(|| {
                black_box(tr::full_b_beta(black_box(&x), &xa, &p));
            }),
            Box::new(|| {
                drop(black_box(compiled.call_fn(
                    feedlin::Function::B(feedlin::System::Full),
                    black_box(&a),
                    &mut [0.0; 6],
                )))
            }),
            Box::new(|| drop(black_box(l.call_extra(fbb, black_box(&a), &mut [0.0; 42])))),
            Box::new(|| drop(black_box(j.call_extra(fbb, black_box(&a), &mut [0.0; 42])))),
        ),
        (
            "law",
            Box::new(|| drop(black_box(tr::law(black_box(&x), &p, &v)))),
            Box::new(|| drop(black_box(compiled.call(law, black_box(&a), &mut [0.0; 6])))),
            Box::new(|| drop(black_box(l.call(law, black_box(&a), &mut u)))),
            Box::new(|| drop(black_box(j.call(law, black_box(&a), &mut [0.0; 6])))),
        ),
        (
            "full_law",
            Box::new(|| drop(black_box(tr::full_law(black_box(&x), &xa, &p, &v)))),
            Box::new(|| {
                drop(black_box(compiled.call(
                    full_law,
                    black_box(&a),
                    &mut [0.0; 6],
                )))
            }),
            Box::new(|| drop(black_box(l.call(full_law, black_box(&a), &mut [0.0; 6])))),
            Box::new(|| drop(black_box(j.call(full_law, black_box(&a), &mut [0.0; 6])))),
        ),
    ];
    // FEEDLIN_BENCH_ONLY=NAME keeps one function's row.
    if let Ok(only) = std::env::var("FEEDLIN_BENCH_ONLY") {
        cases.retain(|c| c.0 == only);
    }
    // Round-robin: every cell once per round, so the shared machine's load falls on all of them alike; the median round is shown.
    // FEEDLIN_BENCH_ROUNDS / FEEDLIN_BENCH_CALLS shorten the run (for valgrind's instruction counts).
    let knob = |name: &str, default: usize| {
        std::env::var(name)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let (rounds, calls) = (
        knob("FEEDLIN_BENCH_ROUNDS", 9),
        knob("FEEDLIN_BENCH_CALLS", 20_000),
    );
    let mut t = vec![[vec![], vec![], vec![], vec![]]; cases.len()];
    for _ in 0..rounds {
        for (k, (_, typed, table, interpreted, jit)) in cases.iter_mut().enumerate() {
            for (j, f) in [typed, table, interpreted, jit].into_iter().enumerate() {
                t[k][j].push(ns_per_call(&mut **f, calls));
            }
        }
    }
    println!(
        "{:<12} {:>16} {:>22} {:>16} {:>16} {:>12} {:>10}",
        "function",
        "compiled typed",
        "compiled table (b/law)",
        "interpreted",
        "jit",
        "interp/typed",
        "jit/typed"
    );
    for (k, (name, ..)) in cases.iter().enumerate() {
        let med: Vec<f64> = t[k]
            .iter_mut()
            .map(|v| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            })
            .collect();
        println!(
            "{:<12} {:>13.1} ns {:>19.1} ns {:>13.1} ns {:>13.1} ns {:>11.2}x {:>9.2}x",
            name,
            med[0],
            med[1],
            med[2],
            med[3],
            med[2] / med[0],
            med[3] / med[0]
        );
    }
}
