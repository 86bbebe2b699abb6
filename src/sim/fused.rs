//! Case 3 with the generated typed kernels instead of the function table (issue 21's throughput): for the bundled models with the
//! two-stage law (the tri-rotor, arm_servo, arm_lagrange, pendulum_motor), the step calls `b_beta` once (instead of `b` and `beta` after `law`),
//! `b_beta_u_dot` (instead of `b_dot` and `beta_dot` and a product), `beta_factor_solve` for u' (instead of the runtime's general LU),
//! `reference_with_jacobian`, `act_b_beta` and the actuator subsystem's unrolled (pattern-specialised where emitted) solve, with the
//! parameters converted once per run instead of once per call.
//!
//! h, drive, x', f_a, G_a and act_t are the same functions as the table's, so those agree bit for bit, and u is the model's `law`
//! (b_beta, then the guarded unrolled solve) with the factorisation kept; b and beta from `b_beta`, b' + beta' u, the solves and the actuator functions agree with the table calls to
//! rounding (tested to 1e-12 relative in `tests/fused.rs`), so a fused run is not bit-identical to a table run. `simulate` uses the
//! table unless `--kernels fused`; `montecarlo` uses the fused kernels unless `--kernels table`, and its replay commands say which.

use feedlin_model::{LawError, Model};

/// The typed kernels of Case 3 for one model, with the plant's and the controller's parameters bound.
pub trait Kernels {
    /// y = h(x) (plant parameters).
    fn h(&self, x: &[f64], y: &mut [f64]);
    /// u = law(x, v) and b, beta = b_beta(x) (controller parameters); the factorisation of beta is kept for [`Kernels::u_dot`].
    fn law(
        &mut self,
        x: &[f64],
        v: &[f64],
        u: &mut [f64],
        b: &mut [f64],
        beta: &mut [f64],
    ) -> Result<(), LawError>;
    /// The outputs' top derivatives b + beta u for the applied input `u`, with b and beta of the last [`Kernels::law`] (each row summed from
    /// the first column up, then added to b).
    fn y_top(&self, u: &[f64], out: &mut [f64]);
    /// The applied input u = drive(x_a) and x' = xdot(x, u) (plant parameters).
    fn drive_xdot(&self, x: &[f64], xa: &[f64], u: &mut [f64], xdot: &mut [f64]);
    /// u' = beta^-1 (v' - b' - beta' u) along x' (controller parameters), into `rhs` (which holds v' on entry).
    fn u_dot(
        &mut self,
        x: &[f64],
        xdot: &[f64],
        u: &[f64],
        rhs: &mut [f64],
    ) -> Result<(), LawError>;
    /// y_d = reference(u) and its rate y_d' = J_ref(u) u' (each row summed from the first column up).
    fn reference(&self, u: &[f64], u_dot: &[f64], yd: &mut [f64], yd_dot: &mut [f64]);
    /// act_t, act_b and act_beta at x_a.
    fn act(&self, xa: &[f64], zeta: &mut [f64], b: &mut [f64], beta: &mut [f64]);
    /// u_a = act_beta^-1 rhs in place.
    fn act_solve(&self, beta: &[f64], rhs: &mut [f64]) -> Result<(), LawError>;
    /// f_a and G_a at x_a (plant parameters).
    fn fa_ga(&self, xa: &[f64], fa: &mut [f64], ga: &mut [f64]);
    /// The actuator rates f_a + G_a u_a at x_a (plant parameters; each row of G_a u_a summed from the first column up, then added to f_a).
    fn act_rate(&self, xa: &[f64], ua: &[f64], out: &mut [f64]);
}

/// Copies a row-major slice into a fixed-size matrix.
macro_rules! mat {
    ($s:expr, $r:expr, $c:expr) => {{
        let s: &[f64] = $s;
        nalgebra::SMatrix::<f64, $r, $c>::from_fn(|i, j| s[i * $c + j])
    }};
}

/// Writes a fixed-size matrix into a row-major slice.
#[inline(always)]
fn put<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>, out: &mut [f64]) {
    for i in 0..R {
        for j in 0..C {
            out[i * C + j] = m[(i, j)];
        }
    }
}

/// The [`Kernels`] of bundled model `$m` as type `$ty`, with `$act_solve` its solve of the actuator subsystem's beta (the
/// pattern-specialised `act_beta_solve` where the generator emits one, else the unrolled `lu_solveN`).
macro_rules! kernels {
    ($m:ident, $ty:ident, $act_solve:ident) => {
        struct $ty {
            p: feedlin_generated::$m::Params,
            pc: feedlin_generated::$m::Params,
            lu: Option<feedlin_generated::$m::BetaLu>,
            b: nalgebra::SMatrix<f64, { feedlin_generated::$m::NU }, 1>,
            beta: nalgebra::SMatrix<
                f64,
                { feedlin_generated::$m::NU },
                { feedlin_generated::$m::NU },
            >,
        }

        impl Kernels for $ty {
            fn h(&self, x: &[f64], y: &mut [f64]) {
                use feedlin_generated::$m as g;
                put(&g::h(&mat!(x, { g::NX }, 1), &self.p), y);
            }
            fn law(
                &mut self,
                x: &[f64],
                v: &[f64],
                u: &mut [f64],
                b: &mut [f64],
                beta: &mut [f64],
            ) -> Result<(), LawError> {
                use feedlin_generated::$m as g;
                // The model's law is b_beta then the unrolled guarded solve (no singular-factor guard: its det beta has none with a
                // positive exponent); beta_factor_solve is that solve keeping its factorisation, so u has the table's bits.
                let (bb, be) = g::b_beta(&mat!(x, { g::NX }, 1), &self.pc);
                put(&bb, b);
                put(&be, beta);
                self.lu = None;
                let (sol, lu) = g::beta_factor_solve(&be, &(mat!(v, { g::NU }, 1) - bb))?;
                put(&sol, u);
                self.lu = Some(lu);
                self.b = bb;
                self.beta = be;
                Ok(())
            }
            fn y_top(&self, u: &[f64], out: &mut [f64]) {
                use feedlin_generated::$m as g;
                let u: &[f64; g::NU] = u.try_into().expect("NU inputs");
                for (i, o) in out[..g::NU].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..g::NU {
                        acc += self.beta[(i, j)] * u[j];
                    }
                    *o = self.b[i] + acc;
                }
            }
            fn drive_xdot(&self, x: &[f64], xa: &[f64], u: &mut [f64], xdot: &mut [f64]) {
                use feedlin_generated::$m as g;
                let ud = g::drive(&mat!(xa, { g::NA }, 1), &self.p);
                put(&ud, u);
                put(&g::xdot(&mat!(x, { g::NX }, 1), &ud, &self.p), xdot);
            }
            fn u_dot(
                &mut self,
                x: &[f64],
                xdot: &[f64],
                u: &[f64],
                rhs: &mut [f64],
            ) -> Result<(), LawError> {
                use feedlin_generated::$m as g;
                let d = g::b_beta_u_dot(
                    &mat!(x, { g::NX }, 1),
                    &mat!(xdot, { g::NX }, 1),
                    &mat!(u, { g::NU }, 1),
                    &self.pc,
                );
                let r = mat!(rhs, { g::NU }, 1) - d;
                let sol = match &self.lu {
                    Some(lu) => lu.solve(&r)?,
                    None => {
                        let (sol, lu) = g::beta_factor_solve(&self.beta, &r)?;
                        self.lu = Some(lu);
                        sol
                    }
                };
                put(&sol, rhs);
                Ok(())
            }
            fn reference(&self, u: &[f64], u_dot: &[f64], yd: &mut [f64], yd_dot: &mut [f64]) {
                use feedlin_generated::$m as g;
                let (y, jac) = g::reference_with_jacobian(&mat!(u, { g::NU }, 1), &self.pc);
                put(&y, yd);
                let u_dot: &[f64; g::NU] = u_dot.try_into().expect("NU inputs");
                for (i, o) in yd_dot[..g::NUA].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..g::NU {
                        acc += jac[(i, j)] * u_dot[j];
                    }
                    *o = acc;
                }
            }
            fn act(&self, xa: &[f64], zeta: &mut [f64], b: &mut [f64], beta: &mut [f64]) {
                use feedlin_generated::$m as g;
                let xa = mat!(xa, { g::NA }, 1);
                put(&g::act_t(&xa, &self.pc), zeta);
                let (ab, abeta) = g::act_b_beta(&xa, &self.pc);
                put(&ab, b);
                put(&abeta, beta);
            }
            fn act_solve(&self, beta: &[f64], rhs: &mut [f64]) -> Result<(), LawError> {
                use feedlin_generated::$m as g;
                let s = g::$act_solve(
                    &mat!(beta, { g::NUA }, { g::NUA }),
                    &mat!(rhs, { g::NUA }, 1),
                )?;
                put(&s, rhs);
                Ok(())
            }
            fn fa_ga(&self, xa: &[f64], fa: &mut [f64], ga: &mut [f64]) {
                use feedlin_generated::$m as g;
                let xa = mat!(xa, { g::NA }, 1);
                put(&g::fa(&xa, &self.p), fa);
                put(&g::ga(&xa, &self.p), ga);
            }
            fn act_rate(&self, xa: &[f64], ua: &[f64], out: &mut [f64]) {
                use feedlin_generated::$m as g;
                let xa = mat!(xa, { g::NA }, 1);
                let (fa, ga) = (g::fa(&xa, &self.p), g::ga(&xa, &self.p));
                let ua: &[f64; g::NUA] = ua.try_into().expect("NUA actuator inputs");
                for (i, o) in out[..g::NA].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..g::NUA {
                        acc += ga[(i, j)] * ua[j];
                    }
                    *o = fa[i] + acc;
                }
            }
        }
    };
}

/// The bundled models with the two-stage law: (module, type, actuator solve). Each law is `b_beta` then the unrolled solve, without a
/// singular-factor guard (no state-dependent factor of det beta with a positive exponent), which [`Kernels::law`] repeats.
macro_rules! bundled_kernels {
    ($(($m:ident, $ty:ident, $act_solve:ident)),* $(,)?) => {
        $(kernels!($m, $ty, $act_solve);)*

        /// The fused Case 3 kernels of `model` with these parameters, where the model has them (a bundled model with the two-stage law:
        /// recognised by its compiled description, so a downstream model of the same name is another model); None otherwise.
        pub fn kernels(model: &dyn Model, plant: &[f64], ctrl: &[f64]) -> Option<Box<dyn Kernels>> {
            $(
                if std::ptr::eq(model.info(), feedlin_generated::$m::ThisModel.info()) {
                    return Some(Box::new($ty {
                        p: feedlin_generated::$m::Params::from_slice(plant),
                        pc: feedlin_generated::$m::Params::from_slice(ctrl),
                        lu: None,
                        b: Default::default(),
                        beta: Default::default(),
                    }));
                }
            )*
            None
        }
    };
}

bundled_kernels!(
    (trirotor, Trirotor, act_beta_solve),
    (arm_servo, ArmServo, act_beta_solve),
    (arm_lagrange, ArmLagrange, act_beta_solve),
    (pendulum_motor, PendulumMotor, lu_solve1),
);
