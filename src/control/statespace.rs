//! Continuous LTI systems in state-space form: evaluation, series and feedback connection, integrator chains, transfer functions and eigenvalues.
//!
//! The outer linear controllers of feedlin run as state-space systems next to the nonlinear
//! plant. [`StateSpace::output_rate`] gives the controller output's time derivative
//! analytically, which the two-stage method needs for u' (DESIGN.md section 1) instead of a
//! numerical difference.

use nalgebra::{Complex, DMatrix, DVector};
use std::fmt;

/// A dimension mismatch or an ill-formed description.
#[derive(Debug, Clone, PartialEq)]
pub enum StateSpaceError {
    /// Matrix or vector sizes do not fit together; the message says which.
    Dimension(String),
    /// A transfer function or system that cannot be realised; the message says why.
    Invalid(String),
    /// A matrix that had to be inverted is singular; the message says which.
    Singular(String),
    /// The eigenvalue iteration did not converge.
    Eigen,
}

impl fmt::Display for StateSpaceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StateSpaceError::Dimension(m) => write!(f, "dimension mismatch: {m}"),
            StateSpaceError::Invalid(m) => write!(f, "invalid system: {m}"),
            StateSpaceError::Singular(m) => write!(f, "singular matrix: {m}"),
            StateSpaceError::Eigen => write!(f, "eigenvalue iteration did not converge"),
        }
    }
}

impl std::error::Error for StateSpaceError {}

/// Eigenvalues of a real square matrix, from nalgebra's real Schur form.
///
/// Uses `Schur::try_new` with an iteration cap, so a matrix the QR iteration cannot handle
/// gives an error rather than a hang or a panic.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, StateSpaceError> {
    if !m.is_square() {
        return Err(StateSpaceError::Dimension(format!(
            "eigenvalues of a {}x{} matrix",
            m.nrows(),
            m.ncols()
        )));
    }
    if m.nrows() == 0 {
        return Ok(Vec::new());
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Err(StateSpaceError::Invalid(
            "matrix has non-finite entries".into(),
        ));
    }
    // nalgebra's QR iteration sometimes fails to deflate at machine epsilon (Hamiltonians of integrator chains do this);
    // a tolerance relative to the matrix norm still gives eigenvalues accurate to about 1e-13 of it.
    let cap = 1000 * m.nrows().max(10);
    let scale = m.norm().max(f64::MIN_POSITIVE);
    let schur = nalgebra::linalg::Schur::try_new(m.clone(), f64::EPSILON, cap)
        .or_else(|| nalgebra::linalg::Schur::try_new(m.clone(), 1e-13 * scale, cap))
        .or_else(|| {
            // Last resort: an orthogonal similarity (a Householder reflection) leaves the eigenvalues unchanged but breaks the exact structure the shifts stall on.
            let n = m.nrows();
            let v = nalgebra::DVector::from_fn(n, |i, _| 1.0 + 0.37 * i as f64);
            let h = DMatrix::identity(n, n) - (&v * v.transpose()) * (2.0 / v.norm_squared());
            nalgebra::linalg::Schur::try_new(&h * m * &h, 1e-13 * scale, cap)
        })
        .ok_or(StateSpaceError::Eigen)?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Largest real part of the eigenvalues; the system is Hurwitz when this is negative.
pub fn spectral_abscissa(m: &DMatrix<f64>) -> Result<f64, StateSpaceError> {
    Ok(eigenvalues(m)?
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// x' = A x + B u, y = C x + D u.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// State matrix, nx by nx.
    pub a: DMatrix<f64>,
    /// Input matrix, nx by nu.
    pub b: DMatrix<f64>,
    /// Output matrix, ny by nx.
    pub c: DMatrix<f64>,
    /// Feedthrough, ny by nu.
    pub d: DMatrix<f64>,
}

fn check_len(what: &str, got: usize, want: usize) -> Result<(), StateSpaceError> {
    if got == want {
        Ok(())
    } else {
        Err(StateSpaceError::Dimension(format!(
            "{what} has length {got}, expected {want}"
        )))
    }
}

impl StateSpace {
    /// Checks that the four matrices fit together.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> Result<Self, StateSpaceError> {
        let sys = StateSpace { a, b, c, d };
        sys.validate()?;
        Ok(sys)
    }

    /// Checks that the matrices fit together. The fields are public, so every operation
    /// re-checks instead of trusting construction through [`StateSpace::new`]; that keeps a
    /// hand-built bad system an error rather than a panic inside nalgebra.
    pub fn validate(&self) -> Result<(), StateSpaceError> {
        let (a, b, c, d) = (&self.a, &self.b, &self.c, &self.d);
        let nx = a.nrows();
        let ok = a.ncols() == nx
            && b.nrows() == nx
            && c.ncols() == nx
            && d.nrows() == c.nrows()
            && d.ncols() == b.ncols();
        if ok {
            Ok(())
        } else {
            Err(StateSpaceError::Dimension(format!(
                "A {}x{}, B {}x{}, C {}x{}, D {}x{}",
                a.nrows(),
                a.ncols(),
                b.nrows(),
                b.ncols(),
                c.nrows(),
                c.ncols(),
                d.nrows(),
                d.ncols()
            )))
        }
    }

    /// A static gain y = D u with no states.
    pub fn gain(d: DMatrix<f64>) -> Self {
        let (ny, nu) = d.shape();
        StateSpace {
            a: DMatrix::zeros(0, 0),
            b: DMatrix::zeros(0, nu),
            c: DMatrix::zeros(ny, 0),
            d,
        }
    }

    /// Number of states.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs.
    pub fn nu(&self) -> usize {
        self.b.ncols()
    }

    /// Number of outputs.
    pub fn ny(&self) -> usize {
        self.c.nrows()
    }

    fn check_xu(&self, x: &DVector<f64>, u: &DVector<f64>) -> Result<(), StateSpaceError> {
        self.validate()?;
        check_len("state", x.len(), self.nx())?;
        check_len("input", u.len(), self.nu())
    }

    /// x' = A x + B u.
    pub fn deriv(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
    ) -> Result<DVector<f64>, StateSpaceError> {
        self.check_xu(x, u)?;
        Ok(&self.a * x + &self.b * u)
    }

    /// y = C x + D u.
    pub fn output(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
    ) -> Result<DVector<f64>, StateSpaceError> {
        self.check_xu(x, u)?;
        Ok(&self.c * x + &self.d * u)
    }

    /// y' = C (A x + B u) + D u', exact for a known input rate.
    pub fn output_rate(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        u_dot: &DVector<f64>,
    ) -> Result<DVector<f64>, StateSpaceError> {
        self.check_xu(x, u)?;
        check_len("input rate", u_dot.len(), self.nu())?;
        Ok(&self.c * (&self.a * x + &self.b * u) + &self.d * u_dot)
    }

    /// `first` then `second`: u -> first -> second -> y, state [x_first; x_second].
    pub fn series(first: &StateSpace, second: &StateSpace) -> Result<Self, StateSpaceError> {
        first.validate()?;
        second.validate()?;
        if first.ny() != second.nu() {
            return Err(StateSpaceError::Dimension(format!(
                "series: first has {} outputs, second has {} inputs",
                first.ny(),
                second.nu()
            )));
        }
        let (n1, n2) = (first.nx(), second.nx());
        let n = n1 + n2;
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((0, 0), (n1, n1)).copy_from(&first.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&second.b * &first.c));
        a.view_mut((n1, n1), (n2, n2)).copy_from(&second.a);
        let mut b = DMatrix::zeros(n, first.nu());
        b.view_mut((0, 0), (n1, first.nu())).copy_from(&first.b);
        b.view_mut((n1, 0), (n2, first.nu()))
            .copy_from(&(&second.b * &first.d));
        let mut c = DMatrix::zeros(second.ny(), n);
        c.view_mut((0, 0), (second.ny(), n1))
            .copy_from(&(&second.d * &first.c));
        c.view_mut((0, n1), (second.ny(), n2)).copy_from(&second.c);
        let d = &second.d * &first.d;
        StateSpace::new(a, b, c, d)
    }

    /// Closed loop of `plant` with `controller` in positive feedback, v = K (y - r).
    ///
    /// Input r, output y, state [x_plant; x_controller]. The algebraic loop through both
    /// feedthroughs is solved exactly, so a controller with D != 0 is fine unless
    /// I - D_K D_G is singular (an ill-posed loop).
    pub fn feedback_positive(
        plant: &StateSpace,
        controller: &StateSpace,
    ) -> Result<Self, StateSpaceError> {
        plant.validate()?;
        controller.validate()?;
        let (ny, nu) = (plant.ny(), plant.nu());
        if controller.nu() != ny || controller.ny() != nu {
            return Err(StateSpaceError::Dimension(format!(
                "feedback: plant is {ny}x{nu}, controller is {}x{}",
                controller.ny(),
                controller.nu()
            )));
        }
        let (np, nk) = (plant.nx(), controller.nx());
        // v = M (C_K x_k + D_K C_G x_p - D_K r), with M = (I - D_K D_G)^-1.
        let m = (DMatrix::identity(nu, nu) - &controller.d * &plant.d)
            .try_inverse()
            .ok_or_else(|| StateSpaceError::Singular("I - D_K D_G (ill-posed loop)".into()))?;
        let v_xp = &m * &controller.d * &plant.c;
        let v_xk = &m * &controller.c;
        let v_r = -(&m * &controller.d);
        // e = y - r = C_G x_p + D_G v - r.
        let e_xp = &plant.c + &plant.d * &v_xp;
        let e_xk = &plant.d * &v_xk;
        let e_r = &plant.d * &v_r - DMatrix::identity(ny, ny);

        let n = np + nk;
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((0, 0), (np, np))
            .copy_from(&(&plant.a + &plant.b * &v_xp));
        a.view_mut((0, np), (np, nk)).copy_from(&(&plant.b * &v_xk));
        a.view_mut((np, 0), (nk, np))
            .copy_from(&(&controller.b * &e_xp));
        a.view_mut((np, np), (nk, nk))
            .copy_from(&(&controller.a + &controller.b * &e_xk));
        let mut b = DMatrix::zeros(n, ny);
        b.view_mut((0, 0), (np, ny)).copy_from(&(&plant.b * &v_r));
        b.view_mut((np, 0), (nk, ny))
            .copy_from(&(&controller.b * &e_r));
        let mut c = DMatrix::zeros(ny, n);
        c.view_mut((0, 0), (ny, np))
            .copy_from(&(&plant.c + &plant.d * &v_xp));
        c.view_mut((0, np), (ny, nk)).copy_from(&(&plant.d * &v_xk));
        let d = &plant.d * &v_r;
        StateSpace::new(a, b, c, d)
    }

    /// Brunovsky chain of r integrators, y^(r) = u: states (y, y', ..., y^(r-1)).
    pub fn integrator_chain(r: usize) -> Self {
        let mut a = DMatrix::zeros(r, r);
        for i in 0..r.saturating_sub(1) {
            a[(i, i + 1)] = 1.0;
        }
        let mut b = DMatrix::zeros(r, 1);
        let mut c = DMatrix::zeros(1, r);
        if r > 0 {
            b[(r - 1, 0)] = 1.0;
            c[(0, 0)] = 1.0;
        }
        let d = DMatrix::from_element(1, 1, if r == 0 { 1.0 } else { 0.0 });
        StateSpace { a, b, c, d }
    }

    /// SISO transfer function num(s)/den(s) in controllable canonical form.
    ///
    /// Coefficients are highest power first; leading zeros are ignored. The states are
    /// w, w', ..., w^(n-1) of w = u / den(s), so for num = 1, den = s^r this is
    /// [`StateSpace::integrator_chain`].
    pub fn from_transfer_function(num: &[f64], den: &[f64]) -> Result<Self, StateSpaceError> {
        let trim =
            |p: &[f64]| -> Vec<f64> { p.iter().copied().skip_while(|&c| c == 0.0).collect() };
        let (num, den) = (trim(num), trim(den));
        if num.iter().chain(&den).any(|c| !c.is_finite()) {
            return Err(StateSpaceError::Invalid("non-finite coefficient".into()));
        }
        if den.is_empty() {
            return Err(StateSpaceError::Invalid("denominator is zero".into()));
        }
        let n = den.len() - 1;
        if num.len() > den.len() {
            return Err(StateSpaceError::Invalid(
                "improper transfer function".into(),
            ));
        }
        let lead = den[0];
        // Ascending coefficients, den monic.
        let a_asc: Vec<f64> = den.iter().rev().map(|c| c / lead).collect();
        let mut b_asc = vec![0.0; n + 1];
        for (i, c) in num.iter().rev().enumerate() {
            b_asc[i] = c / lead;
        }
        let d0 = b_asc[n];
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n.saturating_sub(1) {
            a[(i, i + 1)] = 1.0;
        }
        let mut b = DMatrix::zeros(n, 1);
        let mut c = DMatrix::zeros(1, n);
        if n > 0 {
            for j in 0..n {
                a[(n - 1, j)] = -a_asc[j];
                // Strictly proper part: num - d0 den.
                c[(0, j)] = b_asc[j] - d0 * a_asc[j];
            }
            b[(n - 1, 0)] = 1.0;
        }
        StateSpace::new(a, b, c, DMatrix::from_element(1, 1, d0))
    }

    /// Transfer matrix C (sI - A)^-1 B + D at a complex frequency s.
    pub fn transfer_at(&self, s: Complex<f64>) -> Result<DMatrix<Complex<f64>>, StateSpaceError> {
        self.validate()?;
        let n = self.nx();
        let cx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
        let si_a = DMatrix::<Complex<f64>>::identity(n, n) * s - cx(&self.a);
        let x = si_a
            .lu()
            .solve(&cx(&self.b))
            .ok_or_else(|| StateSpaceError::Singular(format!("sI - A at s = {s}")))?;
        Ok(cx(&self.c) * x + cx(&self.d))
    }

    /// Steady-state gain -C A^-1 B + D.
    pub fn dc_gain(&self) -> Result<DMatrix<f64>, StateSpaceError> {
        self.validate()?;
        let x = self
            .a
            .clone()
            .lu()
            .solve(&self.b)
            .ok_or_else(|| StateSpaceError::Singular("A (pole at s = 0)".into()))?;
        Ok(&self.d - &self.c * x)
    }

    /// Eigenvalues of A.
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, StateSpaceError> {
        eigenvalues(&self.a)
    }

    /// True when every pole has a negative real part.
    pub fn is_stable(&self) -> Result<bool, StateSpaceError> {
        Ok(self.nx() == 0 || spectral_abscissa(&self.a)? < 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly_at(p: &[f64], s: Complex<f64>) -> Complex<f64> {
        p.iter().fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
    }

    fn siso(m: &DMatrix<Complex<f64>>) -> Complex<f64> {
        m[(0, 0)]
    }

    #[test]
    fn transfer_function_realisation_matches_polynomial_ratio() {
        let num = [2.0, 3.0, -1.0, 4.0];
        let den = [2.0, 1.0, 5.0, 3.0];
        let sys = StateSpace::from_transfer_function(&num, &den).unwrap();
        assert_eq!(sys.nx(), 3);
        for w in [0.1, 1.0, 7.0] {
            let s = Complex::new(0.3, w);
            let want = poly_at(&num, s) / poly_at(&den, s);
            let got = siso(&sys.transfer_at(s).unwrap());
            assert!((got - want).norm() < 1e-12 * want.norm(), "w={w}");
        }
    }

    #[test]
    fn integrator_chain_is_the_realisation_of_one_over_s_to_the_r() {
        for r in 1..5 {
            let mut den = vec![0.0; r + 1];
            den[0] = 1.0;
            assert_eq!(
                StateSpace::from_transfer_function(&[1.0], &den).unwrap(),
                StateSpace::integrator_chain(r)
            );
            let s = Complex::new(0.0, 2.0);
            let g = siso(&StateSpace::integrator_chain(r).transfer_at(s).unwrap());
            assert!((g - s.powi(-(r as i32))).norm() < 1e-14);
        }
    }

    #[test]
    fn series_multiplies_transfer_functions_in_order() {
        let g1 = StateSpace::from_transfer_function(&[1.0, 2.0], &[1.0, 5.0]).unwrap();
        let g2 = StateSpace::from_transfer_function(&[3.0], &[1.0, 1.0, 4.0]).unwrap();
        let g = StateSpace::series(&g1, &g2).unwrap();
        let s = Complex::new(0.1, 1.3);
        let want = siso(&g1.transfer_at(s).unwrap()) * siso(&g2.transfer_at(s).unwrap());
        assert!((siso(&g.transfer_at(s).unwrap()) - want).norm() < 1e-12);
    }

    #[test]
    fn positive_feedback_loop_matches_closed_form() {
        // Plant 1/s with v = -k (y - r) has y/r = k / (s + k): pole at -k, unit DC gain.
        let k = 3.0;
        let cl = StateSpace::feedback_positive(
            &StateSpace::integrator_chain(1),
            &StateSpace::gain(DMatrix::from_element(1, 1, -k)),
        )
        .unwrap();
        let p = cl.poles().unwrap();
        assert!((p[0] - Complex::new(-k, 0.0)).norm() < 1e-14);
        assert!((cl.dc_gain().unwrap()[(0, 0)] - 1.0).abs() < 1e-14);
    }

    #[test]
    fn positive_feedback_with_feedthrough_on_both_sides_matches_frequency_response() {
        let g = StateSpace::from_transfer_function(&[1.0, 2.0], &[1.0, 3.0]).unwrap();
        let k = StateSpace::from_transfer_function(&[-2.0, -1.0], &[1.0, 4.0]).unwrap();
        let cl = StateSpace::feedback_positive(&g, &k).unwrap();
        let s = Complex::new(0.2, 0.7);
        let (gs, ks) = (
            siso(&g.transfer_at(s).unwrap()),
            siso(&k.transfer_at(s).unwrap()),
        );
        // y = G K (y - r)  =>  y / r = -G K / (1 - G K).
        let want = -gs * ks / (Complex::new(1.0, 0.0) - gs * ks);
        assert!((siso(&cl.transfer_at(s).unwrap()) - want).norm() < 1e-12);
    }

    #[test]
    fn output_rate_equals_derivative_of_output_along_the_trajectory() {
        let sys = StateSpace::from_transfer_function(&[1.0, 0.5, 2.0], &[1.0, 2.0, 3.0]).unwrap();
        let x = DVector::from_vec(vec![0.3, -0.2]);
        let u = |t: f64| DVector::from_element(1, (2.0 * t).sin());
        let (t, h) = (0.4, 1e-5);
        let xdot = sys.deriv(&x, &u(t)).unwrap();
        let y = |dt: f64| sys.output(&(&x + &xdot * dt), &u(t + dt)).unwrap()[0];
        let fd = (y(h) - y(-h)) / (2.0 * h);
        let exact = sys
            .output_rate(&x, &u(t), &DVector::from_element(1, 2.0 * (2.0 * t).cos()))
            .unwrap()[0];
        assert!((fd - exact).abs() < 1e-8, "fd {fd} exact {exact}");
    }

    #[test]
    fn mismatched_dimensions_are_errors() {
        let sys = StateSpace::integrator_chain(2);
        assert!(sys.deriv(&DVector::zeros(3), &DVector::zeros(1)).is_err());
        assert!(StateSpace::new(
            DMatrix::zeros(2, 2),
            DMatrix::zeros(3, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1)
        )
        .is_err());
        assert!(StateSpace::from_transfer_function(&[1.0, 0.0, 0.0], &[1.0, 1.0]).is_err());
        assert!(StateSpace::series(&sys, &StateSpace::gain(DMatrix::zeros(1, 2))).is_err());
        // Public fields allow a hand-built inconsistent system; it must be an error, not a panic.
        let bad = StateSpace {
            b: DMatrix::zeros(3, 1),
            ..sys.clone()
        };
        assert!(bad.deriv(&DVector::zeros(2), &DVector::zeros(1)).is_err());
        assert!(bad.transfer_at(Complex::new(0.0, 1.0)).is_err());
        assert!(StateSpace::series(&bad, &sys).is_err());
    }
}
