//! Benchmark: generator wall time per bundled spec and operation counts before and after optimisation (a table on stdout).
//! Run with `cargo bench -p feedlin-codegen --bench generator` (symbolica runs on this one thread).

use std::time::Instant;

fn main() {
    let cas = feedlin_codegen::symbolic::cas::Cas::acquire().expect("symbolica lock");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    println!("{:<16} {:>12} {:>12}", "spec", "generate ms", "(best of 3)");
    let mut reports = vec![];
    for f in feedlin_codegen::spec_files(&dir).unwrap() {
        let text = std::fs::read_to_string(&f).unwrap();
        let name = format!("models/{}", f.file_name().unwrap().to_string_lossy());
        let mut best = f64::INFINITY;
        let mut last = None;
        for _ in 0..3 {
            let t = Instant::now();
            let g = feedlin_codegen::generate(&name, &text, &cas).unwrap_or_else(|e| panic!("{e}"));
            best = best.min(t.elapsed().as_secs_f64() * 1e3);
            last = Some(g);
        }
        println!(
            "{:<16} {:>12.1}",
            f.file_stem().unwrap().to_string_lossy(),
            best
        );
        reports.push(last.unwrap());
    }
    println!(
        "\n{:<16} {:<22} {:>10} {:>10} {:>7}",
        "spec", "function", "naive ops", "optimized", "ratio"
    );
    for g in &reports {
        for (n, b, a) in &g.report.ops {
            if [
                "law",
                "b_beta",
                "full_b_beta",
                "c1",
                "c2",
                "b_dot",
                "beta_dot",
                "full_b",
                "full_beta",
                "det_beta",
                "full_det_beta",
            ]
            .contains(&n.as_str())
            {
                println!(
                    "{:<16} {:<22} {:>10} {:>10} {:>7.1}",
                    g.name,
                    n,
                    b,
                    a,
                    *b as f64 / (*a).max(1) as f64
                );
            }
        }
    }
    // Per control step: the two-stage method evaluates the outer b and beta, the directional derivatives for u', x', the reference and its Jacobian, and the actuator linearisation; the classical one evaluates b_f and beta_f (LU solves not counted in either).
    println!(
        "\n{:<16} {:<44} {:>10} {:>10}",
        "spec", "per control step", "naive ops", "optimized"
    );
    for g in reports
        .iter()
        .filter(|g| g.report.ops.iter().any(|(n, _, _)| n == "full_b_beta"))
    {
        let sum = |names: &[&str]| {
            g.report
                .ops
                .iter()
                .filter(|(n, _, _)| names.contains(&n.as_str()))
                .fold((0, 0), |(b, a), (_, nb, na)| (b + nb, a + na))
        };
        let two = sum(&[
            "b_beta",
            "b_dot",
            "beta_dot",
            "xdot",
            "drive",
            "reference",
            "reference_jacobian",
            "act_b",
            "act_beta",
        ]);
        let classical = sum(&["full_b_beta"]);
        println!(
            "{:<16} {:<44} {:>10} {:>10}",
            g.name, "two-stage (outer + u' + reference + inner)", two.0, two.1
        );
        println!(
            "{:<16} {:<44} {:>10} {:>10}",
            g.name, "classical (full_b_beta)", classical.0, classical.1
        );
    }
}
