//! The two-stage law's typed kernels (Case 3's step, and Case 1's law and x', without the function table), which the generator emits for every model with an actuator subsystem and a reference map.

use crate::LawError;

/// The kernels of one step of the two-stage law (and of the plant-only Case 1: `h`, `law`, `xdot`), with the plant's and the controller's
/// parameters bound, for a simulation that calls them in this order per evaluation: [`law`](TwoStageKernels::law), [`drive_xdot`](TwoStageKernels::drive_xdot), [`y_top`](TwoStageKernels::y_top),
/// [`u_dot`](TwoStageKernels::u_dot), [`reference`](TwoStageKernels::reference), [`act`](TwoStageKernels::act), [`act_solve`](TwoStageKernels::act_solve).
///
/// Why it exists: the function table evaluates b and beta (then b' and beta') as separate functions and factors beta in the runtime's general
/// solve; these kernels evaluate b and beta together, factor beta once per evaluation and reuse the factors for u', at compile-time sizes.
/// h, drive, x', f_a, G_a and act_t are the table's functions, so those give the table's bits. u is the model's `law` (its guard, then
/// `b_beta` and its unrolled solve) bit for bit, except where beta = L(x) K with a constant K (the inputs enter through a constant G): there
/// K is inverted once per parameter set (by its guarded solve) and only L is factored per evaluation, which agrees with the law to rounding. The rest agree with the table to rounding.
///
/// Slices have the model's sizes (states, inputs, actuator states and inputs); a wrong length panics.
pub trait TwoStageKernels {
    /// y = h(x) (plant parameters).
    fn h(&self, x: &[f64], y: &mut [f64]);
    /// u = law(x, v) (controller parameters), with b, beta and beta's factorisation kept for [`TwoStageKernels::y_top`] and [`TwoStageKernels::u_dot`].
    fn law(&mut self, x: &[f64], v: &[f64], u: &mut [f64]) -> Result<(), LawError>;
    /// The outputs' top derivatives b + beta u for the applied input `u`, with b and beta of the last [`TwoStageKernels::law`].
    fn y_top(&self, u: &[f64], out: &mut [f64]);
    /// x' = xdot(x, u) for a given plant input (plant parameters): Case 1, where the law's u is applied directly.
    fn xdot(&self, x: &[f64], u: &[f64], out: &mut [f64]);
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
    /// act_t and act_b at x_a (controller parameters), with act_beta kept for [`TwoStageKernels::act_solve`].
    fn act(&mut self, xa: &[f64], zeta: &mut [f64], b: &mut [f64]);
    /// u_a = act_beta^-1 rhs in place with the act_beta of the last [`TwoStageKernels::act`] at this `xa`, by the actuator law's solve (and its
    /// guard where it has one).
    fn act_solve(&self, xa: &[f64], rhs: &mut [f64]) -> Result<(), LawError>;
    /// act_beta of the last [`TwoStageKernels::act`], row-major.
    fn act_beta(&self, beta: &mut [f64]);
    /// f_a and G_a at x_a (plant parameters).
    fn fa_ga(&self, xa: &[f64], fa: &mut [f64], ga: &mut [f64]);
    /// The actuator rates f_a + G_a u_a at x_a (plant parameters; each row of G_a u_a summed from the first column up, then added to f_a).
    fn act_rate(&self, xa: &[f64], ua: &[f64], out: &mut [f64]);
}
