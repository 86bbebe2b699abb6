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

/// [`TwoStageKernels`] for two runs at once: every slice entry is an [`F2`](crate::F2) whose lane k belongs to run k, each run with its
/// own plant and controller parameters. Lane k computes exactly the bits that [`TwoStageKernels`] computes for run k (the same
/// operations in the same order), so a campaign may step two runs together without changing any result.
///
/// A call that fails does so when either lane would (the error is the first failing lane's): the caller then runs the two runs
/// alone, where each one fails or not as it would have.
pub trait TwoStageKernels2 {
    /// y = h(x).
    fn h(&self, x: &[crate::F2], y: &mut [crate::F2]);
    /// u = law(x, v), keeping what [`TwoStageKernels2::y_top`] and [`TwoStageKernels2::u_dot`] need.
    fn law(
        &mut self,
        x: &[crate::F2],
        v: &[crate::F2],
        u: &mut [crate::F2],
    ) -> Result<(), LawError>;
    /// b + beta u with b and beta of the last [`TwoStageKernels2::law`].
    fn y_top(&self, u: &[crate::F2], out: &mut [crate::F2]);
    /// u = drive(x_a) and x' = xdot(x, u).
    fn drive_xdot(
        &self,
        x: &[crate::F2],
        xa: &[crate::F2],
        u: &mut [crate::F2],
        xdot: &mut [crate::F2],
    );
    /// u' into `rhs` (v' on entry).
    fn u_dot(
        &mut self,
        x: &[crate::F2],
        xdot: &[crate::F2],
        u: &[crate::F2],
        rhs: &mut [crate::F2],
    ) -> Result<(), LawError>;
    /// y_d = reference(u) and y_d' = J_ref(u) u'.
    fn reference(
        &self,
        u: &[crate::F2],
        u_dot: &[crate::F2],
        yd: &mut [crate::F2],
        yd_dot: &mut [crate::F2],
    );
    /// act_t and act_b at x_a, keeping act_beta for [`TwoStageKernels2::act_solve`].
    fn act(&mut self, xa: &[crate::F2], zeta: &mut [crate::F2], b: &mut [crate::F2]);
    /// u_a = act_beta^-1 rhs in place.
    fn act_solve(&self, xa: &[crate::F2], rhs: &mut [crate::F2]) -> Result<(), LawError>;
    /// f_a + G_a u_a at x_a.
    fn act_rate(&self, xa: &[crate::F2], ua: &[crate::F2], out: &mut [crate::F2]);
}
