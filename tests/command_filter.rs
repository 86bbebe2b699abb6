//! The limits-aware two-stage law (issue 22): command filters whose derivatives are exact and whose references respect the spec's magnitude and rate bounds, the tri-rotor's Case 3 converging under its declared limits (step, from rest, circle, integral action with a 10 % modelling error), and runs without limits unchanged.

use feedlin::sim::command_filter::{channel_bounds, rates, ChannelBounds, FilterSettings};
use feedlin::sim::{simulate, Case, Config, Limits, LimitsMethod, ReferenceKind, Run};

fn tri() -> &'static dyn feedlin::Model {
    feedlin::find("trirotor").expect("trirotor is compiled in")
}

fn run(case: Case, edit: impl FnOnce(&mut Config)) -> Run {
    let m = tri();
    let mut cfg = Config::new(m, case);
    edit(&mut cfg);
    simulate(m, &cfg).expect("simulation runs")
}

/// Case 3 under the spec's limits with the command filter (the default method).
fn limited(edit: impl FnOnce(&mut Config)) -> Run {
    run(Case::TwoStage, |c| {
        c.spec_limits(tri());
        edit(c);
    })
}

/// One RK4 step of a filter channel driven by `yd(t)`.
fn rk4_step(
    s: FilterSettings,
    b: &ChannelBounds,
    x: [f64; 2],
    t: f64,
    h: f64,
    yd: &dyn Fn(f64) -> f64,
) -> [f64; 2] {
    let f = |x: [f64; 2], t: f64| {
        let r = rates(s, b, x[0], x[1], yd(t));
        [r.dx1, r.dx2]
    };
    let k1 = f(x, t);
    let k2 = f(
        [x[0] + h / 2.0 * k1[0], x[1] + h / 2.0 * k1[1]],
        t + h / 2.0,
    );
    let k3 = f(
        [x[0] + h / 2.0 * k2[0], x[1] + h / 2.0 * k2[1]],
        t + h / 2.0,
    );
    let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]], t + h);
    [
        x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
    ]
}

#[test]
fn filter_derivatives_equal_central_differences_of_its_output_while_the_bounds_clip() {
    // A servo channel's bounds, and a desired output that leaves them and moves faster than the rate bound.
    let b = ChannelBounds {
        magnitude: (-0.5, 0.5),
        rate: (-5.0, 5.0),
    };
    let s = FilterSettings::DEFAULT;
    let yd = |t: f64| 1.2 * (7.0 * t).sin() + 0.3 * (23.0 * t).cos();
    let h = 1e-5;
    let (mut x, mut t) = ([0.0, 0.0], 0.0);
    let mut hist = vec![x];
    while t < 2.0 {
        x = rk4_step(s, &b, x, t, h, &yd);
        t += h;
        hist.push(x);
    }
    let (mut clipped, mut worst1, mut worst2) = (0, 0.0f64, 0.0f64);
    for k in (1..hist.len() - 1).step_by(97) {
        let tk = k as f64 * h;
        let r = rates(s, &b, hist[k][0], hist[k][1], yd(tk));
        clipped += usize::from(r.limited);
        let fd1 = (hist[k + 1][0] - hist[k - 1][0]) / (2.0 * h);
        let fd2 = (hist[k + 1][1] - hist[k - 1][1]) / (2.0 * h);
        worst1 = worst1.max((fd1 - r.dx1).abs() / (1.0 + r.dx1.abs()));
        worst2 = worst2.max((fd2 - r.dx2).abs() / (1.0 + r.dx2.abs()));
    }
    assert!(
        clipped > 20,
        "the test must exercise the bounds ({clipped} clipped samples)"
    );
    assert!(worst1 < 1e-6, "x2 against d x1 / dt: {worst1}");
    // x2' has kinks where a bound starts or stops clipping; a central difference across one is first order.
    assert!(worst2 < 1e-3, "x2' against d x2 / dt: {worst2}");
}

#[test]
fn filtered_references_and_actuator_rates_stay_within_the_declared_magnitude_and_rate_limits() {
    let m = tri();
    let lim = Limits::from_spec(m.info());
    let bounds = channel_bounds(m.info(), &lim);
    assert!(
        bounds.iter().all(|b| b.rate.1.is_finite()),
        "trirotor.toml declares rate limits on every tracked actuator output: {bounds:?}"
    );
    for r in [limited(|_| {}), limited(|c| c.from_rest = true)] {
        let dt = r.t[1] - r.t[0];
        for k in 0..r.t.len() {
            for (i, b) in bounds.iter().enumerate() {
                let yc = r.yd[k][i];
                let tol = 1e-9 * (1.0 + b.magnitude.1.abs());
                assert!(
                    b.magnitude.0 - tol <= yc && yc <= b.magnitude.1 + tol,
                    "t = {}: y_c[{i}] = {yc} outside {:?}",
                    r.t[k],
                    b.magnitude
                );
                if k + 1 < r.t.len() {
                    // The mean rate over a sample interval is bounded by the largest rate in it.
                    let rate = (r.yd[k + 1][i] - yc) / dt;
                    let rtol = 1e-6 * b.rate.1.abs();
                    assert!(
                        b.rate.0 - rtol <= rate && rate <= b.rate.1 + rtol,
                        "t = {}: y_c[{i}]' = {rate} outside {:?}",
                        r.t[k],
                        b.rate
                    );
                    let xa_rate = (r.xa[k + 1][i] - r.xa[k][i]) / dt;
                    let (lo, hi) = lim.rate[i];
                    assert!(
                        lo - rtol <= xa_rate && xa_rate <= hi + rtol,
                        "t = {}: actuator {i} moves at {xa_rate}, outside {:?}",
                        r.t[k],
                        (lo, hi)
                    );
                }
            }
        }
        let limited_time: f64 = r.summary.filter_limited_time_s.iter().map(|p| p.1).sum();
        assert!(limited_time > 0.0, "{:?}", r.summary.filter_limited_time_s);
    }
}

fn converged(r: &Run) {
    let s = &r.summary;
    assert!(
        !s.diverged && !s.singular && s.internal_stable,
        "diverged or singular: {s:?}"
    );
    assert!(s.settling_time_s.is_some(), "not settled: {s:?}");
}

#[test]
fn case3_converges_from_trim_under_the_declared_limits_where_clipping_the_commands_does_not() {
    let filtered = limited(|_| {});
    converged(&filtered);
    let clipped = limited(|c| c.limits_method = LimitsMethod::Saturate);
    assert!(
        clipped.summary.diverged || clipped.summary.singular,
        "{:?}",
        clipped.summary
    );
}

#[test]
fn case3_converges_from_rest_under_the_declared_limits() {
    converged(&limited(|c| c.from_rest = true));
}

#[test]
fn case3_tracks_the_circle_from_a_level_start_under_the_declared_limits_within_a_tenth_of_a_metre_after_the_first_period(
) {
    // From the scenario's start tilted by 0.2 rad the circle is not flyable within +-0.5 rad servos (README, "Actuator limits").
    let m = tri();
    let r = limited(|c| {
        c.reference = ReferenceKind::Circle;
        c.t_end = 30.0;
        c.set_initial(m, "phi", 0.0).unwrap();
        c.set_initial(m, "theta", 0.0).unwrap();
    });
    let s = &r.summary;
    assert!(!s.diverged && !s.singular, "{s:?}");
    let period = feedlin::sim::Shape::default().period;
    let (mut sum, mut n) = (0.0, 0);
    for k in 0..r.t.len() {
        if r.t[k] >= period {
            sum += (3..6)
                .map(|i| (r.y[k][i] - r.y_des[k][i]).powi(2))
                .sum::<f64>();
            n += 1;
        }
    }
    let rms = (sum / n as f64).sqrt();
    assert!(rms < 0.1, "position RMS after {period} s: {rms} m");
}

#[test]
fn case3_with_integral_action_ends_within_2_cm_under_the_limits_and_a_10_percent_model_error() {
    let r = limited(|c| {
        c.integral = true;
        c.model_error(10.0);
        c.t_end = 40.0;
    });
    let s = &r.summary;
    assert!(!s.diverged && !s.singular, "{s:?}");
    assert!(
        s.final_error < 0.02,
        "final error {} at 40 s",
        s.final_error
    );
}

#[test]
fn the_limits_method_changes_nothing_without_limits_or_outside_case3() {
    for case in Case::ALL {
        if case.unsupported(tri().info()).is_some() {
            continue;
        }
        let a = run(case, |c| c.limits_method = LimitsMethod::Saturate);
        let b = run(case, |c| {
            c.limits_method = LimitsMethod::Filter;
            c.command_filter = FilterSettings { wn: 7.0, zeta: 0.3 };
        });
        assert_eq!(a.y, b.y, "case {case}");
        assert_eq!(a.ua, b.ua, "case {case}");
        assert!(b.summary.filter_limited_time_s.is_empty());
    }
    // Under limits the method is Case 3's alone.
    let m = tri();
    let with = |method| {
        run(Case::Classical, |c| {
            c.spec_limits(m);
            c.limits_method = method;
        })
    };
    assert_eq!(with(LimitsMethod::Filter).y, with(LimitsMethod::Saturate).y);
}
