//! Flight-engineering properties of the tri-rotor closed loop (issue 13): trajectory tracking, integral action under modelling errors, actuator limits, the sampled-data controller, and a right-hand side that does not allocate.

use feedlin::sim::{closed_loop, simulate, Case, Config, ControllerKind, ReferenceKind, Run};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts allocations per thread (tests run in parallel), so a test can show the right-hand side makes none.
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn tri() -> &'static dyn feedlin::Model {
    feedlin::find("trirotor").expect("trirotor is compiled in")
}

fn run(case: Case, edit: impl FnOnce(&mut Config)) -> Run {
    let m = tri();
    let mut cfg = Config::new(m, case);
    edit(&mut cfg);
    simulate(m, &cfg).expect("simulation runs")
}

fn worst(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |a, b| a.max(*b))
}

#[test]
fn case3_tracks_the_circle_with_rms_error_below_15_mm_and_case1_tracks_it_exactly() {
    let r = run(Case::TwoStage, |c| c.reference = ReferenceKind::Circle);
    let s = &r.summary;
    assert!(!s.diverged && !s.singular, "{s:?}");
    // The reference really is the circle of radius 1 m about (0, 0) in x, y after the 5 s blend.
    let (ix, iy) = (3, 4);
    for (t, d) in r.t.iter().zip(&r.y_des) {
        if *t >= 5.0 {
            let rad = d[ix].hypot(d[iy]);
            assert!((rad - 1.0).abs() < 1e-9, "t = {t}: radius {rad}");
        }
    }
    // Measured 8.5 mm (out_y), 6.6 mrad (out_phi); the error comes from the inner loop's start at hover trim.
    assert!(worst(&s.tracking_rms) < 0.015, "{:?}", s.tracking_rms);
    // Case 1: exact feedforward from rest, so the error stays at rounding level.
    let r1 = run(Case::PlantOnly, |c| c.reference = ReferenceKind::Circle);
    assert!(
        worst(&r1.summary.tracking_max) < 1e-9,
        "{:?}",
        r1.summary.tracking_max
    );
}

#[test]
fn a_csv_of_the_circle_tracks_like_the_analytic_circle() {
    // Sample the analytic circle reference at 100 Hz into a CSV, then run Case 3 on the CSV: the smoothing spline's derivatives must reproduce the analytic run.
    let analytic = run(Case::TwoStage, |c| c.reference = ReferenceKind::Circle);
    let names = tri().info().output_names;
    let mut text = format!("t,{}\n", names.join(","));
    for (t, d) in analytic.t.iter().zip(&analytic.y_des) {
        let cells: Vec<String> = d.iter().map(|v| format!("{v:.12e}")).collect();
        text.push_str(&format!("{t},{}\n", cells.join(",")));
    }
    let dir = std::env::temp_dir().join(format!("feedlin-tracking-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("circle.csv");
    std::fs::write(&path, text).unwrap();
    let sampled = run(Case::TwoStage, |c| c.reference = ReferenceKind::Csv(path));
    let (a, b) = (
        &analytic.summary.tracking_rms,
        &sampled.summary.tracking_rms,
    );
    for i in 0..a.len() {
        assert!(
            (a[i] - b[i]).abs() < 0.1 * a[i] + 1e-4,
            "output {i}: {} vs {}",
            a[i],
            b[i]
        );
    }
}

#[test]
fn integral_action_removes_case3_offset_under_ten_percent_model_error() {
    // Without integral action the offset is 6.07 m at 15 s (README); the LSDP loop with the integrator settles in about 22 s, so both run 40 s.
    let long = |integral: bool| {
        run(Case::TwoStage, |c| {
            c.model_error(10.0);
            c.integral = integral;
            c.t_end = 40.0;
        })
        .summary
    };
    let (with, without) = (long(true), long(false));
    assert!(!with.diverged && !with.singular, "{with:?}");
    assert!(without.final_error > 1.0, "{}", without.final_error);
    // 1 % of the largest reference step (2 m).
    assert!(with.final_error < 0.02, "final error {}", with.final_error);
    // The static designs with an integral state (LQR, placement with an extra pole) settle within the default 15 s.
    for kind in [ControllerKind::Lqr, ControllerKind::Place] {
        let s = run(Case::TwoStage, |c| {
            c.model_error(10.0);
            c.integral = true;
            c.controller = kind;
        })
        .summary;
        let plain = run(Case::TwoStage, |c| {
            c.model_error(10.0);
            c.controller = kind;
        })
        .summary;
        assert!(
            s.final_error < 0.02 && plain.final_error > 0.5,
            "{kind:?}: {} vs {}",
            s.final_error,
            plain.final_error
        );
    }
}

#[test]
fn spec_limits_saturate_case3_commands_and_the_summary_reports_it() {
    let m = tri();
    // The law before issue 22 (commands clipped); the command filter is tests/command_filter.rs's.
    let r = run(Case::TwoStage, |c| {
        c.spec_limits(m);
        c.limits_method = feedlin::sim::LimitsMethod::Saturate;
    });
    let lim = feedlin::sim::Limits::from_spec(m.info());
    assert!(!lim.is_free(), "trirotor.toml declares limits");
    for ua in &r.ua {
        for (u, (lo, hi)) in ua.iter().zip(&lim.input) {
            assert!(*lo <= *u && *u <= *hi, "command {u} outside [{lo}, {hi}]");
        }
    }
    for xa in &r.xa {
        for (x, (lo, hi)) in xa.iter().zip(&lim.state) {
            assert!(*lo <= *x && *x <= *hi, "state {x} outside [{lo}, {hi}]");
        }
    }
    let sat = &r.summary.saturation_time_s;
    assert_eq!(sat.len(), 6);
    assert!(
        sat.iter().any(|(n, t)| n.starts_with("as") && *t > 0.1),
        "{sat:?}"
    );
    // Without limits nothing is reported and nothing saturates.
    assert!(run(Case::TwoStage, |_| {})
        .summary
        .saturation_time_s
        .is_empty());
}

#[test]
fn limits_that_are_never_reached_leave_case4_unchanged() {
    // From hover trim the classical law stays inside the spec's limits, so the limited run is the same run.
    let m = tri();
    let (a, b) = (
        run(Case::Classical, |c| c.spec_limits(m)),
        run(Case::Classical, |_| {}),
    );
    assert!(a.summary.saturation_time_s.iter().all(|(_, t)| *t == 0.0));
    assert_eq!(a.y, b.y);
}

#[test]
fn sampled_control_converges_to_continuous_as_the_rate_grows_and_20_hz_destabilises() {
    for case in [Case::TwoStage, Case::Classical] {
        let cont = run(case, |c| c.t_end = 5.0);
        let gap = |rate: f64| {
            let r = run(case, |c| {
                c.t_end = 5.0;
                c.sample_rate = Some(rate);
            });
            assert_eq!(cont.t.len(), r.t.len());
            cont.y
                .iter()
                .zip(&r.y)
                .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max)
        };
        let (g1, g2) = (gap(1000.0), gap(2000.0));
        // Measured 1.8e-3 m (case 3) and 4.0e-2 m (case 4, whose transient spans 7 m) at 1 kHz; a hold delays the loop by T_s / 2, so the gap is first order in T_s.
        let bound = if case == Case::TwoStage { 0.005 } else { 0.06 };
        assert!(
            g1 < bound,
            "case {case}: 1 kHz differs from continuous by {g1}"
        );
        assert!(
            (0.4..0.6).contains(&(g2 / g1)),
            "case {case}: gap {g1} at 1 kHz, {g2} at 2 kHz"
        );
        let slow = run(case, |c| c.sample_rate = Some(20.0));
        assert!(
            slow.summary.diverged,
            "case {case} at 20 Hz: {:?}",
            slow.summary
        );
    }
}

#[test]
fn closed_loop_right_hand_side_does_not_allocate() {
    let m = tri();
    for case in Case::ALL {
        let mut cfg = Config::new(m, case);
        cfg.reference = ReferenceKind::Circle;
        cfg.integral = true;
        cfg.spec_limits(m);
        let (cl, s0) = closed_loop(m, &cfg).unwrap();
        let mut dx = vec![0.0; s0.len()];
        cl.rhs(0.1, &s0, &mut dx).unwrap();
        let before = allocations();
        for k in 0..100 {
            cl.rhs(0.1 + 1e-3 * k as f64, &s0, &mut dx).unwrap();
        }
        let after = allocations();
        assert_eq!(
            after - before,
            0,
            "case {case}: {} allocations in 100 evaluations",
            after - before
        );
    }
}
