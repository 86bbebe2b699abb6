//! Scale of the mechanics front end (issue 34): the n-link pendulum on a cart generates in seconds where it took minutes, the shared
//! tape that made the zero-dynamics search affordable gives the tree walks' numbers bit for bit, and a spec over the work budget is told
//! which stage, which entry and how large the expressions grew.

use feedlin_codegen::expr::tape::Tape;
use feedlin_codegen::symbolic::cas::Cas;
use feedlin_codegen::{equations_of_motion, generate};

/// The n-link pendulum on a cart with T written from the point masses' velocity components (tools/pendulum_cart.py N components).
fn pendulum_on_cart(n: usize) -> String {
    let mut s = String::from("[parameters]\nm0 = 1.0\ng = 9.81\n");
    for i in 1..=n {
        s += &format!(
            "m{i} = {:.2}\nl{i} = {:.2}\n",
            0.1 + 0.01 * i as f64,
            0.2 + 0.01 * i as f64
        );
    }
    s += "\n[coordinates]\nq0 = \"cart position\"\n";
    for i in 1..=n {
        s += &format!("q{i} = \"link {i} angle from upright\"\n");
    }
    s += "\n[velocities]\n";
    for i in 0..=n {
        s += &format!("q{i} = \"u{i}\"\n");
    }
    s += "\n[inputs]\nF = \"force on the cart\"\n\n[definitions]\n";
    let (mut kin, mut pot) = (vec!["m0*u0^2/2".to_string()], vec![]);
    for i in 1..=n {
        let (px, py) = if i > 1 {
            (format!("vx{}", i - 1), format!("vy{} ", i - 1))
        } else {
            ("u0".into(), String::new())
        };
        s += &format!(
            "vx{i} = \"{px} - l{i}*cos(q{i})*u{i}\"\nvy{i} = \"{py}- l{i}*sin(q{i})*u{i}\"\n"
        );
        let y = if i > 1 {
            format!("y{} + ", i - 1)
        } else {
            String::new()
        };
        s += &format!("y{i} = \"{y}l{i}*cos(q{i})\"\n");
        kin.push(format!("m{i}*(vx{i}^2 + vy{i}^2)/2"));
        pot.push(format!("m{i}*y{i}"));
    }
    s += &format!(
        "\n[lagrangian]\nkinetic = \"{}\"\npotential = \"g*({})\"\n",
        kin.join(" + "),
        pot.join(" + ")
    );
    s + "\n[forces]\nq0 = \"F\"\n\n[outputs]\nx = \"q0\"\n"
}

#[test]
fn the_sixteen_link_pendulum_on_a_cart_generates_with_its_zero_dynamics_analysed() {
    // Before issue 34's fixes this did not finish in 100 s of CPU (the zero-dynamics search re-walked every W (Q - h) row per Jacobian
    // entry, and every derivation context formed n^4 / 2 terms of dW/dq); now about 5 s. Its time is a benchmark's business
    // (tools/mechanics_benchmark.py), not this test's: here the generation must complete, within the work budget, with its verdict.
    let cas = Cas::acquire().unwrap();
    let t = std::time::Instant::now();
    let g = generate("cart16.toml", &pendulum_on_cart(16), &cas).unwrap_or_else(|e| panic!("{e}"));
    let took = t.elapsed().as_secs_f64();
    let j = g.report.json();
    assert!(
        j["mechanics"]["coordinates"]
            .as_array()
            .is_some_and(|c| c.len() == 17),
        "the report has the 17 coordinates"
    );
    assert_eq!(
        j["plant"]["zero_dynamics_dim"],
        serde_json::json!(32),
        "the zero dynamics were analysed"
    );
    assert!(
        !j["plant"]["zero_dynamics"].is_null(),
        "the zero-dynamics verdict is in the report"
    );
    eprintln!("16-link pendulum on a cart: {took:.2} s wall");
}

#[test]
fn the_tape_gives_the_tree_walks_values_and_partials_bit_for_bit() {
    // The 4-link cart's velocity rows are written over an implicit W = M^-1: the tape must evaluate W from the same Cholesky factor
    // and its tangent -W M' W exactly as Expr::eval_tangent does.
    let cas = Cas::acquire().unwrap();
    let plant = equations_of_motion("cart4.toml", &pendulum_on_cart(4), &cas)
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        plant.w().is_some(),
        "five coordinates are written over the implicit inverse"
    );
    let m = &plant.model;
    let rows: Vec<_> = m.dynamics.iter().map(|d| d.expr.clone()).collect();
    let mut tape = Tape::default();
    let roots: Vec<usize> = rows.iter().map(|e| tape.push(e)).collect();
    assert!(
        tape.len() < rows.iter().map(|e| e.node_count()).sum::<usize>() / 2,
        "shared subtrees are one node"
    );
    let mut rng = feedlin_model::Rng(0x7A9E);
    for _ in 0..5 {
        let mut vals: Vec<f64> = m.syms.iter().map(|s| s.default).collect();
        for &k in &m.states {
            vals[k.index()] = 4.0 * rng.uniform() - 2.0;
        }
        let at = tape.eval(&vals, Some(&m.states), plant.w());
        for (e, &r) in rows.iter().zip(&roots) {
            let node = tape.root(r);
            assert_eq!(at.value[node].to_bits(), e.eval(&vals, plant.w()).to_bits());
            for (j, &k) in m.states.iter().enumerate() {
                let mut dv = vec![0.0; vals.len()];
                dv[k.index()] = 1.0;
                let (_, d) = e.eval_tangent(&vals, &dv, plant.w());
                assert_eq!(
                    at.partial(node, j).to_bits(),
                    d.to_bits(),
                    "d/d{} of {}",
                    m.sym_name(k),
                    e.node_count()
                );
            }
        }
    }
}

#[test]
fn a_spec_over_the_work_budget_is_told_the_stage_the_entry_and_what_grew() {
    // x_i' = x_{i+1} + k sin(x1 ... x_i) cos(x_i): every Lie derivative of y = x1 multiplies the size of the last.
    let n = 10;
    let mut s = String::from("[parameters]\nk = 0.5\n\n[states]\n");
    for i in 1..=n {
        s += &format!("x{i} = \"state {i}\"\n");
    }
    s += "\n[inputs]\nu = \"input\"\n\n[dynamics]\n";
    for i in 1..n {
        let p: Vec<String> = (1..=i).map(|j| format!("x{j}")).collect();
        s += &format!("x{i} = \"x{} + k*sin({})*cos(x{i})\"\n", i + 1, p.join("*"));
    }
    s += &format!("x{n} = \"u\"\n\n[outputs]\ny = \"x1\"\n");
    let cas = Cas::acquire().unwrap();
    let err = generate("grow.toml", &s, &cas)
        .err()
        .expect("over the budget")
        .to_string();
    assert!(err.contains("exceeds the work budget"), "{err}");
    assert!(
        err.contains("grow.toml:") && err.contains("y = \"x1\""),
        "the entry is located: {err}"
    );
    // The extension stage probes the relative degrees first, and that is where the Lie derivatives outgrow the budget.
    assert!(
        err.contains("while extending the plant"),
        "the stage is named: {err}"
    );
    assert!(
        err.contains("the largest single expression"),
        "what grew is said: {err}"
    );
}
