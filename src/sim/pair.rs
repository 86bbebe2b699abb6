//! Two campaign runs stepped together on the model's two-lane kernels ([`simulate_pair`]): the same results as two [`simulate`] calls,
//! for about half the instructions per run.

use super::closed::{self, Closed};
#[cfg(doc)]
use super::simulate;
use super::{check_case, det_sign_check, initial_state, scenario, setup, Samples, OVERFLOW_BOUND};
use super::{Case, Config, Integrator, Run, Scenario};
use crate::integrate::{rk4_pair, Span};
use feedlin_model::{Model, TwoStageKernels, TwoStageKernels2, F2};

/// Two runs stepped together on the model's two-lane kernels ([`closed::Closed2`], [`crate::integrate::rk4_pair`]): each run's result is
/// exactly what [`simulate`] gives it (the same bits in every sample, so the same summary). None where the pair cannot run that way (not the
/// fused Case 3 path with RK4 and no limits, different controllers or step settings, a model without two-lane kernels) or where either run
/// ends before `t_end` (diverged, singular): then run each with [`simulate`].
pub fn simulate_pair(model: &dyn Model, cfgs: [&Config; 2]) -> Option<[Result<Run, String>; 2]> {
    let info = model.info();
    let [c0, c1] = cfgs;
    let stepping = |c: &Config| {
        Closed::wants_kernels(info, c)
            && c.case == Case::TwoStage
            && c.sample_rate.is_none()
            && c.integrator == Integrator::Rk4
    };
    let same_grid = c0.dt.to_bits() == c1.dt.to_bits()
        && c0.t_end.to_bits() == c1.t_end.to_bits()
        && c0.output_dt.to_bits() == c1.output_dt.to_bits();
    if !(stepping(c0) && stepping(c1) && same_grid) {
        return None;
    }
    check_case(info, c0).ok()?;
    check_case(info, c1).ok()?;
    let (sc0, sc1) = (scenario(model, c0).ok()?, scenario(model, c1).ok()?);
    let mut out = None;
    model.with_two_stage_kernels(&c0.plant_params, &c0.ctrl_params, &mut |k0| {
        model.with_two_stage_kernels(&c1.plant_params, &c1.ctrl_params, &mut |k1| {
            let (p, c) = (
                [&c0.plant_params[..], &c1.plant_params],
                [&c0.ctrl_params[..], &c1.ctrl_params],
            );
            model.with_two_stage_kernels2(p, c, &mut |kl| {
                out = pair_with(model, cfgs, [&sc0, &sc1], [&mut *k0, &mut *k1], kl);
            });
        });
    });
    out
}

/// [`simulate_pair`] with both runs' kernels and the two-lane ones.
fn pair_with<'a>(
    model: &'a dyn Model,
    [c0, c1]: [&'a Config; 2],
    [sc0, sc1]: [&Scenario; 2],
    [k0, k1]: [&'a mut dyn TwoStageKernels; 2],
    kl: &'a mut dyn TwoStageKernels2,
) -> Option<[Result<Run, String>; 2]> {
    let cl0 = setup(model, c0, sc0, Some(k0)).ok()?;
    let cl1 = setup(model, c1, sc1, Some(k1)).ok()?;
    let (mut s0, mut s1) = (
        initial_state(&cl0, sc0).ok()?,
        initial_state(&cl1, sc1).ok()?,
    );
    cl0.filter_init(&mut s0).ok()?;
    cl1.filter_init(&mut s1).ok()?;
    let lanes = closed::Closed2::new([&cl0, &cl1], kl)?;
    let mut samples = [Samples::new(&cl0, sc0), Samples::new(&cl1, sc1)];
    let mut last_det = [None, None];
    let cls = [&cl0, &cl1];
    // rk4_pair calls this right after the right-hand side at (t, both lanes' states), so the controller's signals are the lanes' last ones.
    let mut on_sample = |k: usize, t: f64, s: &[f64]| {
        let mut fill = |b: &mut closed::Buf| {
            lanes.signals(k, s, b);
            Ok(())
        };
        samples[k].record_with(cls[k], t, s, &mut fill).is_ok()
            && det_sign_check(cls[k], &mut last_det[k], t, s).is_ok()
    };
    let mut span = Span::new(0.0, c0.t_end, c0.output_dt);
    span.max_abs = OVERFLOW_BOUND;
    let mut rhs = |t: f64, s: &[F2], ds: &mut [F2]| lanes.rhs(t, s, ds).is_ok();
    if !rk4_pair(&mut rhs, [&s0, &s1], &span, c0.dt, &mut on_sample) {
        return None;
    }
    let [a, b] = samples;
    Some([
        a.finish(&cl0, sc0, None, None),
        b.finish(&cl1, sc1, None, None),
    ])
}
