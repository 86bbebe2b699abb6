//! The two-lane kernels (`feedlin_model::TwoStageKernels2`, emitted as `lanes::Kernels2` by codegen/src/backend/rust/kernels.rs) of every bundled
//! model that has the two-stage law, against two f64 kernel sets: lane k of every result is bit for bit run k's f64 result, with each lane's
//! own plant and controller parameters, at random states, through the whole step in the order a simulation calls it.

use feedlin_model::{Rng, TwoStageKernels, TwoStageKernels2, F2};

fn lanes_of(a: &[f64], b: &[f64]) -> Vec<F2> {
    a.iter().zip(b).map(|(&a, &b)| F2::new(a, b)).collect()
}

/// Lane k of a lane slice.
fn lane(v: &[F2], k: usize) -> Vec<f64> {
    v.iter().map(|x| x.lane(k)).collect()
}

fn same_bits(what: &str, lanes: &[F2], k: usize, scalar: &[f64]) {
    let l = lane(lanes, k);
    assert_eq!(
        l.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        scalar.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        "{what}, lane {k}: {l:?} vs {scalar:?}"
    );
}

/// A parameter set 5-15 % off the defaults (as a campaign's draw).
fn dispersed(defaults: &[f64], rng: &mut Rng) -> Vec<f64> {
    defaults
        .iter()
        .map(|&p| p * rng.range(0.85, 1.15))
        .collect()
}

#[test]
fn each_lane_of_the_lane_kernels_is_the_f64_kernels_bit_for_bit() {
    let mut tested = vec![];
    for m in feedlin::MODELS {
        let info = m.info();
        if !(info.has_actuators && info.has_reference) {
            continue;
        }
        let mut rng = Rng(7);
        let d = info.param_defaults;
        let (p0, p1, c0, c1) = (
            dispersed(d, &mut rng),
            dispersed(d, &mut rng),
            d.to_vec(),
            dispersed(d, &mut rng),
        );
        let mut ran = false;
        let lent = m.with_two_stage_kernels(&p0, &c0, &mut |k0| {
            m.with_two_stage_kernels(&p1, &c1, &mut |k1| {
                m.with_two_stage_kernels2([&p0, &p1], [&c0, &c1], &mut |kl| {
                    step_matches(info, [&mut *k0, &mut *k1], kl);
                    ran = true;
                });
            });
        });
        assert!(lent && ran, "{} lends both kernel sets", info.name);
        tested.push(info.name);
    }
    assert!(tested.contains(&"trirotor"), "{tested:?}");
}

#[test]
fn parameters_of_the_wrong_length_get_no_lane_kernels() {
    let m = feedlin::find("trirotor").unwrap();
    let p = m.info().param_defaults.to_vec();
    let short = &p[1..];
    assert!(!m.with_two_stage_kernels2([&p, short], [&p, &p], &mut |_| panic!("no kernels")));
    assert!(m.with_two_stage_kernels2([&p, &p], [&p, &p], &mut |_| ()));
}

fn step_matches(
    info: &feedlin_model::ModelInfo,
    mut k: [&mut dyn TwoStageKernels; 2],
    kl: &mut dyn TwoStageKernels2,
) {
    let (nx, nu, na) = (
        info.state_names.len(),
        info.input_names.len(),
        info.actuator_state_names.len(),
    );
    let nua = info.actuator_input_names.len();
    let ny = info.output_names.len();
    let mut rng = Rng(2026);
    let name = info.name;
    let mut compared = 0;
    for it in 0..400 {
        let draw = |rng: &mut Rng, n: usize, lo: f64, hi: f64| -> Vec<f64> {
            (0..n).map(|_| rng.range(lo, hi)).collect()
        };
        // Every other state pair has one lane beyond pi/4 (the sine and cosine's range reduction), the other within it.
        let wide = if it % 2 == 0 { 0.4 } else { 1.3 };
        let xs = [
            draw(&mut rng, nx, -0.4, 0.4),
            draw(&mut rng, nx, -wide, wide),
        ];
        let zeros = vec![0.0; nu];
        let (mut u0, mut u1) = (zeros.clone(), zeros.clone());
        if k[0].law(&xs[0], &zeros, &mut u0).is_err() || k[1].law(&xs[1], &zeros, &mut u1).is_err()
        {
            // An f64 law refuses one of these states: the lane law refuses the pair.
            let mut u = vec![F2::ZERO; nu];
            let refused = kl.law(&lanes_of(&xs[0], &xs[1]), &vec![F2::ZERO; nu], &mut u);
            assert!(
                refused.is_err(),
                "{name}: the lane law refuses where a lane's f64 law does"
            );
            continue;
        }
        compared += 1;
        let xas: [Vec<f64>; 2] = core::array::from_fn(|_| {
            (0..na)
                .map(|i| {
                    if name == "trirotor" && i < 3 {
                        rng.range(400.0, 800.0)
                    } else {
                        rng.range(-0.2, 0.2)
                    }
                })
                .collect()
        });
        let vs = [draw(&mut rng, nu, -2.0, 2.0), draw(&mut rng, nu, -2.0, 2.0)];
        let vdots = [draw(&mut rng, nu, -2.0, 2.0), draw(&mut rng, nu, -2.0, 2.0)];
        let (x, xa, v) = (
            lanes_of(&xs[0], &xs[1]),
            lanes_of(&xas[0], &xas[1]),
            lanes_of(&vs[0], &vs[1]),
        );
        let z = F2::ZERO;

        let mut y = vec![z; ny];
        kl.h(&x, &mut y);
        let mut u = vec![z; nu];
        kl.law(&x, &v, &mut u).unwrap();
        let (mut ud, mut xdot) = (vec![z; nu], vec![z; nx]);
        kl.drive_xdot(&x, &xa, &mut ud, &mut xdot);
        let mut y_top = vec![z; nu];
        kl.y_top(&ud, &mut y_top);
        let mut rhs = lanes_of(&vdots[0], &vdots[1]);
        kl.u_dot(&x, &xdot, &u, &mut rhs).unwrap();
        let (mut yd, mut yd_dot) = (vec![z; nua], vec![z; nua]);
        kl.reference(&u, &rhs, &mut yd, &mut yd_dot);
        let (mut zeta, mut ab) = (vec![z; na], vec![z; nua]);
        kl.act(&xa, &mut zeta, &mut ab);
        let w = lanes_of(
            &draw(&mut rng, nua, -2.0, 2.0),
            &draw(&mut rng, nua, -2.0, 2.0),
        );
        let mut ua = w.clone();
        kl.act_solve(&xa, &mut ua).unwrap();
        let mut rate = vec![z; na];
        kl.act_rate(&xa, &ua, &mut rate);

        for (j, k) in k.iter_mut().enumerate() {
            let (x, xa) = (&xs[j], &xas[j]);
            let mut ys = vec![0.0; ny];
            k.h(x, &mut ys);
            same_bits("h", &y, j, &ys);
            let mut us = vec![0.0; nu];
            k.law(x, &vs[j], &mut us).unwrap();
            same_bits("law", &u, j, &us);
            let (mut uds, mut xdots) = (vec![0.0; nu], vec![0.0; nx]);
            k.drive_xdot(x, xa, &mut uds, &mut xdots);
            same_bits("drive", &ud, j, &uds);
            same_bits("xdot", &xdot, j, &xdots);
            let mut yts = vec![0.0; nu];
            k.y_top(&uds, &mut yts);
            same_bits("b + beta u", &y_top, j, &yts);
            let mut rhss = vdots[j].clone();
            k.u_dot(x, &xdots, &us, &mut rhss).unwrap();
            same_bits("u'", &rhs, j, &rhss);
            let (mut yds, mut yd_dots) = (vec![0.0; nua], vec![0.0; nua]);
            k.reference(&us, &rhss, &mut yds, &mut yd_dots);
            same_bits("reference", &yd, j, &yds);
            same_bits("reference rate", &yd_dot, j, &yd_dots);
            let (mut zetas, mut abs) = (vec![0.0; na], vec![0.0; nua]);
            k.act(xa, &mut zetas, &mut abs);
            same_bits("act_t", &zeta, j, &zetas);
            same_bits("act_b", &ab, j, &abs);
            let mut uas = lane(&w, j);
            k.act_solve(xa, &mut uas).unwrap();
            same_bits("act_beta solve", &ua, j, &uas);
            let mut rates = vec![0.0; na];
            k.act_rate(xa, &uas, &mut rates);
            same_bits("actuator rates", &rate, j, &rates);
        }
    }
    assert!(compared > 300, "{name}: {compared} state pairs compared");
}

/// A 15 s tri-rotor Case 3 run on the fused kernels (a campaign's configuration), with the plant's parameter `name` scaled by `factor`.
fn campaign_config(m: &dyn feedlin::Model, name: &str, factor: f64) -> feedlin::sim::Config {
    let mut c = feedlin::sim::Config::new(m, feedlin::sim::Case::TwoStage);
    c.fused = true;
    let i = m
        .info()
        .param_names
        .iter()
        .position(|p| *p == name)
        .expect("a parameter of the model");
    c.plant_params[i] *= factor;
    c
}

#[test]
fn a_pair_stepped_on_two_lanes_gives_each_run_what_it_gives_alone() {
    let m = feedlin::find("trirotor").unwrap();
    let (a, b) = (
        campaign_config(m, "M", 1.08),
        campaign_config(m, "kf", 0.93),
    );
    let pair = feedlin::sim::simulate_pair(m, [&a, &b]).expect("this pair runs on lanes");
    for (cfg, run) in [&a, &b].into_iter().zip(pair) {
        let (alone, run) = (feedlin::sim::simulate(m, cfg).unwrap(), run.unwrap());
        // Debug prints every float exactly (shortest round trip), so equal text is equal bits.
        assert_eq!(format!("{:?}", run.x), format!("{:?}", alone.x), "states");
        assert_eq!(
            format!("{:?}", run.ua),
            format!("{:?}", alone.ua),
            "commands"
        );
        assert_eq!(
            format!("{:?}", run.summary),
            format!("{:?}", alone.summary),
            "summary"
        );
    }
}

#[test]
fn a_pair_whose_run_ends_early_or_that_has_no_lane_path_is_left_to_the_runs_alone() {
    let m = feedlin::find("trirotor").unwrap();
    // A thrust coefficient a third of what the controller assumes: the vehicle cannot hold its height and the run stops early.
    let weak = campaign_config(m, "kf", 0.3);
    let alone = feedlin::sim::simulate(m, &weak).unwrap();
    assert!(
        alone.summary.diverged || alone.summary.singular,
        "the weak vehicle's run ends early"
    );
    let nominal = campaign_config(m, "M", 1.0);
    assert!(feedlin::sim::simulate_pair(m, [&nominal, &weak]).is_none());
    // Table kernels, another case, actuator limits: no lane path.
    let mut table = nominal.clone();
    table.fused = false;
    assert!(feedlin::sim::simulate_pair(m, [&nominal, &table]).is_none());
    let plant_only = feedlin::sim::Config::new(m, feedlin::sim::Case::PlantOnly);
    assert!(feedlin::sim::simulate_pair(m, [&plant_only, &plant_only]).is_none());
    let mut limited = nominal.clone();
    limited.limits = feedlin::sim::Limits::from_spec(m.info());
    assert!(!limited.limits.is_free(), "the tri-rotor's spec has limits");
    assert!(feedlin::sim::simulate_pair(m, [&limited, &limited]).is_none());
}
