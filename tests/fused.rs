//! The two-stage law's typed kernels (`feedlin_model::TwoStageKernels`, emitted by codegen/src/backend/rust/kernels.rs) of every bundled model
//! that has them, against the function table: every quantity of the two-stage step agrees to 1e-12 relative at random states (the law and
//! the plant's functions bit for bit), and fused Case 1 and Case 3 runs agree with the table runs.

use feedlin::sim::{simulate, Case, Config};
use feedlin::{Args, Function, System};
use feedlin_model::{Rng, TwoStageKernels};

/// Runs `f` with the model's kernels for these parameters; None where it lends none.
fn with_kernels<R>(
    m: &dyn feedlin::Model,
    p: &[f64],
    pc: &[f64],
    f: impl FnOnce(&mut dyn TwoStageKernels) -> R,
) -> Option<R> {
    let (mut f, mut out) = (Some(f), None);
    let lent = m.with_two_stage_kernels(p, pc, &mut |k| out = f.take().map(|f| f(k)));
    assert_eq!(
        lent,
        out.is_some(),
        "lent kernels exactly when it called back"
    );
    out
}

fn table(m: &dyn feedlin::Model, id: Function, a: &Args<'_>) -> Vec<f64> {
    let f = m.info().get(id).unwrap();
    let mut out = vec![0.0; f.rows * f.cols];
    m.call_fn(id, a, &mut out).unwrap();
    out
}

/// Arguments with the plant state and parameters.
fn at<'a>(x: &'a [f64], p: &'a [f64]) -> Args<'a> {
    Args {
        x,
        p,
        ..Default::default()
    }
}

fn close(what: &str, a: &[f64], b: &[f64]) {
    close_to(what, a, b, 1e-12)
}

fn close_to(what: &str, a: &[f64], b: &[f64], tol: f64) {
    let scale = b.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-300);
    for (x, y) in a.iter().zip(b) {
        assert!(
            (x - y).abs() <= tol * scale,
            "{what}: {x} vs {y} (scale {scale})"
        );
    }
}

/// The bundled models whose generated module has the kernels: by the generator's rule (an actuator subsystem and a reference map; every
/// bundled plant beta is small enough to unroll), read off each model's description rather than listed.
fn with_two_stage_law() -> Vec<&'static str> {
    feedlin::MODELS
        .iter()
        .map(|m| m.info())
        .filter(|i| i.has_actuators && i.has_reference)
        .map(|i| i.name)
        .collect()
}

#[test]
fn exactly_the_models_with_the_two_stage_law_lend_kernels() {
    let expected = with_two_stage_law();
    assert!(expected.contains(&"trirotor"), "{expected:?}");
    for m in feedlin::MODELS {
        let info = m.info();
        let p = info.param_defaults.to_vec();
        assert_eq!(
            with_kernels(*m, &p, &p, |_| ()).is_some(),
            expected.contains(&info.name),
            "{}",
            info.name
        );
    }
}

#[test]
fn parameters_of_the_wrong_length_get_no_kernels() {
    let m = feedlin::find("trirotor").unwrap();
    let p = m.info().param_defaults.to_vec();
    assert!(with_kernels(m, &p[1..], &p, |_| ()).is_none());
    assert!(with_kernels(m, &p, &[], |_| ()).is_none());
}

#[test]
fn fused_kernels_agree_with_the_table_to_1e_12_relative() {
    for name in with_two_stage_law() {
        kernels_agree(name);
    }
}

fn kernels_agree(name: &str) {
    let m = feedlin::find(name).unwrap();
    let p = m.info().param_defaults.to_vec();
    let mut pc = p.clone();
    pc[1] *= 1.07; // controller parameters other than the plant's, as in a campaign
    with_kernels(m, &p, &pc, |k| step_agrees(m, name, k, &p, &pc))
        .expect("a model with the two-stage law");
}

/// One kernel set against the table at 200 random states.
fn step_agrees(
    m: &dyn feedlin::Model,
    name: &str,
    k: &mut dyn TwoStageKernels,
    p: &[f64],
    pc: &[f64],
) {
    let info = m.info();
    let (nx, nu, na) = (
        info.state_names.len(),
        info.input_names.len(),
        info.actuator_state_names.len(),
    );
    let nua = info.actuator_input_names.len();
    let mut rng = Rng(2024);
    for _ in 0..200 {
        let x: Vec<f64> = (0..nx).map(|_| rng.range(-0.4, 0.4)).collect();
        // The tri-rotor's motors turn (its full law is undefined at rest); the other actuator states are small.
        let xa: Vec<f64> = (0..na)
            .map(|i| {
                if name == "trirotor" && i < 3 {
                    rng.range(400.0, 800.0)
                } else {
                    rng.range(-0.2, 0.2)
                }
            })
            .collect();
        let v: Vec<f64> = (0..nu).map(|_| rng.range(-2.0, 2.0)).collect();
        let vdot: Vec<f64> = (0..nu).map(|_| rng.range(-2.0, 2.0)).collect();
        let mut u = vec![0.0; nu];
        k.law(&x, &v, &mut u).unwrap();
        // The model's own law (guard, b_beta, unrolled solve): the same bits where beta is factored whole, to rounding where the kernels
        // factor beta = L K (a constant input matrix, the tri-rotor's).
        let table_law = table(
            m,
            Function::Law(System::Plant),
            &Args {
                v: &v,
                ..at(&x, pc)
            },
        );
        close("law", &u, &table_law);
        let b = table(m, Function::B(System::Plant), &at(&x, pc));
        let beta = table(m, Function::Beta(System::Plant), &at(&x, pc));
        let (mut ud, mut xdot) = (vec![0.0; nu], vec![0.0; nx]);
        k.drive_xdot(&x, &xa, &mut ud, &mut xdot);
        let plant = Args {
            x: &x,
            xa: &xa,
            p,
            ..Default::default()
        };
        assert_eq!(ud, table(m, Function::Drive, &plant));
        assert_eq!(xdot, table(m, Function::Xdot, &Args { u: &ud, ..plant }));
        // The top derivatives b + beta u_applied from the law's factors, against the table's b and beta.
        let mut y_top = vec![0.0; nu];
        k.y_top(&ud, &mut y_top);
        let table_y_top: Vec<f64> = (0..nu)
            .map(|i| {
                let mut acc = 0.0;
                for j in 0..nu {
                    acc += beta[i * nu + j] * ud[j];
                }
                b[i] + acc
            })
            .collect();
        close("b + beta u", &y_top, &table_y_top);
        // u' = beta^-1 (v' - b' - beta' u) from the table's b_dot, beta_dot and the runtime's solve.
        let bd = table(
            m,
            Function::BDot,
            &Args {
                xdot: &xdot,
                ..at(&x, pc)
            },
        );
        let betad = table(
            m,
            Function::BetaDot,
            &Args {
                xdot: &xdot,
                ..at(&x, pc)
            },
        );
        let mut rhs: Vec<f64> = (0..nu)
            .map(|i| vdot[i] - bd[i] - (0..nu).map(|j| betad[i * nu + j] * u[j]).sum::<f64>())
            .collect();
        feedlin::solve::lu_solve(&beta, &mut rhs).unwrap();
        let mut fused_rhs = vdot.clone();
        k.u_dot(&x, &xdot, &u, &mut fused_rhs).unwrap();
        close("u'", &fused_rhs, &rhs);
        let (mut yd, mut yd_dot) = (vec![0.0; nua], vec![0.0; nua]);
        k.reference(&u, &fused_rhs, &mut yd, &mut yd_dot);
        let au = Args {
            u: &u,
            p: pc,
            ..Default::default()
        };
        close("reference", &yd, &table(m, Function::Reference, &au));
        let jac = table(m, Function::ReferenceJacobian, &au);
        let table_yd_dot: Vec<f64> = (0..nua)
            .map(|i| (0..nu).map(|j| jac[i * nu + j] * fused_rhs[j]).sum::<f64>())
            .collect();
        close("reference rate J_ref u'", &yd_dot, &table_yd_dot);
        let (mut z, mut ab, mut abeta) = (vec![0.0; na], vec![0.0; nua], vec![0.0; nua * nua]);
        k.act(&xa, &mut z, &mut ab);
        k.act_beta(&mut abeta);
        let aa = Args {
            xa: &xa,
            p: pc,
            ..Default::default()
        };
        close("act_t", &z, &table(m, Function::T(System::Actuator), &aa));
        close("act_b", &ab, &table(m, Function::B(System::Actuator), &aa));
        close(
            "act_beta",
            &abeta,
            &table(m, Function::Beta(System::Actuator), &aa),
        );
        let w: Vec<f64> = (0..nua).map(|_| rng.range(-2.0, 2.0)).collect();
        let mut s1 = w.clone();
        k.act_solve(&xa, &mut s1).unwrap();
        let mut s2 = w.clone();
        feedlin::solve::lu_solve(&abeta, &mut s2).unwrap();
        close("act_beta solve", &s1, &s2);
        let (mut fa, mut ga) = (vec![0.0; na], vec![0.0; na * nua]);
        k.fa_ga(&xa, &mut fa, &mut ga);
        let ap = Args {
            xa: &xa,
            p,
            ..Default::default()
        };
        assert_eq!(fa, table(m, Function::Fa, &ap));
        assert_eq!(ga, table(m, Function::Ga, &ap));
        // The actuator rates f_a + G_a u_a: bit for bit the runtime's product of the table's f_a and G_a.
        let mut rate = vec![0.0; na];
        k.act_rate(&xa, &s1, &mut rate);
        let runtime_rate: Vec<f64> = (0..na)
            .map(|i| {
                let mut acc = 0.0;
                for j in 0..nua {
                    acc += ga[i * nua + j] * s1[j];
                }
                fa[i] + acc
            })
            .collect();
        assert_eq!(rate, runtime_rate);
    }
}

#[test]
fn fused_case_3_run_agrees_with_the_table_run() {
    for name in with_two_stage_law() {
        runs_agree(name, Case::TwoStage);
    }
}

#[test]
fn fused_case_1_run_agrees_with_the_table_run() {
    for name in with_two_stage_law() {
        runs_agree(name, Case::PlantOnly);
    }
}

/// A run of `case` with the kernels against the table run: the same verdicts and settling time, the final error and every state to 1e-9.
fn runs_agree(name: &str, case: Case) {
    let m = feedlin::find(name).unwrap();
    let mut cfg = Config::new(m, case);
    cfg.model_error(3.0);
    let a = simulate(m, &cfg).unwrap();
    cfg.fused = true;
    let b = simulate(m, &cfg).unwrap();
    let (sa, sb) = (&a.summary, &b.summary);
    let what = format!("{name}, case {}", case.number());
    assert_eq!(
        (sa.diverged, sa.singular, sa.internal_stable),
        (sb.diverged, sb.singular, sb.internal_stable),
        "{what}"
    );
    assert_eq!(sa.settling_time_s, sb.settling_time_s, "{what}");
    assert!(
        (sa.final_error - sb.final_error).abs() <= 1e-9 * sa.final_error.abs(),
        "{what}: final error {} against {}",
        sa.final_error,
        sb.final_error
    );
    // Rounding-level differences in the step, carried by a stable loop over the run.
    for (ra, rb) in a.x.iter().zip(&b.x) {
        close_to(&what, rb, ra, 1e-9);
    }
    // The tri-rotor's kernels solve its split beta = L K, whose rounding differs from the table law's: equal states would mean the
    // fused run never took the kernels' path.
    if name == "trirotor" {
        assert!(
            a.x != b.x,
            "{what}: the fused run gave the table run's bits"
        );
    }
}
