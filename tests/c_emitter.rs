//! The C99 output of every bundled model (`feedlin-codegen emit --lang c`) compiles with the system C compiler under
//! `-Wall -Wextra -Werror -std=c99 -pedantic` and computes what the Rust laws compute: every table function at random states through
//! `NAME_call`, to 1e-14 (f64: the same unrolled solves and lane sine and cosine as the Rust output) and within single precision (f32),
//! with the same refusals; the report text, the zero dynamics and the two-stage functions beside the table likewise.

use feedlin::verify::{Rng, Sample};
use feedlin::{Args, MODELS};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

const FLAGS: &[&str] = &[
    "-Wall",
    "-Wextra",
    "-Werror",
    "-std=c99",
    "-pedantic",
    "-O2",
];

fn cc() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

/// Emits every bundled model's C files into a fresh folder.
fn emit(float: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("feedlin-c-{float}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let codegen = Path::new(env!("CARGO_BIN_EXE_feedlin")).with_file_name("feedlin-codegen");
    let specs: Vec<PathBuf> = MODELS
        .iter()
        .map(|m| root.join("models").join(format!("{}.toml", m.info().name)))
        .collect();
    let out = Command::new(&codegen)
        .current_dir(root)
        .arg("emit")
        .args(&specs)
        .args(["--lang", "c", "--float", float, "--out-dir"])
        .arg(&dir)
        .output()
        .expect("feedlin-codegen runs (cargo test --workspace builds it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

/// A driver that reads argument vectors from stdin and prints each table function's return code and outputs.
fn driver(name: &str, ft: &str) -> String {
    let fmt = if ft == "float" { "%f" } else { "%lf" };
    format!(
        "#include <stdio.h>\n#include \"{name}.h\"\n\
         static int rd({ft} *a, int n) {{ int i; for (i = 0; i < n; i++) if (scanf(\"{fmt}\", &a[i]) != 1) return 0; return 1; }}\n\
         int main(void) {{\n  {ft} x[{name}_NX + 1], xa[{name}_NA + 1], u[{name}_NU + {name}_NUA + 1], xdot[{name}_NX + 1], v[{name}_NU + {name}_NUA + 1], out[512];\n\
           {name}_params p; {ft} *pv = ({ft} *)&p; int fn, i;\n\
           while (scanf(\"%d\", &fn) == 1) {{\n\
             int nu = {name}_NU > {name}_NUA ? {name}_NU : {name}_NUA, rc;\n\
             if (!rd(x, {name}_NX) || !rd(xa, {name}_NA) || !rd(u, {name}_NU) || !rd(xdot, {name}_NX) || !rd(v, nu) || !rd(pv, {name}_NP)) return 1;\n\
             rc = {name}_call(fn, x, xa, u, xdot, v, &p, out);\n\
             printf(\"%d\", rc);\n\
             for (i = 0; i < {name}_fn_len(fn); i++) printf(\" %.17g\", (double)out[i]);\n\
             printf(\"\\n\");\n\
           }}\n  return 0;\n}}\n"
    )
}

fn compile(dir: &Path, name: &str, ft: &str) -> PathBuf {
    let drv = dir.join(format!("{name}_driver.c"));
    std::fs::write(&drv, driver(name, ft)).unwrap();
    let exe = dir.join(format!("{name}_driver"));
    let out = Command::new(cc())
        .args(FLAGS)
        .arg(&drv)
        .arg(dir.join(format!("{name}.c")))
        .arg("-I")
        .arg(dir)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("a C compiler (cc)");
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Runs the driver over the samples; per call its return code and outputs.
fn run_c(exe: &Path, calls: &[(usize, Sample)]) -> Vec<(i32, Vec<f64>)> {
    let mut input = String::new();
    for (f, s) in calls {
        let _ = write!(input, "{f}");
        for v in
            s.x.iter()
                .chain(&s.xa)
                .chain(&s.u)
                .chain(&s.xdot)
                .chain(&s.v)
                .chain(&s.p)
        {
            let _ = write!(input, " {v:e}");
        }
        input.push('\n');
    }
    let mut child = Command::new(exe)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Written from a thread: the driver's output can fill the pipe before it has read all of its input.
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        use std::io::Write;
        stdin.write_all(input.as_bytes()).unwrap();
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let rc = it.next().unwrap().parse().unwrap();
            (rc, it.map(|v| v.parse().unwrap()).collect())
        })
        .collect()
}

/// Compares every table function of every model, C against Rust; returns the worst relative difference of the Ok results.
fn compare(float: &str, tol: f64) -> f64 {
    let dir = emit(float);
    let ft = if float == "f32" { "float" } else { "double" };
    let mut rng = Rng(0x0C0D_EC99);
    let mut worst = 0.0f64;
    for m in MODELS {
        let info = m.info();
        let exe = compile(&dir, info.name, ft);
        let mut calls = vec![];
        for _ in 0..40 {
            let s = Sample::random(*m, &mut rng);
            for f in 0..info.functions.len() {
                calls.push((f, s.clone()));
            }
        }
        let c = run_c(&exe, &calls);
        assert_eq!(c.len(), calls.len(), "{}: one line per call", info.name);
        for ((f, s), (rc, cv)) in calls.iter().zip(&c) {
            let fi = &info.functions[*f];
            let mut out = vec![0.0; fi.rows * fi.cols];
            let a = Args {
                x: &s.x,
                xa: &s.xa,
                u: &s.u,
                xdot: &s.xdot,
                v: &s.v,
                p: &s.p,
            };
            let rust = m.call(*f, &a, &mut out);
            match rust {
                Err(e) => assert_ne!(
                    *rc, 0,
                    "{} {}: Rust refuses ({e}), C answers {cv:?}",
                    info.name, fi.name
                ),
                Ok(()) if *rc != 0 => {
                    // f32 may refuse a little earlier than f64: its tolerance is scaled to its epsilon.
                    assert_eq!(
                        float, "f32",
                        "{} {}: C refuses ({rc}), Rust answers {out:?}",
                        info.name, fi.name
                    );
                }
                Ok(()) if float == "f32" && fi.name.ends_with("singularity_margin") => {
                    // The pivot ratio depends on which pivots partial pivoting picks, and f32 rounding can pick others among near-equal candidates.
                    assert!(
                        (0.0..=1.0).contains(&cv[0]),
                        "{} {}: margin {cv:?}",
                        info.name,
                        fi.name
                    );
                }
                Ok(()) => {
                    let scale = out.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                    for (r, c) in out.iter().zip(cv) {
                        let d = (r - c).abs() / scale.max(f64::MIN_POSITIVE);
                        assert!(
                            d <= tol,
                            "{} {}: Rust {r} C {c} (relative {d:e})",
                            info.name,
                            fi.name
                        );
                        worst = worst.max(d);
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    worst
}

#[test]
fn c99_output_of_every_model_compiles_with_werror_and_equals_the_rust_laws_to_1e_14() {
    let worst = compare("f64", 1e-14);
    println!("worst relative difference C f64 vs Rust: {worst:e}");
    // On x86-64 neither compiler contracts a*b+c (no FMA in the baseline target, and -std=c99 turns contraction off): the same operations
    // in the same order (the unrolled solves, the lane sine and cosine) give the same bits. The generic C LU and libm's sin and cos differed by 5.8e-15.
    if cfg!(target_arch = "x86_64") {
        assert_eq!(worst, 0.0, "C f64 and Rust differ in some bit");
    }
}

#[test]
fn c99_f32_output_compiles_and_agrees_with_the_f64_laws_within_single_precision() {
    // f32 rounding grows with beta's condition number; measured worst 1.2e-5 relative to the output's size at these states.
    let worst = compare("f32", 1e-4);
    println!("worst relative difference C f32 vs Rust f64: {worst:e}");
}

#[test]
fn singularity_margins_are_numbers_in_zero_one_at_subnormal_states_in_rust_and_c() {
    // A state at 1e-310 makes a row of beta subnormal: its reciprocal overflows in the row equilibration, and the pivot ratio was
    // NaN while the function returned OK (ball_beam at dtheta = 1e-310, maglev, quadrotor, the tri-rotor's full system).
    let dir = emit("f64");
    let mut rng = Rng(0x5B_0310);
    for m in MODELS {
        let info = m.info();
        let margins: Vec<usize> = (0..info.functions.len())
            .filter(|&f| info.functions[f].name.ends_with("singularity_margin"))
            .collect();
        if margins.is_empty() {
            continue;
        }
        let exe = compile(&dir, info.name, "double");
        let mut calls = vec![];
        for k in 0..info.state_names.len() + info.actuator_state_names.len() {
            let mut s = Sample::random(*m, &mut rng);
            let nx = s.x.len();
            if k < nx {
                s.x[k] = 1e-310;
            } else {
                s.xa[k - nx] = 1e-310;
            }
            for &f in &margins {
                calls.push((f, s.clone()));
            }
        }
        let c = run_c(&exe, &calls);
        for ((f, s), (rc, cv)) in calls.iter().zip(&c) {
            let name = &info.functions[*f].name;
            let a = Args {
                x: &s.x,
                xa: &s.xa,
                u: &s.u,
                xdot: &s.xdot,
                v: &s.v,
                p: &s.p,
            };
            let mut out = [f64::NAN];
            if m.call(*f, &a, &mut out).is_ok() {
                assert!(
                    (0.0..=1.0).contains(&out[0]),
                    "{} {name} (Rust) at {:?} {:?}: {}",
                    info.name,
                    s.x,
                    s.xa,
                    out[0]
                );
            }
            if *rc == 0 {
                assert!(
                    (0.0..=1.0).contains(&cv[0]),
                    "{} {name} (C) at {:?} {:?}: {cv:?}",
                    info.name,
                    s.x,
                    s.xa
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A driver printing `NAME_report_text()` (argument `report`), or for each state read from stdin (x, then the parameters) the code of
/// `NAME_zero_dynamics` and eta' (models whose header has it), after a first line with the coordinates.
fn extras_driver(dir: &Path, name: &str) -> PathBuf {
    let src = format!(
        "#include <stdio.h>\n#include <string.h>\n#include \"{name}.h\"\n\
         int main(int argc, char **argv) {{\n\
           if (argc > 1 && strcmp(argv[1], \"report\") == 0) {{ fputs({name}_report_text(), stdout); return 0; }}\n\
         #ifdef {name}_NZ\n\
           {{ double x[{name}_NX], out[{name}_NZ]; {name}_params p; double *pv = (double *)&p; int i, rc;\n\
             printf(\"coords\");\n\
             for (i = 0; i < {name}_NZ; i++) printf(\" %s\", {name}_zero_dynamics_coordinates[i]);\n\
             printf(\"\\n\");\n\
             for (;;) {{\n\
               for (i = 0; i < {name}_NX; i++) if (scanf(\"%lf\", &x[i]) != 1) return 0;\n\
               for (i = 0; i < {name}_NP; i++) if (scanf(\"%lf\", &pv[i]) != 1) return 1;\n\
               rc = {name}_zero_dynamics(x, &p, out);\n\
               printf(\"%d\", rc);\n\
               for (i = 0; i < {name}_NZ; i++) printf(\" %.17g\", out[i]);\n\
               printf(\"\\n\");\n\
             }}\n\
           }}\n\
         #else\n\
           printf(\"none\\n\");\n\
           return 0;\n\
         #endif\n\
         }}\n"
    );
    let drv = dir.join(format!("{name}_extras.c"));
    std::fs::write(&drv, src).unwrap();
    let exe = dir.join(format!("{name}_extras"));
    let out = Command::new(cc())
        .args(FLAGS)
        .arg(&drv)
        .arg(dir.join(format!("{name}.c")))
        .arg("-I")
        .arg(dir)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("a C compiler (cc)");
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

#[test]
fn c_report_text_is_the_rust_modules_and_c_zero_dynamics_are_the_rust_definition_to_1e_14() {
    let dir = emit("f64");
    let mut rng = Rng(0x2E_D0);
    let mut with_zd = 0;
    for m in MODELS {
        let info = m.info();
        let exe = extras_driver(&dir, info.name);
        let report = Command::new(&exe).arg("report").output().unwrap();
        assert!(report.status.success());
        assert_eq!(
            String::from_utf8(report.stdout).unwrap(),
            info.report_text,
            "{}: report text",
            info.name
        );
        let samples: Vec<Sample> = (0..40).map(|_| Sample::random(*m, &mut rng)).collect();
        let mut input = String::new();
        for s in &samples {
            for v in s.x.iter().chain(&s.p) {
                let _ = write!(input, "{v:e} ");
            }
            input.push('\n');
        }
        let mut child = Command::new(&exe)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        {
            use std::io::Write;
            // A model without zero dynamics: the driver says "none" and exits without reading (a broken pipe here).
            let _ = child.stdin.take().unwrap().write_all(input.as_bytes());
        }
        let out = String::from_utf8(child.wait_with_output().unwrap().stdout).unwrap();
        let mut lines = out.lines();
        let head = lines.next().unwrap();
        if head == "none" {
            continue;
        }
        with_zd += 1;
        // The Rust output's zero_dynamics: alpha, then the coordinate rows of xdot(x, alpha).
        let rows: Vec<usize> = head
            .split_whitespace()
            .skip(1)
            .map(|c| {
                info.state_names
                    .iter()
                    .position(|s| s == &c)
                    .expect("a state")
            })
            .collect();
        let (fa, fx) = (
            info.function("alpha").unwrap(),
            info.function("xdot").unwrap(),
        );
        for (s, line) in samples.iter().zip(lines) {
            let mut it = line.split_whitespace();
            let rc: i32 = it.next().unwrap().parse().unwrap();
            let c: Vec<f64> = it.map(|v| v.parse().unwrap()).collect();
            let mut u = vec![0.0; info.input_names.len()];
            let a = Args {
                x: &s.x,
                xa: &s.xa,
                u: &s.u,
                xdot: &s.xdot,
                v: &s.v,
                p: &s.p,
            };
            if m.call(fa, &a, &mut u).is_err() {
                assert_ne!(
                    rc, 0,
                    "{}: Rust alpha refuses, C zero_dynamics answers {c:?}",
                    info.name
                );
                continue;
            }
            assert_eq!(
                rc, 0,
                "{}: C zero_dynamics refuses where Rust alpha answers",
                info.name
            );
            let mut xd = vec![0.0; info.state_names.len()];
            let a = Args { u: &u, ..a };
            m.call(fx, &a, &mut xd).unwrap();
            let r: Vec<f64> = rows.iter().map(|&i| xd[i]).collect();
            let scale = r.iter().fold(f64::MIN_POSITIVE, |a, v| a.max(v.abs()));
            for (r, c) in r.iter().zip(&c) {
                assert!(
                    (r - c).abs() / scale <= 1e-14,
                    "{}: zero dynamics Rust {r} C {c}",
                    info.name
                );
            }
        }
    }
    assert!(with_zd > 0, "some bundled model has zero dynamics");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn c_two_stage_functions_of_the_trirotor_equal_the_rust_ones_to_1e_14() {
    use feedlin_generated::trirotor as tr;
    let dir = emit("f64");
    // b_beta_rates, the factor-once solve for u and the replayed solve for a second right-hand side, reference_with_jacobian at u.
    let src = "#include <stdio.h>\n#include \"trirotor.h\"\n\
        static int rd(double *a, int n) { int i; for (i = 0; i < n; i++) if (scanf(\"%lf\", &a[i]) != 1) return 0; return 1; }\n\
        static void pr(const double *a, int n) { int i; for (i = 0; i < n; i++) printf(\" %.17g\", a[i]); }\n\
        int main(void) {\n  double x[trirotor_NX], xa[trirotor_NA], v[trirotor_NU], r2[trirotor_NU], b[6], beta[36], bd[6], betad[36], rhs[6], u[6], u2[6], ratio, yd[6], jac[36];\n\
          trirotor_params p; trirotor_beta_lu lu; int i, rc, rc2;\n  trirotor_params_default(&p);\n\
          while (rd(x, trirotor_NX) && rd(xa, trirotor_NA) && rd(v, trirotor_NU) && rd(r2, trirotor_NU)) {\n\
            trirotor_b_beta_rates(x, xa, &p, b, beta, bd, betad);\n\
            for (i = 0; i < 6; i++) rhs[i] = v[i] - b[i];\n\
            rc = trirotor_beta_factor_solve(beta, rhs, u, &ratio, &lu);\n\
            rc2 = trirotor_beta_lu_solve(&lu, r2, u2);\n\
            trirotor_reference_with_jacobian(u, &p, yd, jac);\n\
            printf(\"%d %d\", rc, rc2); pr(b, 6); pr(beta, 36); pr(bd, 6); pr(betad, 36); pr(u, 6); pr(u2, 6); pr(yd, 6); pr(jac, 36); printf(\"\\n\");\n\
          }\n  return 0;\n}\n";
    std::fs::write(dir.join("two_stage.c"), src).unwrap();
    let exe = dir.join("two_stage");
    let out = Command::new(cc())
        .args(FLAGS)
        .arg(dir.join("two_stage.c"))
        .arg(dir.join("trirotor.c"))
        .arg("-I")
        .arg(&dir)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p = tr::Params::default();
    let mut rng = Rng(0x75_7A6E);
    let mut input = String::new();
    let mut rust = vec![];
    for _ in 0..100 {
        let x = nalgebra::SVector::<f64, { tr::NX }>::from_fn(|_, _| rng.signed(0.05, 0.6));
        let xa = nalgebra::SVector::<f64, { tr::NA }>::from_fn(|i, _| {
            if i < 3 {
                rng.range(450.0, 750.0)
            } else {
                rng.range(0.0, 0.15)
            }
        });
        let v = nalgebra::SVector::<f64, 6>::from_fn(|_, _| rng.signed(0.1, 1.0));
        let vdot = nalgebra::SVector::<f64, 6>::from_fn(|_, _| rng.signed(0.1, 1.0));
        let (b, beta, bd, betad) = tr::b_beta_rates(&x, &xa, &p);
        let (u, lu) = tr::beta_factor_solve(&beta, &(v - b)).unwrap();
        let r2 = vdot - bd - betad * u;
        let u2 = lu.solve(&r2).unwrap();
        let (yd, jac) = tr::reference_with_jacobian(&u, &p);
        let row_major = |m: &nalgebra::SMatrix<f64, 6, 6>| m.transpose().as_slice().to_vec();
        let mut expect: Vec<f64> = b.as_slice().to_vec();
        for part in [
            row_major(&beta),
            bd.as_slice().to_vec(),
            row_major(&betad),
            u.as_slice().to_vec(),
            u2.as_slice().to_vec(),
            yd.as_slice().to_vec(),
            row_major(&jac),
        ] {
            expect.extend(part);
        }
        rust.push(expect);
        for val in x.iter().chain(&xa).chain(&v).chain(&r2) {
            let _ = write!(input, "{val:e} ");
        }
        input.push('\n');
    }
    let mut child = Command::new(&exe)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.as_bytes())
            .unwrap();
    }
    let out = String::from_utf8(child.wait_with_output().unwrap().stdout).unwrap();
    assert_eq!(out.lines().count(), rust.len());
    let names = [
        "b",
        "beta",
        "b_dot",
        "beta_dot",
        "u",
        "u'",
        "reference",
        "jacobian",
    ];
    let lens = [6, 36, 6, 36, 6, 6, 6, 36];
    for (line, expect) in out.lines().zip(&rust) {
        let vals: Vec<f64> = line
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!((vals[0], vals[1]), (0.0, 0.0), "both C solves answer");
        let mut at = 0;
        for (name, len) in names.iter().zip(lens) {
            let (r, c) = (&expect[at..at + len], &vals[2 + at..2 + at + len]);
            let scale = r.iter().fold(f64::MIN_POSITIVE, |a, v| a.max(v.abs()));
            for (r, c) in r.iter().zip(c) {
                assert!((r - c).abs() / scale <= 1e-14, "{name}: Rust {r} C {c}");
            }
            at += len;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
