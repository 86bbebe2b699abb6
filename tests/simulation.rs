//! Simulation properties beyond the paper's claims: the two integrators agree, and the two-stage loop tolerates a modelling error without diverging.

use feedlin::sim::{simulate, Case, Config, Integrator};

fn tri() -> &'static dyn feedlin::Model {
    feedlin::find("trirotor").expect("trirotor is compiled in")
}

#[test]
fn adaptive_dormand_prince_and_fixed_step_rk4_give_the_same_case3_trajectory() {
    let m = tri();
    let mut a = Config::new(m, Case::TwoStage);
    a.t_end = 5.0;
    let mut b = a.clone();
    b.integrator = Integrator::Dp45 { rtol: 1e-9 };
    let (ra, rb) = (simulate(m, &a).unwrap(), simulate(m, &b).unwrap());
    assert_eq!(ra.t.len(), rb.t.len());
    let worst =
        ra.y.iter()
            .zip(&rb.y)
            .flat_map(|(p, q)| p.iter().zip(q).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
    assert!(worst < 1e-6, "RK4 and DP45 outputs differ by {worst}");
}

#[test]
fn with_parameter_errors_up_to_ten_percent_the_two_stage_loop_stays_bounded_and_its_offset_grows_linearly(
) {
    // The controller believes every parameter (g, mass, inertias, rotor constants, actuator lags) off by pct from the simulated plant's.
    // The reference LSDP weights have no integral action, so a modelling error leaves a steady offset proportional to it.
    let m = tri();
    let offset = |pct: f64| {
        let mut cfg = Config::new(m, Case::TwoStage);
        cfg.model_error(pct);
        let r = simulate(m, &cfg).unwrap();
        assert!(
            !r.summary.diverged && !r.summary.singular,
            "{pct} %: {:?}",
            r.summary.message
        );
        r.summary.final_error
    };
    let (e1, e5, e10) = (offset(1.0), offset(5.0), offset(10.0));
    let exact = simulate(m, &Config::new(m, Case::TwoStage))
        .unwrap()
        .summary
        .final_error;
    assert!(
        exact < e1 && e1 < e5 && e5 < e10,
        "offsets {exact} {e1} {e5} {e10}"
    );
    let ratio = e5 / e1;
    assert!(
        (ratio - 5.0).abs() < 1.0,
        "offset at 5 % is {ratio} times the offset at 1 %, expected about 5 (linear)"
    );
}

#[test]
fn generic_scenario_starts_at_rest_so_case1_converges_for_every_plant_without_actuators() {
    // Rest means every output derivative is zero at t = 0: the normal-form coordinates beyond the outputs vanish.
    // Models whose [scenario] sets a start or a reference (pvtol, ball_beam) do not use the generic rule.
    let generic = |m: &&&dyn feedlin::Model| {
        m.info()
            .scenario
            .is_none_or(|sc| sc.initial.is_empty() && sc.reference.is_empty())
    };
    for m in feedlin::MODELS
        .iter()
        .filter(|m| !m.info().has_actuators)
        .filter(generic)
    {
        let info = m.info();
        let cfg = Config::new(*m, Case::PlantOnly);
        let sc = feedlin::sim::scenario(*m, &cfg).unwrap();
        let t = feedlin::eval::call(
            *m,
            feedlin::Function::T(feedlin::System::Plant),
            &feedlin::Args {
                x: &sc.x0,
                p: info.param_defaults,
                ..Default::default()
            },
        )
        .unwrap();
        let mut row = 0;
        for &r in info.relative_degrees {
            assert!(
                t[row + 1..row + r].iter().all(|v| v.abs() < 1e-9),
                "{}: not at rest: {:?}",
                info.name,
                &t[row..row + r]
            );
            row += r;
        }
        let run = simulate(*m, &cfg).unwrap();
        assert!(
            !run.summary.diverged && !run.summary.singular,
            "{}: {:?}",
            info.name,
            run.summary.message
        );
        assert!(
            run.summary.final_error < 0.02 * 0.2 * 5.0,
            "{}: final error {} after a 0.2 step",
            info.name,
            run.summary.final_error
        );
    }
}
