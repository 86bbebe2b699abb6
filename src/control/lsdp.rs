//! Glover-McFarlane H-infinity loop-shaping synthesis (LSDP) for the outer linear controller, per trirotor-reference.md section 5.
//!
//! Recipe: shape the plant with a pre-compensator, Gs = G W1 (W2 = 1), with Gs = (A, B, C, 0);
//! solve the two Riccati equations of the normalised coprime factorisation,
//!   A'X + XA - XBB'X + C'C = 0 and AZ + ZA' - ZC'CZ + BB' = 0,
//! so that gamma_min = sqrt(1 + lambda_max(XZ)) and epsilon_max = 1 / gamma_min (the largest
//! normalised-coprime-factor uncertainty any controller can stabilise); then the central
//! controller at gamma > gamma_min, with L = (1 - gamma^2) I + XZ,
//!   A_K = A - BB'X + gamma^2 L'^-1 Z C'C, B_K = gamma^2 L'^-1 Z C', C_K = B'X, D_K = 0
//! (McFarlane and Glover 1990, "Robust controller design using normalized coprime factor plant
//! descriptions", LNCIS 138; Skogestad and Postlethwaite, "Multivariable Feedback Control",
//! 2nd ed., section 9.4.2). The final controller is K = W1 K_inf, used in positive feedback
//! v = K (y - r).

use super::riccati::{care, care_filter, RiccatiError};
use super::statespace::{eigenvalues, StateSpace, StateSpaceError};
use nalgebra::DMatrix;
use std::fmt;

/// The gamma factor of the reference design: gamma = 1.1 gamma_min.
pub const REFERENCE_GAMMA_RATIO: f64 = 1.1;

/// Why no controller was returned.
#[derive(Debug, Clone, PartialEq)]
pub enum LsdpError {
    /// A Riccati equation has no stabilising solution (the shaped plant is not stabilisable
    /// and detectable).
    Riccati(RiccatiError),
    /// A state-space operation failed.
    StateSpace(StateSpaceError),
    /// The shaped plant has a feedthrough; these formulas are for D = 0.
    NonzeroFeedthrough,
    /// gamma / gamma_min must be above 1.
    GammaRatio(f64),
    /// Bad recipe parameters; the message says which.
    Recipe(String),
    /// L or an eigenvalue computation failed numerically.
    Numerical(String),
}

impl fmt::Display for LsdpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LsdpError::Riccati(e) => write!(f, "riccati: {e}"),
            LsdpError::StateSpace(e) => write!(f, "{e}"),
            LsdpError::NonzeroFeedthrough => {
                write!(f, "shaped plant must be strictly proper (D = 0)")
            }
            LsdpError::GammaRatio(g) => write!(f, "gamma ratio {g} must be above 1"),
            LsdpError::Recipe(m) => write!(f, "invalid weight recipe: {m}"),
            LsdpError::Numerical(m) => write!(f, "numerical failure: {m}"),
        }
    }
}

impl std::error::Error for LsdpError {}

impl From<RiccatiError> for LsdpError {
    fn from(e: RiccatiError) -> Self {
        LsdpError::Riccati(e)
    }
}

impl From<StateSpaceError> for LsdpError {
    fn from(e: StateSpaceError) -> Self {
        LsdpError::StateSpace(e)
    }
}

/// A loop-shaping design and its robustness figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LsdpDesign {
    /// Gs = G W1, state [x_W1; x_G].
    pub shaped: StateSpace,
    /// Central controller for Gs, positive feedback.
    pub k_inf: StateSpace,
    /// K = W1 K_inf, positive feedback v = K (y - r); state [x_Kinf; x_W1].
    pub controller: StateSpace,
    /// Control Riccati solution.
    pub x: DMatrix<f64>,
    /// Filter Riccati solution.
    pub z: DMatrix<f64>,
    /// sqrt(1 + lambda_max(XZ)).
    pub gamma_min: f64,
    /// 1 / gamma_min: the best achievable normalised-coprime-factor stability margin.
    pub epsilon_max: f64,
    /// The gamma the controller was built for.
    pub gamma: f64,
}

/// gamma_min of a strictly proper shaped plant, with the Riccati solutions behind it.
fn ncf_gamma_min(gs: &StateSpace) -> Result<(DMatrix<f64>, DMatrix<f64>, f64), LsdpError> {
    let (a, b, c) = (&gs.a, &gs.b, &gs.c);
    let x = care(
        a,
        b,
        &(c.transpose() * c),
        &DMatrix::identity(gs.nu(), gs.nu()),
    )?
    .x;
    let z = care_filter(
        a,
        c,
        &(b * b.transpose()),
        &DMatrix::identity(gs.ny(), gs.ny()),
    )?
    .x;
    // XZ is similar to a symmetric positive semidefinite matrix, so its eigenvalues are real
    // and non-negative up to rounding; the largest real part is lambda_max.
    let lmax = eigenvalues(&(&x * &z))?
        .iter()
        .map(|e| e.re)
        .fold(0.0, f64::max);
    Ok((x, z, (1.0 + lmax).sqrt()))
}

/// Loop-shaping design for any plant and pre-compensator W1, with gamma = ratio * gamma_min.
///
/// The shaped plant G W1 must be strictly proper, stabilisable and detectable.
pub fn synthesise(
    plant: &StateSpace,
    w1: &StateSpace,
    gamma_ratio: f64,
) -> Result<LsdpDesign, LsdpError> {
    if !(gamma_ratio > 1.0 && gamma_ratio.is_finite()) {
        return Err(LsdpError::GammaRatio(gamma_ratio));
    }
    let gs = StateSpace::series(w1, plant)?;
    if gs.d.iter().any(|&v| v != 0.0) {
        return Err(LsdpError::NonzeroFeedthrough);
    }
    let (x, z, gamma_min) = ncf_gamma_min(&gs)?;
    let gamma = gamma_ratio * gamma_min;
    let g2 = gamma * gamma;
    let n = gs.nx();
    let (a, b, c) = (&gs.a, &gs.b, &gs.c);
    let l = DMatrix::identity(n, n) * (1.0 - g2) + &x * &z;
    // B_K = gamma^2 L'^-1 Z C', solved rather than inverted.
    let b_k = l
        .transpose()
        .lu()
        .solve(&(&z * c.transpose()))
        .ok_or_else(|| LsdpError::Numerical("L is singular".into()))?
        * g2;
    let btx = b.transpose() * &x;
    let a_k = a - b * &btx + &b_k * c;
    let k_inf = StateSpace::new(a_k, b_k, btx, DMatrix::zeros(gs.nu(), gs.ny()))?;
    let controller = StateSpace::series(&k_inf, w1)?;
    Ok(LsdpDesign {
        shaped: gs,
        k_inf,
        controller,
        x,
        z,
        gamma_min,
        epsilon_max: 1.0 / gamma_min,
        gamma,
    })
}

/// The reference pre-compensator for 1/s^r: W1(s) = wc p^(r-1) ((s + z)/(s + p))^(r-1), with
/// z = wc/4 and p = 4 wc, so |W1(j wc) / (j wc)^r| = 1.
///
/// r = 2 gives k (s+z)/(s+p) with k = p wc and r = 3 gives p^2 wc (s+z)^2/(s+p)^2, as in
/// trirotor-reference.md section 5; other r extend the same family (r = 1 is the gain wc).
pub fn reference_w1(r: usize, wc: f64) -> Result<StateSpace, LsdpError> {
    if r == 0 {
        return Err(LsdpError::Recipe(
            "relative degree must be at least 1".into(),
        ));
    }
    if !(wc > 0.0 && wc.is_finite()) {
        return Err(LsdpError::Recipe(format!(
            "crossover {wc} must be positive and finite"
        )));
    }
    let (z, p) = (wc / 4.0, 4.0 * wc);
    let mut w = StateSpace::gain(DMatrix::from_element(1, 1, wc * p.powi(r as i32 - 1)));
    // A cascade of first-order sections is better conditioned than the expanded polynomial.
    let section = StateSpace::from_transfer_function(&[1.0, z], &[1.0, p])?;
    for _ in 1..r {
        w = StateSpace::series(&w, &section)?;
    }
    Ok(w)
}

/// The reference design for one channel 1/s^r at crossover wc: [`reference_w1`] and
/// gamma = 1.1 gamma_min.
pub fn integrator_chain_design(r: usize, wc: f64) -> Result<LsdpDesign, LsdpError> {
    let w1 = reference_w1(r, wc)?;
    synthesise(&StateSpace::integrator_chain(r), &w1, REFERENCE_GAMMA_RATIO)
}

/// Zero of the integrator factor (s + wi)/s of [`integral_w1`], as a fraction of the crossover: wi = wc * this.
pub const INTEGRAL_ZERO_RATIO: f64 = 0.5;

/// The reference pre-compensator with integral action: [`reference_w1`] times (s + wi)/s,
/// wi = [`INTEGRAL_ZERO_RATIO`] wc. The integrator makes the loop gain infinite at DC, so a
/// constant disturbance (a modelling error in b or beta) leaves no steady offset; the factor's
/// gain at wc is sqrt(1 + 0.5^2) = 1.12, so the crossover moves little. Measured on the tri-rotor (Case 3,
/// 10 % model error): wi = wc/2 settles in 21.6 s with 0.17 m overshoot in z, wc/4 in 29.2 s with 0.73 m;
/// epsilon_max falls from 0.574 to 0.482 (1/s^2).
pub fn integral_w1(r: usize, wc: f64) -> Result<StateSpace, LsdpError> {
    let w = reference_w1(r, wc)?;
    let pi = StateSpace::from_transfer_function(&[1.0, INTEGRAL_ZERO_RATIO * wc], &[1.0, 0.0])?;
    Ok(StateSpace::series(&w, &pi)?)
}

/// [`integrator_chain_design`] with [`integral_w1`]: the shaped plant is 1/s^(r+1) times the lead-lag and PI factors.
pub fn integral_chain_design(r: usize, wc: f64) -> Result<LsdpDesign, LsdpError> {
    let w1 = integral_w1(r, wc)?;
    synthesise(&StateSpace::integrator_chain(r), &w1, REFERENCE_GAMMA_RATIO)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::{dp45, Dp45Options, Span};
    use nalgebra::{Complex, DVector};

    #[test]
    fn reference_weight_has_unit_loop_gain_at_crossover() {
        for r in [2, 3] {
            for wc in [0.5, 2.0] {
                let w1 = reference_w1(r, wc).unwrap();
                let s = Complex::new(0.0, wc);
                let l = w1.transfer_at(s).unwrap()[(0, 0)] / s.powi(r as i32);
                assert!(
                    (l.norm() - 1.0).abs() < 1e-12,
                    "r={r} wc={wc}: {}",
                    l.norm()
                );
            }
        }
    }

    #[test]
    fn epsilon_max_is_independent_of_crossover_and_matches_published_values() {
        // Published margins of this weight family: trirotor-reference.md section 5
        // (/work/shared/trirotor-reference.md), 0.574 for 1/s^2 and 0.456 for 1/s^3.
        for (r, published) in [(2, 0.574), (3, 0.456)] {
            let e1 = integrator_chain_design(r, 1.0).unwrap().epsilon_max;
            let e2 = integrator_chain_design(r, 2.0).unwrap().epsilon_max;
            // Scaling s by wc maps the shaped plant onto itself, so the margin cannot change.
            assert!((e1 - e2).abs() < 1e-9, "r={r}: {e1} vs {e2}");
            assert!((e1 - published).abs() < 0.005, "r={r}: epsilon_max {e1}");
        }
    }

    #[test]
    fn first_order_plant_gamma_min_matches_scalar_riccati_roots() {
        // G = 1/(s + a), W1 = 1: A = -a, B = C = 1. Both Riccati equations read
        // -2 a x - x^2 + 1 = 0, whose stabilising root is x = sqrt(a^2 + 1) - a (closed loop
        // -a - x = -sqrt(a^2 + 1)). So X = Z = sqrt(a^2 + 1) - a and
        // gamma_min = sqrt(1 + (sqrt(a^2 + 1) - a)^2); for a = 0 (G = 1/s) that is sqrt(2).
        for a in [0.0, 1.0, 3.0] {
            let plant = StateSpace::from_transfer_function(&[1.0], &[1.0, a]).unwrap();
            let w1 = StateSpace::gain(DMatrix::identity(1, 1));
            let d = synthesise(&plant, &w1, 1.1).unwrap();
            let xz = (a * a + 1.0f64).sqrt() - a;
            assert!((d.x[(0, 0)] - xz).abs() < 1e-12 && (d.z[(0, 0)] - xz).abs() < 1e-12);
            assert!(
                (d.gamma_min - (1.0 + xz * xz).sqrt()).abs() < 1e-12,
                "a={a}"
            );
        }
    }

    #[test]
    fn closed_loop_with_integrator_chain_is_stable() {
        for r in [2, 3] {
            for wc in [0.5, 1.0, 2.0] {
                let d = integrator_chain_design(r, wc).unwrap();
                let cl =
                    StateSpace::feedback_positive(&StateSpace::integrator_chain(r), &d.controller)
                        .unwrap();
                assert!(cl.is_stable().unwrap(), "r={r} wc={wc}: {:?}", cl.poles());
            }
        }
    }

    #[test]
    fn step_response_settles_on_the_reference() {
        for r in [2, 3] {
            let wc = 2.0;
            let d = integrator_chain_design(r, wc).unwrap();
            let cl = StateSpace::feedback_positive(&StateSpace::integrator_chain(r), &d.controller)
                .unwrap();
            // The plant's integrators force zero steady-state error: the DC gain r -> y is 1.
            assert!((cl.dc_gain().unwrap()[(0, 0)] - 1.0).abs() < 1e-9);

            let u = DVector::from_element(1, 1.0);
            let mut rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
                let xd = cl
                    .deriv(&DVector::from_column_slice(x), &u)
                    .map_err(|e| e.to_string())?;
                dx.copy_from_slice(xd.as_slice());
                Ok(())
            };
            // The slowest closed-loop mode sits near the weight's zero wc/4; 60/wc covers it.
            let span = Span {
                t0: 0.0,
                t_end: 60.0 / wc,
                output_dt: 0.1,
                max_abs: 1e6,
            };
            let o = Dp45Options {
                rtol: 1e-9,
                atol: 1e-12,
                ..Default::default()
            };
            let tr = dp45(&mut rhs, &vec![0.0; cl.nx()], &span, &o, None).unwrap();
            assert!(tr.event.is_none());
            let (_, x_end) = tr.last().unwrap();
            let y_end = cl.output(&DVector::from_column_slice(x_end), &u).unwrap()[0];
            assert!((y_end - 1.0).abs() < 1e-3, "r={r}: y(end) = {y_end}");
        }
    }

    #[test]
    fn central_controller_meets_its_gamma_bound() {
        // For the shaped plant in positive feedback with K_inf, the NCF robustness transfer
        // [I; K] (I - Gs K)^-1 [I, Gs] has H-infinity norm at most gamma. For SISO it is rank one
        // with norm sqrt(1 + |K|^2) sqrt(1 + |Gs|^2) / |1 - Gs K|.
        for r in [2, 3] {
            let wc = 1.0;
            let d = integrator_chain_design(r, wc).unwrap();
            let mut peak: f64 = 0.0;
            for i in 0..=4000 {
                let w = wc * 10f64.powf(-3.0 + 6.0 * i as f64 / 4000.0);
                let s = Complex::new(0.0, w);
                let g = d.shaped.transfer_at(s).unwrap()[(0, 0)];
                let k = d.k_inf.transfer_at(s).unwrap()[(0, 0)];
                let t = (1.0 + k.norm_sqr()).sqrt() * (1.0 + g.norm_sqr()).sqrt()
                    / (Complex::new(1.0, 0.0) - g * k).norm();
                peak = peak.max(t);
            }
            assert!(
                peak <= d.gamma * (1.0 + 1e-9),
                "r={r}: peak {peak} gamma {}",
                d.gamma
            );
            assert!(
                peak >= d.gamma_min * (1.0 - 1e-6),
                "r={r}: peak {peak} below gamma_min"
            );
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert_eq!(
            integrator_chain_design(2, -1.0).unwrap_err(),
            LsdpError::Recipe("crossover -1 must be positive and finite".into())
        );
        assert!(matches!(
            integrator_chain_design(0, 1.0),
            Err(LsdpError::Recipe(_))
        ));
        let w1 = reference_w1(2, 1.0).unwrap();
        assert_eq!(
            synthesise(&StateSpace::integrator_chain(2), &w1, 1.0),
            Err(LsdpError::GammaRatio(1.0))
        );
        let proper = StateSpace::gain(DMatrix::identity(1, 1));
        assert_eq!(
            synthesise(&proper, &proper, 1.1),
            Err(LsdpError::NonzeroFeedthrough)
        );
    }
}
