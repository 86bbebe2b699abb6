//! feedlin::estimate::Ekf: exactness on a linear plant against an independently computed discrete Kalman filter,
//! Monte Carlo consistency (NEES in its chi-square band) on a pendulum, covariance positivity, and refusals.

use feedlin::estimate::{ClosureModel, Ekf, EkfModel, EstimateError};
use feedlin::model::Rng;
use feedlin::nalgebra::{DMatrix, DVector};

/// Counts this thread's allocations, so a test can assert that a filter step allocates nothing (other test threads keep
/// their own counts).
struct CountingAlloc;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

/// Standard normal sample (Box-Muller on the toolkit's SplitMix64).
fn gauss(rng: &mut Rng) -> f64 {
    let u1 = 1.0 - rng.uniform(); // (0, 1]: ln is finite
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Standard normal CDF by composite Simpson integration of the density from 0 to z.
fn normal_cdf(z: f64) -> f64 {
    let steps = 4000;
    let h = z / steps as f64;
    let phi = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let mut sum = phi(0.0) + phi(z);
    for i in 1..steps {
        sum += if i % 2 == 1 { 4.0 } else { 2.0 } * phi(i as f64 * h);
    }
    0.5 + sum * h / 3.0
}

/// Standard normal quantile by bisection on [`normal_cdf`].
fn normal_quantile(p: f64) -> f64 {
    let (mut lo, mut hi) = (-10.0, 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Chi-square quantile with k degrees of freedom, Wilson-Hilferty approximation
/// k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3 (relative error well below 1e-3 for the k >= 100 used here).
fn chi2_quantile(k: f64, p: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + normal_quantile(p) * c.sqrt()).powi(3)
}

fn sym_l(m: &DMatrix<f64>) -> DMatrix<f64> {
    m.clone().cholesky().expect("positive definite").l()
}

// ---------------------------------------------------------------------------------------------------------------------
// (1) Linear time-invariant plant: the EKF is the discrete Kalman filter.

const A_LTI: [[f64; 3]; 3] = [[0.0, 1.0, 0.0], [-2.0, -0.4, 0.5], [0.0, 0.0, -1.5]];
const B_LTI: [f64; 3] = [0.0, 0.3, 1.0];

fn lti_model() -> impl EkfModel {
    ClosureModel {
        n: 3,
        inputs: 1,
        m: 2,
        f: |x: &[f64], u: &[f64], xd: &mut [f64]| {
            for i in 0..3 {
                xd[i] = (0..3).map(|j| A_LTI[i][j] * x[j]).sum::<f64>() + B_LTI[i] * u[0];
            }
        },
        a: |_: &[f64], _: &[f64], a: &mut DMatrix<f64>| {
            for i in 0..3 {
                for j in 0..3 {
                    a[(i, j)] = A_LTI[i][j];
                }
            }
        },
        h: |x: &[f64], y: &mut [f64]| {
            y[0] = x[0];
            y[1] = x[0] + 0.5 * x[2];
        },
        h_jacobian: |_: &[f64], h: &mut DMatrix<f64>| {
            h[(0, 0)] = 1.0;
            h[(1, 0)] = 1.0;
            h[(1, 2)] = 0.5;
        },
    }
}

#[test]
fn ekf_on_linear_plant_equals_discrete_kalman_filter_with_van_loan_discretisation() {
    let n = 3;
    let a = DMatrix::from_fn(3, 3, |i, j| A_LTI[i][j]);
    let b = DVector::from_column_slice(&B_LTI);
    let h = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 1.0, 0.0, 0.5]);
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&[0.01, 0.2, 0.05]));
    let r = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
    let t = 0.1; // measurement period
    let substeps = 20; // RK4 steps per period

    // Van Loan: exp([[-A, Q], [0, A^T]] T) = [[., Phi^-1 Qd], [0, Phi^T]].
    let mut vl = DMatrix::zeros(2 * n, 2 * n);
    vl.view_mut((0, 0), (n, n)).copy_from(&(-&a * t));
    vl.view_mut((0, n), (n, n)).copy_from(&(&q * t));
    vl.view_mut((n, n), (n, n)).copy_from(&(a.transpose() * t));
    let e = vl.exp();
    let phi = e.view((n, n), (n, n)).transpose();
    let qd = &phi * e.view((0, n), (n, n));
    // Zero-order hold of the input: exp([[A, B], [0, 0]] T) = [[Phi, Gamma], [0, 1]].
    let mut zoh = DMatrix::zeros(n + 1, n + 1);
    zoh.view_mut((0, 0), (n, n)).copy_from(&(&a * t));
    zoh.view_mut((0, n), (n, 1)).copy_from(&(&b * t));
    let zoh = zoh.exp();
    let gamma = DVector::from_fn(n, |i, _| zoh[(i, n)]);

    let x0 = [0.3, -0.2, 0.1];
    let p0 = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.1, 0.4, 0.05, 0.0, 0.05, 0.3]);
    let mut ekf = Ekf::new(lti_model(), &x0, &p0, &q).unwrap();
    let mut xk = DVector::from_column_slice(&x0);
    let mut pk = p0.clone();

    let mut rng = Rng(35);
    let mut truth = DVector::from_column_slice(&[1.0, 0.0, -0.5]);
    let lq = sym_l(&qd);
    let lr = sym_l(&r);
    let mut worst = (0.0f64, 0.0f64);
    for step in 0..500 {
        let u = (0.7 * step as f64 * t).sin();
        // Truth from the exact discretisation with noise of covariance Qd, measurements with noise R.
        let w = DVector::from_fn(n, |_, _| gauss(&mut rng));
        truth = &phi * &truth + &gamma * u + &lq * w;
        let v = DVector::from_fn(2, |_, _| gauss(&mut rng));
        let y = &h * &truth + &lr * v;

        for _ in 0..substeps {
            ekf.predict(&[u], t / substeps as f64).unwrap();
        }
        ekf.update(y.as_slice(), &r).unwrap();

        // Discrete Kalman filter, short-form update with an explicit inverse (independent of the EKF's code path).
        xk = &phi * &xk + &gamma * u;
        pk = &phi * &pk * phi.transpose() + &qd;
        let s = &h * &pk * h.transpose() + &r;
        let k = &pk * h.transpose() * s.try_inverse().unwrap();
        xk = &xk + &k * (&y - &h * &xk);
        pk = (DMatrix::identity(n, n) - &k * &h) * &pk;

        worst.0 = worst.0.max((ekf.x() - &xk).amax());
        worst.1 = worst.1.max((ekf.p() - &pk).amax());
    }
    eprintln!(
        "EKF vs discrete KF over 500 updates: state {:e}, covariance {:e}",
        worst.0, worst.1
    );
    assert!(
        worst.0 < 1e-9 && worst.1 < 1e-9,
        "EKF differs from the discrete KF: state {:e}, covariance {:e}",
        worst.0,
        worst.1
    );
}

// ---------------------------------------------------------------------------------------------------------------------
// (2) Pendulum with angle measurements: Monte Carlo consistency.

const G_L: f64 = 9.81; // g / l with l = 1 m
const DAMP: f64 = 0.2;

fn pendulum_f(x: &[f64], u: f64) -> [f64; 2] {
    [x[1], -G_L * x[0].sin() - DAMP * x[1] + u]
}

fn pendulum() -> impl EkfModel {
    ClosureModel {
        n: 2,
        inputs: 1,
        m: 1,
        f: |x: &[f64], u: &[f64], xd: &mut [f64]| xd.copy_from_slice(&pendulum_f(x, u[0])),
        a: |x: &[f64], _: &[f64], a: &mut DMatrix<f64>| {
            a[(0, 1)] = 1.0;
            a[(1, 0)] = -G_L * x[0].cos();
            a[(1, 1)] = -DAMP;
        },
        h: |x: &[f64], y: &mut [f64]| y[0] = x[0],
        h_jacobian: |_: &[f64], h: &mut DMatrix<f64>| h[(0, 0)] = 1.0,
    }
}

/// Per measurement time, the NEES averaged over `runs` Monte Carlo runs of a pendulum whose rate sees white noise of
/// intensity `q_true`, filtered with the assumed intensity `q_filter`.
fn pendulum_campaign(runs: usize, q_true: f64, q_filter: f64) -> Vec<f64> {
    let sd = 0.02; // angle sensor, rad
    let period = 0.05; // 20 Hz
    let predict_steps = 5;
    let truth_steps = 50;
    let samples = 100;
    let p0 = DMatrix::from_diagonal(&DVector::from_column_slice(&[
        0.1f64.powi(2),
        0.3f64.powi(2),
    ]));
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&[0.0, q_filter]));
    let r = DMatrix::from_element(1, 1, sd * sd);
    let l0 = sym_l(&p0);
    let mut mean = vec![0.0; samples];
    let mut rng = Rng(2024);
    for _ in 0..runs {
        let xhat0 = [0.8, 0.0];
        let dx = &l0 * DVector::from_fn(2, |_, _| gauss(&mut rng));
        let mut truth = [xhat0[0] + dx[0], xhat0[1] + dx[1]];
        let mut ekf = Ekf::new(pendulum(), &xhat0, &p0, &q).unwrap();
        for (k, mean_k) in mean.iter_mut().enumerate() {
            let u = 0.5 * (1.3 * k as f64 * period).cos();
            // Truth: RK4 on the drift with fine steps, plus the Wiener increment of the rate noise on each.
            let h = period / truth_steps as f64;
            for _ in 0..truth_steps {
                let k1 = pendulum_f(&truth, u);
                let k2 = pendulum_f(&[truth[0] + 0.5 * h * k1[0], truth[1] + 0.5 * h * k1[1]], u);
                let k3 = pendulum_f(&[truth[0] + 0.5 * h * k2[0], truth[1] + 0.5 * h * k2[1]], u);
                let k4 = pendulum_f(&[truth[0] + h * k3[0], truth[1] + h * k3[1]], u);
                for i in 0..2 {
                    truth[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                truth[1] += (q_true * h).sqrt() * gauss(&mut rng);
            }
            for _ in 0..predict_steps {
                ekf.predict(&[u], period / predict_steps as f64).unwrap();
            }
            let y = truth[0] + sd * gauss(&mut rng);
            ekf.update(&[y], &r).unwrap();
            *mean_k += ekf.nees(&truth).unwrap() / runs as f64;
        }
    }
    mean
}

/// Bar-Shalom's two-sided 95 % band for the run-averaged NEES: chi-square quantiles of n * runs degrees of freedom over runs.
fn nees_band(n: usize, runs: usize) -> (f64, f64) {
    let k = (n * runs) as f64;
    (
        chi2_quantile(k, 0.025) / runs as f64,
        chi2_quantile(k, 0.975) / runs as f64,
    )
}

#[test]
fn pendulum_nees_averaged_over_200_runs_lies_in_the_chi_square_band() {
    let (runs, n) = (200, 2);
    let (lo, hi) = nees_band(n, runs);
    assert!(
        lo < n as f64 && (n as f64) < hi && lo > 0.0,
        "band [{lo}, {hi}] does not contain n"
    );
    let q = 0.05;
    let mean = pendulum_campaign(runs, q, q);
    let last = *mean.last().unwrap();
    assert!(
        lo <= last && last <= hi,
        "final-time NEES {last} outside the 95 % band [{lo}, {hi}]"
    );
    // A consistent filter stays in the band at about 95 % of the sample times; 90 % allows for their correlation.
    let inside = mean.iter().filter(|e| lo <= **e && **e <= hi).count() as f64 / mean.len() as f64;
    eprintln!(
        "NEES band [{lo:.4}, {hi:.4}], final {last:.4}, inside at {:.0} % of sample times",
        100.0 * inside
    );
    assert!(
        inside >= 0.9,
        "NEES in the band at only {:.0} % of the sample times: {mean:?}",
        100.0 * inside
    );
}

#[test]
fn pendulum_nees_test_detects_an_overconfident_filter() {
    // Same campaign, the filter told the process noise is a tenth of the truth's: the NEES must leave the band upward.
    let (runs, n) = (200, 2);
    let (_, hi) = nees_band(n, runs);
    let mean = pendulum_campaign(runs, 0.05, 0.005);
    let above = mean.iter().filter(|e| **e > hi).count();
    assert!(
        above > mean.len() / 2,
        "an overconfident filter passed the NEES test: {mean:?}"
    );
}

// ---------------------------------------------------------------------------------------------------------------------
// (3) Covariance stays symmetric positive definite.

#[test]
fn covariance_stays_exactly_symmetric_and_positive_definite_with_a_very_accurate_sensor() {
    // A wide prior against a 1e-6 rad sensor (an encoder): each update removes many orders of magnitude from P's angle
    // variance, and P must stay exactly symmetric and definite through predict and update alike.
    let p0 = DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, 4.0]));
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&[0.0, 1e-4]));
    let r = DMatrix::from_element(1, 1, 1e-12);
    let mut ekf = Ekf::new(pendulum(), &[0.5, 0.0], &p0, &q).unwrap();
    let mut rng = Rng(7);
    let check = |p: &DMatrix<f64>, when: &str| {
        assert_eq!(p, &p.transpose(), "P not symmetric after {when}");
        let min_eig = p.clone().symmetric_eigen().eigenvalues.min();
        assert!(min_eig > 0.0, "P has eigenvalue {min_eig:e} after {when}");
    };
    let mut truth = [0.3, 0.5];
    for k in 0..400 {
        for _ in 0..5 {
            let d = pendulum_f(&truth, 0.0);
            truth = [truth[0] + 0.002 * d[0], truth[1] + 0.002 * d[1]];
            ekf.predict(&[0.0], 0.002).unwrap();
        }
        check(ekf.p(), &format!("predict {k}"));
        ekf.update(&[truth[0] + 1e-6 * gauss(&mut rng)], &r)
            .unwrap();
        check(ekf.p(), &format!("update {k}"));
    }
}

#[test]
fn joseph_update_keeps_p_definite_where_the_short_form_does_not() {
    // A measurement so accurate that S = P00 + R rounds to P00: the short form (I - K H) P leaves a zero angle variance,
    // the Joseph form keeps K R K^T.
    let p0 = DMatrix::identity(2, 2);
    let r = DMatrix::from_element(1, 1, 1e-17);
    let mut ekf = Ekf::new(pendulum(), &[0.5, 0.0], &p0, &DMatrix::zeros(2, 2)).unwrap();
    ekf.update(&[0.5], &r).unwrap();
    assert!(
        ekf.p().clone().cholesky().is_some(),
        "Joseph-form P not positive definite: {}",
        ekf.p()
    );
    let h = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let k = &p0 * h.transpose() * (&h * &p0 * h.transpose() + &r).try_inverse().unwrap();
    let short = (DMatrix::identity(2, 2) - &k * &h) * &p0;
    assert!(
        short.cholesky().is_none(),
        "the short form stayed definite: the case no longer separates the two"
    );
}

#[test]
fn a_prediction_that_would_make_p_indefinite_is_refused() {
    // A 1e4 prior against a 1e-7 sensor leaves P with condition ~1e18, beyond what one RK4 step can keep definite.
    let p0 = DMatrix::from_diagonal(&DVector::from_column_slice(&[1e4, 1e4]));
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&[0.0, 1e-6]));
    let r = DMatrix::from_element(1, 1, 1e-14);
    let mut ekf = Ekf::new(pendulum(), &[0.5, 0.0], &p0, &q).unwrap();
    ekf.update(&[0.3], &r).unwrap();
    let mut refused = false;
    for _ in 0..50 {
        let before = (ekf.x().clone(), ekf.p().clone());
        match ekf.predict(&[0.0], 0.002) {
            Ok(()) => assert!(
                ekf.p().clone().cholesky().is_some(),
                "predict returned an indefinite P"
            ),
            Err(e) => {
                assert!(matches!(e, EstimateError::NotPositiveDefinite(_)), "{e}");
                assert_eq!((ekf.x(), ekf.p()), (&before.0, &before.1));
                refused = true;
                break;
            }
        }
    }
    assert!(
        refused,
        "no step of this ill-conditioned case was refused: the test no longer exercises the check"
    );
}

// ---------------------------------------------------------------------------------------------------------------------
// (4) Refusals: errors, never NaN, and the filter left as it was.

#[test]
fn non_finite_measurement_input_or_step_is_an_error_and_leaves_the_filter_unchanged() {
    let p0 = DMatrix::identity(2, 2) * 0.1;
    let q = DMatrix::identity(2, 2) * 0.01;
    let r = DMatrix::from_element(1, 1, 1e-4);
    let mut ekf = Ekf::new(pendulum(), &[0.2, 0.1], &p0, &q).unwrap();
    ekf.predict(&[0.0], 0.01).unwrap();
    let (x, p) = (ekf.x().clone(), ekf.p().clone());
    for y in [f64::NAN, f64::INFINITY] {
        assert_eq!(
            ekf.update(&[y], &r).unwrap_err(),
            EstimateError::NonFinite("measurement")
        );
    }
    assert_eq!(
        ekf.predict(&[f64::NAN], 0.01).unwrap_err(),
        EstimateError::NonFinite("input")
    );
    assert_eq!(
        ekf.predict(&[0.0], f64::NAN).unwrap_err(),
        EstimateError::NonFinite("time step")
    );
    assert_eq!(
        ekf.predict(&[0.0], -0.01).unwrap_err(),
        EstimateError::NegativeStep(-0.01)
    );
    assert!(matches!(
        ekf.update(&[0.1, 0.2], &r),
        Err(EstimateError::Dimension("measurement", 1, 2))
    ));
    let r_nan = DMatrix::from_element(1, 1, f64::NAN);
    assert_eq!(
        ekf.update(&[0.1], &r_nan).unwrap_err(),
        EstimateError::NonFinite("measurement noise")
    );
    assert_eq!(
        ekf.nees(&[f64::NAN, 0.0]).unwrap_err(),
        EstimateError::NonFinite("true state")
    );
    assert_eq!(
        (ekf.x(), ekf.p()),
        (&x, &p),
        "a refused step changed the filter"
    );
    // The filter still works afterwards.
    ekf.update(&[0.2], &r).unwrap();
    assert!(ekf.x().iter().all(|v| v.is_finite()));
}

#[test]
fn model_returning_nan_is_an_error_not_a_nan_estimate() {
    // A model whose rate blows up past |theta| = 1 (like a law evaluated in its singular set).
    let model = ClosureModel {
        n: 1,
        inputs: 0,
        m: 1,
        f: |x: &[f64], _: &[f64], xd: &mut [f64]| xd[0] = (1.0 - x[0] * x[0]).sqrt(),
        a: |x: &[f64], _: &[f64], a: &mut DMatrix<f64>| {
            a[(0, 0)] = -x[0] / (1.0 - x[0] * x[0]).sqrt()
        },
        h: |x: &[f64], y: &mut [f64]| y[0] = x[0],
        h_jacobian: |_: &[f64], h: &mut DMatrix<f64>| h[(0, 0)] = 1.0,
    };
    let mut ekf = Ekf::new(
        model,
        &[1.5],
        &DMatrix::identity(1, 1),
        &DMatrix::zeros(1, 1),
    )
    .unwrap();
    assert_eq!(
        ekf.predict(&[], 0.1).unwrap_err(),
        EstimateError::NonFinite("xdot")
    );
    assert_eq!(ekf.x()[0], 1.5);
}

#[test]
fn singular_innovation_covariance_is_an_error_and_leaves_the_filter_unchanged() {
    // The second sensor reads nothing of the state (zero row of H) and is noiseless: S is singular.
    let model = ClosureModel {
        n: 2,
        inputs: 0,
        m: 2,
        f: |x: &[f64], _: &[f64], xd: &mut [f64]| {
            xd[0] = x[1];
            xd[1] = -x[0];
        },
        a: |_: &[f64], _: &[f64], a: &mut DMatrix<f64>| {
            a[(0, 1)] = 1.0;
            a[(1, 0)] = -1.0;
        },
        h: |x: &[f64], y: &mut [f64]| {
            y[0] = x[0];
            y[1] = 0.0;
        },
        h_jacobian: |_: &[f64], h: &mut DMatrix<f64>| h[(0, 0)] = 1.0,
    };
    let mut ekf = Ekf::new(
        model,
        &[0.1, 0.0],
        &DMatrix::identity(2, 2),
        &DMatrix::zeros(2, 2),
    )
    .unwrap();
    let (x, p) = (ekf.x().clone(), ekf.p().clone());
    let r = DMatrix::from_diagonal(&DVector::from_column_slice(&[1e-2, 0.0]));
    assert_eq!(
        ekf.update(&[0.2, 0.0], &r).unwrap_err(),
        EstimateError::NotPositiveDefinite("innovation covariance S")
    );
    assert_eq!((ekf.x(), ekf.p()), (&x, &p));
    // With noise on the second sensor S is positive definite again and the same buffers serve the next update.
    let r_ok = DMatrix::from_diagonal(&DVector::from_column_slice(&[1e-2, 1e-2]));
    let innovation = ekf.update(&[0.2, 0.0], &r_ok).unwrap();
    assert!(
        (innovation.nu[0] - 0.1).abs() < 1e-15
            && innovation.nis.is_finite()
            && innovation.s[(1, 1)] == 1e-2
    );
}

#[test]
fn construction_refuses_an_indefinite_initial_covariance_and_wrong_sizes() {
    let q = DMatrix::zeros(2, 2);
    let bad_p = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    assert_eq!(
        Ekf::new(pendulum(), &[0.0, 0.0], &bad_p, &q).err(),
        Some(EstimateError::NotPositiveDefinite("initial covariance"))
    );
    assert_eq!(
        Ekf::new(pendulum(), &[0.0], &DMatrix::identity(2, 2), &q).err(),
        Some(EstimateError::Dimension("initial estimate", 2, 1))
    );
}

#[test]
fn nis_returned_by_update_is_the_innovation_quadratic_form() {
    let p0 = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.1, 0.4, 0.05, 0.0, 0.05, 0.3]);
    let q = DMatrix::identity(3, 3) * 0.01;
    let r = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
    let mut ekf = Ekf::new(lti_model(), &[0.3, -0.2, 0.1], &p0, &q).unwrap();
    ekf.predict(&[0.5], 0.05).unwrap();
    let innovation = ekf.update(&[0.9, -0.4], &r).unwrap();
    let direct = (innovation.nu.transpose()
        * innovation.s.clone().try_inverse().unwrap()
        * innovation.nu)[(0, 0)];
    assert!(
        (innovation.nis - direct).abs() <= 1e-12 * direct,
        "NIS {} vs {}",
        innovation.nis,
        direct
    );
}

#[test]
fn predict_update_and_nees_allocate_nothing() {
    let p0 = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.1, 0.4, 0.05, 0.0, 0.05, 0.3]);
    let q = DMatrix::identity(3, 3) * 0.01;
    let r = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
    let mut ekf = Ekf::new(lti_model(), &[0.3, -0.2, 0.1], &p0, &q).unwrap();
    let truth = [0.25, -0.1, 0.12];
    let before = allocations();
    let mut nis_sum = 0.0;
    for k in 0..100 {
        ekf.predict(&[0.5], 0.01).unwrap();
        nis_sum += ekf.update(&[0.3 + 0.001 * k as f64, -0.2], &r).unwrap().nis;
        nis_sum += ekf.nees(&truth).unwrap();
    }
    let count = allocations() - before;
    assert!(nis_sum.is_finite());
    assert_eq!(count, 0, "100 filter steps allocated {count} times");
}
