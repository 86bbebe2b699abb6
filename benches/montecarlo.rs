//! Campaign throughput (issue 21): tri-rotor Cases 1, 3 and 4 (15 s, RK4 1 ms) on one thread, per run: as `simulate` runs them
//! with its files (CSV and figure), without files (what `montecarlo` does per run), and with the fused Case 3 kernels; then Case 3 of
//! the other bundled models with fused kernels (their own scenario length), table against fused; and Case 3 with two runs stepped together
//! on the two-lane kernels (`simulate_pair`, what `montecarlo --lanes 2` does; the second run's plant 5 % heavier, as a campaign's draw
//! would make it). Prints tables of milliseconds per run and runs per second per core (thread CPU time where the platform gives it, else
//! wall time).
//!
//! `cargo bench --bench montecarlo` (FEEDLIN_BENCH_RUNS=N runs per cell, default 5).

use feedlin::sim::{report, simulate, simulate_pair, Case, Config};
use std::time::Instant;

/// CPU time of this thread [s] (Linux: /proc/thread-self/stat), else None.
fn cpu() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + s) / 100.0)
}

/// Seconds per run of `body` over `runs` runs: CPU time if known and nonzero, else wall time.
fn per_run(runs: usize, mut body: impl FnMut()) -> f64 {
    let (w0, c0) = (Instant::now(), cpu());
    for _ in 0..runs {
        body();
    }
    let wall = w0.elapsed().as_secs_f64();
    match (c0, cpu()) {
        (Some(a), Some(b)) if b > a => (b - a) / runs as f64,
        _ => wall / runs as f64,
    }
}

/// Seconds per run of `cfg` and a 5 % heavier plant stepped together (`simulate_pair`), over `runs` pairs; None where the pair has no lane path.
fn lanes_per_run(m: &dyn feedlin::Model, cfg: &Config, runs: usize) -> Option<f64> {
    let mut other = cfg.clone();
    for p in &mut other.plant_params {
        *p *= 1.05;
    }
    let [a, b] = simulate_pair(m, [cfg, &other])?;
    if a.is_err() || b.is_err() {
        return None;
    }
    Some(
        per_run(runs, || {
            let [a, b] = simulate_pair(m, [cfg, &other]).expect("the pair ran above");
            std::hint::black_box((a.unwrap().summary, b.unwrap().summary));
        }) / 2.0,
    )
}

fn main() {
    let runs: usize = std::env::var("FEEDLIN_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let m = feedlin::find("trirotor").expect("bundled tri-rotor");
    let dir = std::env::temp_dir().join(format!("feedlin-bench-mc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!("tri-rotor, 15 s, RK4 dt = 1 ms, one thread, {runs} runs per cell (ms per run; runs per second per core)");
    println!("| case | simulate with CSV + figure | no files, table kernels | no files, fused kernels | no files, two lanes | speed-up |");
    println!("|---|---|---|---|---|---|");
    for case in [Case::PlantOnly, Case::TwoStage, Case::Classical] {
        let mut cfg = Config::new(m, case);
        cfg.t_end = 15.0;
        let with_files = per_run(runs, || {
            let r = simulate(m, &cfg).unwrap();
            std::fs::write(dir.join("run.csv"), report::csv(m, &r)).unwrap();
            report::plot_run(m, &r, &dir.join("run.svg"), "bench").unwrap();
        });
        let table = per_run(runs, || {
            std::hint::black_box(simulate(m, &cfg).unwrap().summary);
        });
        cfg.fused = true;
        let fused = per_run(runs, || {
            std::hint::black_box(simulate(m, &cfg).unwrap().summary);
        });
        let lanes = lanes_per_run(m, &cfg, runs);
        let cell = |s: f64| format!("{:.1} ms ({:.1}/s)", 1e3 * s, 1.0 / s);
        println!(
            "| {} | {} | {} | {} | {} | {:.2}x |",
            case.number(),
            cell(with_files),
            cell(table),
            cell(fused),
            lanes.map_or("(no lane path)".into(), cell),
            with_files / lanes.unwrap_or(fused)
        );
    }
    println!();
    println!("Case 3 of the other models with fused kernels, RK4 dt = 1 ms, their scenario's length, no files");
    println!("| model | t_end | table kernels | fused kernels | two lanes | speed-up |");
    println!("|---|---|---|---|---|---|");
    for name in ["arm_servo", "arm_lagrange", "pendulum_motor"] {
        let m = feedlin::find(name).expect("bundled model");
        let mut cfg = Config::new(m, Case::TwoStage);
        let table = per_run(runs, || {
            std::hint::black_box(simulate(m, &cfg).unwrap().summary);
        });
        cfg.fused = true;
        let fused = per_run(runs, || {
            std::hint::black_box(simulate(m, &cfg).unwrap().summary);
        });
        let lanes = lanes_per_run(m, &cfg, runs);
        let cell = |s: f64| format!("{:.1} ms ({:.1}/s)", 1e3 * s, 1.0 / s);
        println!(
            "| {name} | {} s | {} | {} | {} | {:.2}x |",
            cfg.t_end,
            cell(table),
            cell(fused),
            lanes.map_or("(no lane path)".into(), cell),
            table / lanes.unwrap_or(fused)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
