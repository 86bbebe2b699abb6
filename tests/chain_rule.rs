//! The fused `full_b_beta` (chain rule on the plant's b and beta, forward-mode on the DAG: codegen/src/lower/chain.rs) against `full_b` and `full_beta` (symbolic full-system Lie derivatives, expanded), and the unrolled `lu_solveN` against the interface's generic `solve`, for every model with actuators.
//! Also the two-stage law's fused functions against the functions they replace (which the finite-difference tests verify): `b_beta_rates` and `b_beta_u_dot`
//! against `b_beta`, `xdot`, `drive`, `b_dot`, `beta_dot`; `reference_with_jacobian` against `reference` and `reference_jacobian`; the pattern-specialised
//! actuator solve (`act_law`) against the generic solve; `beta_factor_solve` and `BetaLu::solve` against the law's solve and the fused solve, bit for bit.
//! And the split beta = L K (`b_beta_left`, `b_left_w_dot`) against `b_beta` and `b_beta_u_dot` where the inputs enter through a constant G.

use feedlin::verify::{Rng, Sample};
use nalgebra::SVector;

/// Worst relative difference, scaled by the larger max-norm of the two.
fn rel<const R: usize, const C: usize>(
    a: &nalgebra::SMatrix<f64, R, C>,
    b: &nalgebra::SMatrix<f64, R, C>,
) -> f64 {
    (a - b).amax() / a.amax().max(b.amax()).max(f64::MIN_POSITIVE)
}

macro_rules! check_model {
    ($test:ident, $m:ident) => {
        #[test]
        fn $test() {
            use feedlin_generated::$m as md;
            let model = feedlin_generated::find(stringify!($m)).unwrap();
            let mut rng = Rng(21);
            let (mut worst_b, mut worst_beta, mut worst_u) = (0.0f64, 0.0f64, 0.0f64);
            for _ in 0..200 {
                let s = Sample::random(model, &mut rng);
                let x = SVector::<f64, { md::NX }>::from_column_slice(&s.x);
                let xa = SVector::<f64, { md::NA }>::from_column_slice(&s.xa);
                let p = md::Params::from_slice(&s.p);
                let (b, beta) = md::full_b_beta(&x, &xa, &p);
                worst_b = worst_b.max(rel(&b, &md::full_b(&x, &xa, &p)));
                worst_beta = worst_beta.max(rel(&beta, &md::full_beta(&x, &xa, &p)));
                let v = SVector::<f64, { md::NU }>::from_column_slice(&s.v[..md::NU]);
                let (pb, pbeta) = md::b_beta(&x, &p);
                if let (Ok(u1), Ok(u2)) = (
                    md::law(&x, &p, &v),
                    feedlin_generated::solve(&pbeta, &(v - pb)),
                ) {
                    worst_u = worst_u.max(rel(&u1, &u2));
                }
            }
            assert!(
                worst_b < 1e-12,
                "full_b_beta's b_f differs from full_b by {worst_b:e} relative"
            );
            assert!(
                worst_beta < 1e-12,
                "full_b_beta's beta_f differs from full_beta by {worst_beta:e} relative"
            );
            assert!(
                worst_u < 1e-12,
                "law (unrolled LU) differs from the generic solve by {worst_u:e} relative"
            );
        }
    };
}

check_model!(
    trirotor_chain_rule_and_unrolled_solve_agree_with_the_expanded_derivation,
    trirotor
);
check_model!(
    arm_servo_chain_rule_and_unrolled_solve_agree_with_the_expanded_derivation,
    arm_servo
);
check_model!(
    pendulum_motor_chain_rule_and_unrolled_solve_agree_with_the_expanded_derivation,
    pendulum_motor
);

macro_rules! check_fused {
    ($test:ident, $m:ident) => {
        #[test]
        fn $test() {
            use feedlin_generated::$m as md;
            let model = feedlin_generated::find(stringify!($m)).unwrap();
            let mut rng = Rng(23);
            let mut worst = [0.0f64; 5];
            for _ in 0..200 {
                let s = Sample::random(model, &mut rng);
                let x = SVector::<f64, { md::NX }>::from_column_slice(&s.x);
                let xa = SVector::<f64, { md::NA }>::from_column_slice(&s.xa);
                let p = md::Params::from_slice(&s.p);
                let u = SVector::<f64, { md::NU }>::from_column_slice(&s.u);
                let xdot = md::xdot(&x, &md::drive(&xa, &p), &p);
                let (b, beta) = md::b_beta(&x, &p);
                let (b2, beta2, b_dot, beta_dot) = md::b_beta_rates(&x, &xa, &p);
                let composed = md::b_dot(&x, &xdot, &p) + md::beta_dot(&x, &xdot, &p) * u;
                let e = [
                    rel(&b2, &b).max(rel(&beta2, &beta)),
                    rel(&b_dot, &md::b_dot(&x, &xdot, &p))
                        .max(rel(&beta_dot, &md::beta_dot(&x, &xdot, &p))),
                    rel(&md::b_beta_u_dot(&x, &xdot, &u, &p), &composed),
                    {
                        let (r, j) = md::reference_with_jacobian(&u, &p);
                        rel(&r, &md::reference(&u, &p))
                            .max(rel(&j, &md::reference_jacobian(&u, &p)))
                    },
                    {
                        let (ab, abeta) = md::act_b_beta(&xa, &p);
                        let va = SVector::<f64, { md::NUA }>::from_fn(|i, _| s.v[i % s.v.len()]);
                        match (
                            md::act_law(&xa, &p, &va),
                            feedlin_generated::solve(&abeta, &(va - ab)),
                        ) {
                            (Ok(a), Ok(g)) => rel(&a, &g),
                            (Err(_), Err(_)) => 0.0,
                            (a, g) => {
                                panic!("act_law gives {a:?} where the generic solve gives {g:?}")
                            }
                        }
                    },
                ];
                for (w, e) in worst.iter_mut().zip(e) {
                    *w = w.max(e);
                }
                // One factorisation for two right-hand sides: the law's bits for the first, the fused solve's bits for the second.
                let v = SVector::<f64, { md::NU }>::from_column_slice(&s.v[..md::NU]);
                let rhs2 = SVector::<f64, { md::NU }>::from_fn(|i, _| s.xdot[i % s.xdot.len()]);
                match (md::beta_factor_solve(&beta, &(v - b)), md::law(&x, &p, &v)) {
                    (Ok((u1, lu)), Ok(u2)) => {
                        assert_eq!(u1, u2, "beta_factor_solve differs from the law's solve");
                        let (u3, _) = md::beta_factor_solve(&beta, &rhs2).unwrap();
                        assert_eq!(
                            lu.solve(&rhs2).unwrap(),
                            u3,
                            "BetaLu::solve differs from the fused solve"
                        );
                    }
                    (Err(_), Err(_)) => {}
                    (f, l) => panic!("beta_factor_solve gives {f:?} where the law gives {l:?}"),
                }
            }
            let names = [
                "b_beta_rates: b, beta",
                "b_beta_rates: b', beta'",
                "b_beta_u_dot",
                "reference_with_jacobian",
                "act_law",
            ];
            for (n, w) in names.iter().zip(worst) {
                assert!(
                    w < 1e-12,
                    "{n} differs from the composed functions by {w:e} relative"
                );
            }
        }
    };
}

check_fused!(
    trirotor_fused_two_stage_functions_agree_with_the_composed_ones,
    trirotor
);
check_fused!(
    arm_servo_fused_two_stage_functions_agree_with_the_composed_ones,
    arm_servo
);
check_fused!(
    pendulum_motor_fused_two_stage_functions_agree_with_the_composed_ones,
    pendulum_motor
);

/// The generator sets states that a derived b or beta entry provably does not depend on to a constant (codegen `derive`, `without_unused_states`):
/// the tri-rotor's position rows of b are -g e3 only through sin^2 + cos^2 = 1, which expansion does not apply, and pruned they are exact constants
/// at every state (unpruned, rounding left values of about 1e-16 in place of 0).
#[test]
fn trirotor_position_rows_of_b_are_exactly_minus_g_e3() {
    use feedlin_generated::trirotor as tr;
    let model = feedlin_generated::find("trirotor").unwrap();
    let mut rng = Rng(5);
    for _ in 0..100 {
        let s = Sample::random(model, &mut rng);
        let x = SVector::<f64, { tr::NX }>::from_column_slice(&s.x);
        let p = tr::Params::from_slice(&s.p);
        let b = tr::b(&x, &p);
        assert_eq!([b[3], b[4], b[5]], [0.0, 0.0, -p.g], "b = {b}");
    }
}

/// The split beta = L K of a plant whose inputs enter through a constant G (codegen `derive::InputSplit`), for the two models that have it:
/// `b_beta_left` gives the same b as `b_beta` and an L with L K = beta (K = G[INPUT_ROWS, :]), and `b_left_w_dot` at w = K u gives what
/// `b_beta_u_dot` gives at u, to 1e-12 relative at random states.
macro_rules! check_split {
    ($test:ident, $m:ident) => {
        #[test]
        fn $test() {
            use feedlin_generated::$m as md;
            let model = feedlin_generated::find(stringify!($m)).unwrap();
            let mut rng = Rng(33);
            let (mut worst_b, mut worst_beta, mut worst_rate) = (0.0f64, 0.0f64, 0.0f64);
            for _ in 0..200 {
                let s = Sample::random(model, &mut rng);
                let x = SVector::<f64, { md::NX }>::from_column_slice(&s.x);
                let xdot = SVector::<f64, { md::NX }>::from_column_slice(&s.xdot);
                let u = SVector::<f64, { md::NU }>::from_column_slice(&s.u);
                let p = md::Params::from_slice(&s.p);
                let g = md::g(&x, &p);
                let k = nalgebra::SMatrix::<f64, { md::NU }, { md::NU }>::from_fn(|i, j| {
                    g[(md::INPUT_ROWS[i], j)]
                });
                let (b, beta) = md::b_beta(&x, &p);
                let (bl, left) = md::b_beta_left(&x, &p);
                worst_b = worst_b.max(rel(&bl, &b));
                worst_beta = worst_beta.max(rel(&(left * k), &beta));
                let rate = md::b_beta_u_dot(&x, &xdot, &u, &p);
                worst_rate = worst_rate.max(rel(&md::b_left_w_dot(&x, &xdot, &(k * u), &p), &rate));
            }
            for (what, w) in [
                ("b", worst_b),
                ("L K against beta", worst_beta),
                ("(b + L K u)'", worst_rate),
            ] {
                assert!(w < 1e-12, "{what}: {w:e} relative");
            }
        }
    };
}

check_split!(trirotor_split_beta_reproduces_beta_and_its_rate, trirotor);
check_split!(
    pendulum_motor_split_beta_reproduces_beta_and_its_rate,
    pendulum_motor
);
