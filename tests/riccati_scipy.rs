//! Cross-checks `feedlin::control::riccati::care` against SciPy's `solve_continuous_are` on seeded random, integrator-chain and badly scaled problems (three seeds of 101), and on lightly damped modes that Q does not see, and checks feedlin's own solutions when SciPy is absent.
//!
//! Every problem is stabilisable and detectable (random B and C are controllable and observable
//! with probability one; the chains are by construction), so a stabilising solution exists and
//! feedlin must return it. SciPy runs only where `python3 -c "import scipy"` works; the matrices
//! go to it as JSON on stdin and its solutions come back as JSON on stdout.

use feedlin::control::riccati::care;
use nalgebra::DMatrix;
use std::io::Write;
use std::process::{Command, Stdio};

/// feedlin and SciPy must agree to this relative Frobenius difference. Both are backward
/// stable, so they differ by about eps times the problem's condition number: measured median
/// 8e-14, worst 3e-9 (a cheap-control problem, Q x 1e6, where Newton steps on SciPy's own
/// answer move it by as much), so 1e-8 leaves room for another LAPACK without hiding a bug.
const AGREEMENT: f64 = 1e-8;

/// Residual of the returned solution relative to the problem's scale; measured worst 1e-16
/// (after Newton refinement), so 1e-14 flags any solution that is not backward stable.
const RESIDUAL: f64 = 1e-14;

struct Problem {
    name: String,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
}

/// Deterministic numbers: a 64-bit LCG (Knuth's MMIX constants) with Box-Muller on top.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        // (0, 1]: the logarithm below must not see zero.
        ((self.0 >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    fn matrix(&mut self, rows: usize, cols: usize) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| self.normal())
    }
}

/// A random n-state problem: A = randn / sqrt(n) has eigenvalues spread over the unit disc, so
/// about half its modes are unstable; Q = C'C has rank p < n in general.
fn random_problem(rng: &mut Rng, n: usize, m: usize, p: usize) -> Problem {
    let a = rng.matrix(n, n) / (n as f64).sqrt();
    let b = rng.matrix(n, m);
    let c = rng.matrix(p, n);
    let l = rng.matrix(m, m);
    Problem {
        name: format!("random n={n} m={m} p={p}"),
        a,
        b,
        q: c.transpose() * c,
        r: &l * l.transpose() + DMatrix::identity(m, m) * 0.5,
    }
}

/// The Brunovsky chain x_1' = x_2, ..., x_r' = u, the form every feedback-linearised channel
/// takes; its Hamiltonian has all eigenvalues on a circle, which defeats naive eigenvector methods.
fn chain_problem(r: usize, full_q: bool) -> Problem {
    let a = DMatrix::from_fn(r, r, |i, j| if j == i + 1 { 1.0 } else { 0.0 });
    let b = DMatrix::from_fn(r, 1, |i, _| if i + 1 == r { 1.0 } else { 0.0 });
    let (q, weight) = if full_q {
        (DMatrix::identity(r, r), 1e-2)
    } else {
        (
            DMatrix::from_fn(r, r, |i, j| if i == 0 && j == 0 { 1.0 } else { 0.0 }),
            1.0,
        )
    };
    Problem {
        name: format!("chain r={r} full_q={full_q}"),
        a,
        b,
        q,
        r: DMatrix::from_element(1, 1, weight),
    }
}

/// Lightly damped modes on the imaginary axis's doorstep that Q does not see: in coordinates z = U'x (U a random orthogonal
/// matrix) A = [L, M; 0, A22] with L = diag of `blocks` rotations [s d, w; -w, s d] (w = 1, s = -1 stable or +1 unstable), so
/// span of the first 2 blocks coordinates is A-invariant and C = [0, C2] U' leaves it unobserved. The Hamiltonian keeps the
/// eigenvalues +-d +-i w: a stabilising solution exists for every d > 0 (an unstable light mode is controllable through the
/// random B, its mirror image is stable), and it is computable as long as d is above rounding of ||H||.
fn near_axis_problem(rng: &mut Rng, n: usize, blocks: usize, d: f64, unstable: bool) -> Problem {
    let k = 2 * blocks;
    let mut a = rng.matrix(n, n) / (n as f64).sqrt();
    for i in k..n {
        for j in 0..k {
            a[(i, j)] = 0.0;
        }
    }
    for b in 0..blocks {
        let (i, sign) = (2 * b, if unstable && b == 0 { 1.0 } else { -1.0 });
        for j in 0..k {
            a[(i, j)] = 0.0;
            a[(i + 1, j)] = 0.0;
        }
        a[(i, i)] = sign * d;
        a[(i + 1, i + 1)] = sign * d;
        a[(i, i + 1)] = 1.0 + b as f64;
        a[(i + 1, i)] = -(1.0 + b as f64);
    }
    let u = rng.matrix(n, n).qr().q();
    let m = 2.min(n);
    let b = rng.matrix(n, m);
    let mut c = rng.matrix(2, n);
    for i in 0..2 {
        for j in 0..k {
            c[(i, j)] = 0.0;
        }
    }
    let c = c * u.transpose();
    Problem {
        name: format!("near axis n={n} blocks={blocks} d={d:e} unstable={unstable}"),
        a: &u * a * u.transpose(),
        b: &u * b,
        q: c.transpose() * c,
        r: DMatrix::identity(m, m),
    }
}

/// 16 problems with Hamiltonian eigenvalues +-d +-i w, d = 1e-5 and 1e-7 (||H|| is about 10): the earlier axis band,
/// sqrt(eps) ||H|| = 1.5e-7, refused every d = 1e-7 one.
fn near_axis_problems() -> Vec<Problem> {
    let mut rng = Rng(0xa815);
    let mut out = Vec::new();
    for d in [1e-5, 1e-7] {
        for (n, blocks) in [(4, 1), (8, 2)] {
            for unstable in [false, true] {
                for _ in 0..2 {
                    out.push(near_axis_problem(&mut rng, n, blocks, d, unstable));
                }
            }
        }
    }
    out
}

/// The seeds of the benchmark: the first one is the original 101 problems'; 35 is the first of 400 small seeds (0..400, each
/// 101 problems) on which care refused a problem SciPy solves (nalgebra's QR iteration gave up on the Hamiltonian's eigenvalues).
const SEEDS: [u64; 3] = [0x5eed_2024, 0x5eed_2025, 35];

/// The benchmark: 101 problems for each of the three seeds.
fn problems() -> Vec<Problem> {
    SEEDS
        .iter()
        .flat_map(|&seed| {
            problems_seeded(seed).into_iter().map(move |mut p| {
                p.name = format!("seed {seed:#x}: {}", p.name);
                p
            })
        })
        .collect()
}

/// 101 problems: three random ones for each n in 2..=20, twenty integrator chains, and 24 with
/// Q or R scaled by 1e6 or 1e-4 (weights in mixed units).
fn problems_seeded(seed: u64) -> Vec<Problem> {
    let mut rng = Rng(seed);
    let mut out = Vec::new();
    for n in 2..=20 {
        for k in 0..3 {
            let m = (2 + k).min(n);
            let p = (2 + (n + k) % 3).min(n);
            out.push(random_problem(&mut rng, n, m, p));
        }
    }
    for r in 1..=10 {
        out.push(chain_problem(r, false));
        out.push(chain_problem(r, true));
    }
    let mut bases: Vec<Problem> = [3, 6, 9, 12, 15]
        .iter()
        .map(|&n| random_problem(&mut rng, n, n.div_ceil(2), n))
        .collect();
    bases.push(chain_problem(5, false));
    for base in &bases {
        for (on_q, factor) in [(true, 1e6), (true, 1e-4), (false, 1e6), (false, 1e-4)] {
            let (q, r) = if on_q {
                (&base.q * factor, base.r.clone())
            } else {
                (base.q.clone(), &base.r * factor)
            };
            out.push(Problem {
                name: format!(
                    "{} with {} x {factor:e}",
                    base.name,
                    if on_q { "Q" } else { "R" }
                ),
                a: base.a.clone(),
                b: base.b.clone(),
                q,
                r,
            });
        }
    }
    out
}

fn rows(m: &DMatrix<f64>) -> serde_json::Value {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect::<Vec<f64>>())
        .collect()
}

fn from_rows(v: &serde_json::Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).expect("rows of numbers");
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// Reads a JSON list of {a, b, q, r} and writes, for each, SciPy's solution when it returned
/// one whose closed loop is Hurwitz, or null with the reason.
const SCIPY_SCRIPT: &str = r#"
import json, sys
import numpy as np
from scipy.linalg import solve_continuous_are
out = []
for p in json.load(sys.stdin):
    a, b, q, r = (np.array(p[k], dtype=float) for k in "abqr")
    try:
        x = solve_continuous_are(a, b, q, r)
    except Exception as e:
        out.append({"x": None, "why": str(e)})
        continue
    closed = a - b @ np.linalg.solve(r, b.T @ x)
    if np.all(np.isfinite(x)) and np.max(np.linalg.eigvals(closed).real) < 0:
        out.append({"x": x.tolist(), "why": None})
    else:
        out.append({"x": None, "why": "not stabilising"})
json.dump(out, sys.stdout)
"#;

fn scipy_importable() -> bool {
    Command::new("python3")
        .args(["-c", "import scipy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// SciPy's stabilising solutions, None where it gave none.
fn scipy_solutions(problems: &[Problem]) -> Vec<Option<DMatrix<f64>>> {
    let input: serde_json::Value = problems
        .iter()
        .map(|p| {
            serde_json::json!({"a": rows(&p.a), "b": rows(&p.b), "q": rows(&p.q), "r": rows(&p.r)})
        })
        .collect();
    let mut child = Command::new("python3")
        .args(["-c", SCIPY_SCRIPT])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 starts");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "scipy script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let answers: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(answers.len(), problems.len());
    answers
        .iter()
        .zip(problems)
        .map(|(v, p)| {
            if v["x"].is_null() {
                eprintln!(
                    "scipy gave no stabilising solution for {}: {}",
                    p.name, v["why"]
                );
                None
            } else {
                Some(from_rows(&v["x"]))
            }
        })
        .collect()
}

fn spectral_abscissa(m: &DMatrix<f64>) -> f64 {
    let schur = nalgebra::linalg::Schur::try_new(m.clone(), f64::EPSILON, 100_000)
        .expect("closed-loop eigenvalues converge");
    schur
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// ||A'X + XA - XGX + Q||_F relative to the problem's scale, 2 ||A|| ||X|| + ||G|| ||X||^2 + ||Q||
/// (Frobenius norms), computed here rather than trusting the solver's own figure.
fn scaled_residual(p: &Problem, x: &DMatrix<f64>) -> f64 {
    let g = &p.b * p.r.clone().cholesky().unwrap().solve(&p.b.transpose());
    let ax = p.a.transpose() * x;
    let res = &ax + ax.transpose() - x * &g * x + &p.q;
    let xn = x.norm();
    res.norm() / (2.0 * p.a.norm() * xn + g.norm() * xn * xn + p.q.norm())
}

fn closed_loop(p: &Problem, x: &DMatrix<f64>) -> DMatrix<f64> {
    &p.a - &p.b
        * p.r
            .clone()
            .cholesky()
            .unwrap()
            .solve(&(p.b.transpose() * x))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The checks that need no reference: every problem answered, symmetric, small residual,
/// Hurwitz closed loop.
fn check_own_solutions(problems: &[Problem]) {
    let mut failures = Vec::new();
    let mut residuals = Vec::new();
    for p in problems {
        match care(&p.a, &p.b, &p.q, &p.r) {
            Ok(sol) => {
                let x = &sol.x;
                let res = scaled_residual(p, x);
                let abscissa = spectral_abscissa(&closed_loop(p, x));
                let asym = (x - x.transpose()).norm() / x.norm();
                if res > RESIDUAL || abscissa >= 0.0 || asym > 1e-14 {
                    failures.push(format!(
                        "{}: residual {res:e}, closed-loop abscissa {abscissa:e}, asymmetry {asym:e}",
                        p.name
                    ));
                }
                residuals.push(res);
            }
            Err(e) => {
                failures.push(format!("{}: refused: {e}", p.name));
            }
        }
    }
    let worst = residuals.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "feedlin: {} of {} problems answered; scaled residual median {:.1e}, worst {worst:.1e}",
        residuals.len(),
        problems.len(),
        median(&mut residuals)
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_problem_gets_a_stabilising_solution_with_rounding_level_residual() {
    check_own_solutions(&problems());
}

#[test]
fn care_answers_every_problem_scipy_solves_and_agrees_to_1e8() {
    let problems = problems();
    if !scipy_importable() {
        eprintln!("skipped the SciPy comparison: python3 cannot import scipy (pip install scipy); checking feedlin's own solutions only");
        check_own_solutions(&problems);
        return;
    }
    let reference = scipy_solutions(&problems);
    let mut failures = Vec::new();
    let mut diffs = Vec::new();
    let mut worst = (0.0, "");
    let mut worst_own: f64 = 0.0;
    for ((p, want), got) in problems.iter().zip(&reference).zip(care_answers(&problems)) {
        let Some(want) = want else { continue };
        match got {
            Err(e) => failures.push(format!("{}: scipy solves it, care refused: {e}", p.name)),
            Ok(x) => {
                let diff = (&x - want).norm() / want.norm();
                // SciPy's answer is not refined: where one Newton step on it (computed here, independently of care) moves it
                // by more than AGREEMENT, SciPy's own error is the limit of the comparison.
                let own = scipy_error(p, want);
                let tol = AGREEMENT + 4.0 * own;
                if diff.is_nan() || diff > tol {
                    failures.push(format!(
                        "{}: relative difference {diff:e} (tolerance {tol:e}; scipy's Newton correction {own:e})",
                        p.name
                    ));
                }
                worst_own = worst_own.max(own);
                if diff > worst.0 {
                    worst = (diff, p.name.as_str());
                }
                diffs.push(diff);
            }
        }
    }
    let solved = reference.iter().filter(|x| x.is_some()).count();
    eprintln!(
        "scipy solved {solved} of {} problems; care answered {} of them: relative difference median {:.1e}, worst {:.1e} ({}); largest Newton correction of scipy's answer {worst_own:.1e}",
        problems.len(),
        diffs.len(),
        median(&mut diffs),
        worst.0,
        worst.1
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// ||D|| / ||X||, D the Newton correction of X: (A - GX)'D + D(A - GX) = -Res(X), solved here through the Kronecker form
/// (every benchmark problem has n <= 20): to first order the forward error of X.
fn scipy_error(p: &Problem, x: &DMatrix<f64>) -> f64 {
    let n = p.a.nrows();
    let g = &p.b * p.r.clone().cholesky().unwrap().solve(&p.b.transpose());
    let ax = p.a.transpose() * x;
    let res = &ax + ax.transpose() - x * &g * x + &p.q;
    let ft = (&p.a - &g * x).transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    let op = eye.kronecker(&ft) + ft.kronecker(&eye);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-res).as_slice());
    match op.lu().solve(&rhs) {
        Some(d) => d.norm() / x.norm(),
        None => f64::INFINITY,
    }
}

/// care's answers, or its refusals as text, so the comparison can report every problem at once.
fn care_answers(problems: &[Problem]) -> Vec<Result<DMatrix<f64>, String>> {
    problems
        .iter()
        .map(|p| {
            care(&p.a, &p.b, &p.q, &p.r)
                .map(|s| s.x)
                .map_err(|e| e.to_string())
        })
        .collect()
}

#[test]
fn scaling_q_and_r_by_one_factor_scales_x_by_it() {
    // Q -> cQ, R -> cR multiplies the cost by c, so X -> cX exactly; a solver whose tolerances
    // depend on the weights' units breaks this first.
    let mut rng = Rng(0xca1e);
    for n in [2, 5, 9, 14, 20] {
        let p = random_problem(&mut rng, n, n.div_ceil(2), n.div_ceil(2));
        let x = care(&p.a, &p.b, &p.q, &p.r).unwrap().x;
        for c in [1e-8, 1e-4, 1e6, 1e10] {
            let xc = care(&p.a, &p.b, &(&p.q * c), &(&p.r * c))
                .unwrap_or_else(|e| panic!("n={n} c={c:e}: {e}"))
                .x;
            let diff = (&xc / c - &x).norm() / x.norm();
            assert!(diff < 1e-10, "n={n} c={c:e}: relative difference {diff:e}");
        }
    }
}

#[test]
fn diagonal_change_of_state_units_transforms_x_by_congruence() {
    // x = T z with T diagonal (states in other units): A_z = T^-1 A T, B_z = T^-1 B, Q_z = T Q T,
    // and X_z = T X T. Entries of T spread over 1e-3..1e3 make the Hamiltonian badly balanced.
    let mut rng = Rng(0xd1a9);
    for n in [3, 6, 12] {
        let p = random_problem(&mut rng, n, 1, 2);
        let t: Vec<f64> = (0..n)
            .map(|i| 10f64.powf(-3.0 + 6.0 * i as f64 / (n - 1) as f64))
            .collect();
        let tm = DMatrix::from_fn(n, n, |i, j| if i == j { t[i] } else { 0.0 });
        let tinv = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 / t[i] } else { 0.0 });
        let x = care(&p.a, &p.b, &p.q, &p.r).unwrap().x;
        let z = Problem {
            name: format!("{} in other units", p.name),
            a: &tinv * &p.a * &tm,
            b: &tinv * &p.b,
            q: &tm * &p.q * &tm,
            r: p.r.clone(),
        };
        let xz = care(&z.a, &z.b, &z.q, &z.r)
            .unwrap_or_else(|e| panic!("{}: {e}", z.name))
            .x;
        assert!(scaled_residual(&z, &xz) < RESIDUAL, "{}", z.name);
        let back = &tinv * xz * &tinv;
        let diff = (&back - &x).norm() / x.norm();
        assert!(diff < 1e-9, "{}: relative difference {diff:e}", z.name);
    }
}

#[test]
fn light_modes_that_q_does_not_see_are_solved_and_agree_with_scipy() {
    let problems = near_axis_problems();
    let reference = if scipy_importable() {
        scipy_solutions(&problems)
    } else {
        eprintln!("SciPy comparison skipped (python3 cannot import scipy): checking residual and closed loop only");
        vec![None; problems.len()]
    };
    let mut failures = Vec::new();
    for (p, want) in problems.iter().zip(&reference) {
        match care(&p.a, &p.b, &p.q, &p.r) {
            Err(e) => failures.push(format!("{}: refused: {e}", p.name)),
            Ok(sol) => {
                let res = scaled_residual(p, &sol.x);
                let abscissa = spectral_abscissa(&closed_loop(p, &sol.x));
                if res > RESIDUAL || abscissa >= 0.0 {
                    failures.push(format!(
                        "{}: residual {res:e}, closed-loop abscissa {abscissa:e}",
                        p.name
                    ));
                }
                if let Some(want) = want {
                    let diff = (&sol.x - want).norm() / want.norm();
                    let tol = AGREEMENT + 4.0 * scipy_error(p, want);
                    if diff.is_nan() || diff > tol {
                        failures.push(format!(
                            "{}: relative difference {diff:e} (tolerance {tol:e})",
                            p.name
                        ));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
