//! The fused `full_b_beta` (chain rule on the plant's b and beta, forward-mode on the DAG: codegen/src/chain.rs) against `full_b` and `full_beta` (symbolic full-system Lie derivatives, expanded), and the unrolled `lu_solveN` against the interface's generic `solve`, for every model with actuators.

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
