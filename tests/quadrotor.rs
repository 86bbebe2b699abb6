//! Closed-loop demonstration of the dynamically extended quadrotor (issue 12): the generated law for the extended system (thrust prolonged by two integrators)
//! tracks a circle in x-y with a yaw ramp and a climb. The plant is integrated from its own equations written out here (not from the generated code),
//! driven by u = extension::plant_input(x_e, w), while the controller integrates its compensator zeta' = A zeta + B w; so the test checks the whole runtime path.

use feedlin_generated::quadrotor::{self as q, extension as ext};
use nalgebra::SVector;

type X = SVector<f64, { ext::PLANT_NX }>;
type Z = SVector<f64, { ext::NZ }>;
/// One sample of a run: time, plant state, compensator state, tracking errors of x, y, z, psi.
type Sample = (f64, X, Z, [f64; 4]);

/// The quadrotor's equations (Z-Y-X Euler angles, body rates, thrust along body z), written independently of models/quadrotor.toml.
fn plant(x: &X, u: &SVector<f64, 4>, p: &q::Params) -> X {
    let (phi, th, psi, wp, wq, wr) = (x[6], x[7], x[8], x[9], x[10], x[11]);
    let (t, tx, ty, tz) = (u[0], u[1], u[2], u[3]);
    let (sf, cf, st, ct, sp, cp) = (
        phi.sin(),
        phi.cos(),
        th.sin(),
        th.cos(),
        psi.sin(),
        psi.cos(),
    );
    // Body z axis in earth coordinates: third column of Rz(psi) Ry(theta) Rx(phi).
    let ez = [cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf];
    X::from_column_slice(&[
        x[3],
        x[4],
        x[5],
        t / p.m * ez[0],
        t / p.m * ez[1],
        t / p.m * ez[2] - p.g,
        wp + (wq * sf + wr * cf) * st / ct,
        wq * cf - wr * sf,
        (wq * sf + wr * cf) / ct,
        ((p.Iy - p.Iz) * wq * wr + tx) / p.Ix,
        ((p.Iz - p.Ix) * wp * wr + ty) / p.Iy,
        ((p.Ix - p.Iy) * wp * wq + tz) / p.Iz,
    ])
}

/// Reference and its derivatives up to order 4, per output (x, y, z, psi): a circle of radius 1 m at 0.5 rad/s, a climb at 0.2 m/s from 1 m, a yaw ramp at 0.1 rad/s.
fn reference(t: f64) -> [[f64; 5]; 4] {
    let (r, w) = (1.0, 0.5);
    let (s, c) = ((w * t).sin(), (w * t).cos());
    [
        [
            r * c,
            -r * w * s,
            -r * w * w * c,
            r * w.powi(3) * s,
            r * w.powi(4) * c,
        ],
        [
            r * s,
            r * w * c,
            -r * w * w * s,
            -r * w.powi(3) * c,
            r * w.powi(4) * s,
        ],
        [1.0 + 0.2 * t, 0.2, 0.0, 0.0, 0.0],
        [0.1 * t, 0.1, 0.0, 0.0, 0.0],
    ]
}

/// Gains of (s + lambda)^r: the error e^(r) + k_{r-1} e^(r-1) + ... + k_0 e = 0 has every pole at -lambda.
fn gains(r: usize, lambda: f64) -> Vec<f64> {
    let binom = |n: usize, k: usize| (0..k).fold(1.0, |a, i| a * (n - i) as f64 / (i + 1) as f64);
    (0..r)
        .map(|k| binom(r, k) * lambda.powi((r - k) as i32))
        .collect()
}

/// The outer law v = y_d^(r) - K (xi - y_d^(0..r-1)) on the normal-form coordinates xi = T(x_e), then w from the generated law.
fn controller(
    xe: &SVector<f64, { q::NX }>,
    t: f64,
    p: &q::Params,
) -> Result<SVector<f64, 4>, feedlin::LawError> {
    let xi = q::t(xe, p);
    let yd = reference(t);
    let mut v = SVector::<f64, 4>::zeros();
    let mut row = 0;
    for (i, &r) in q::RELATIVE_DEGREES.iter().enumerate() {
        let k = gains(r, 2.0);
        v[i] = yd[i][r] - (0..r).map(|j| k[j] * (xi[row + j] - yd[i][j])).sum::<f64>();
        row += r;
    }
    q::law(xe, p, &v)
}

/// One closed-loop run with plain RK4 at `dt`: returns (time, plant state, compensator state, tracking errors) at every step.
fn run(dt: f64, t_end: f64) -> Vec<Sample> {
    let p = q::Params::default();
    // Start hovering at the circle's start point: thrust at hover, m g, so the extended law starts away from its singular set T = 0.
    let mut x = X::zeros();
    x[0] = 1.0;
    x[2] = 1.0;
    let mut z = Z::new(p.m * p.g, 0.0);
    let rhs = |t: f64, x: &X, z: &Z| -> (X, Z) {
        let xe = ext::extended_state(x, z);
        let w = controller(&xe, t, &p).unwrap_or_else(|e| panic!("law failed at t = {t}: {e:?}"));
        let u = ext::plant_input(&xe, &w);
        (plant(x, &u, &p), ext::compensator_xdot(&xe, &w))
    };
    let mut out = vec![];
    let steps = (t_end / dt).round() as usize;
    for k in 0..=steps {
        let t = k as f64 * dt;
        let yd = reference(t);
        out.push((
            t,
            x,
            z,
            [
                x[0] - yd[0][0],
                x[1] - yd[1][0],
                x[2] - yd[2][0],
                x[8] - yd[3][0],
            ],
        ));
        if k == steps {
            break;
        }
        let (k1x, k1z) = rhs(t, &x, &z);
        let (k2x, k2z) = rhs(
            t + dt / 2.0,
            &(x + k1x * (dt / 2.0)),
            &(z + k1z * (dt / 2.0)),
        );
        let (k3x, k3z) = rhs(
            t + dt / 2.0,
            &(x + k2x * (dt / 2.0)),
            &(z + k2z * (dt / 2.0)),
        );
        let (k4x, k4z) = rhs(t + dt, &(x + k3x * dt), &(z + k3z * dt));
        x += (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * (dt / 6.0);
        z += (k1z + k2z * 2.0 + k3z * 2.0 + k4z) * (dt / 6.0);
    }
    out
}

fn worst(run: &[Sample], from: f64) -> f64 {
    run.iter()
        .filter(|s| s.0 >= from)
        .flat_map(|s| s.3.iter().map(|e| e.abs()))
        .fold(0.0, f64::max)
}

/// With FEEDLIN_FIGURES=DIR the tracking run is drawn into DIR/circle.svg (the README's figure), every tenth step.
fn figure(r: &[Sample], path: &std::path::Path) {
    use feedlin::plot::{plot_panels, Panel};
    let series = |name: &str, f: &dyn Fn(&Sample) -> f64| {
        (
            name.to_string(),
            r.iter().step_by(10).map(|s| (s.0, f(s))).collect(),
        )
    };
    let panels = [
        Panel {
            title: "position and reference".into(),
            y_label: "[m]".into(),
            distinct: true,
            series: vec![
                series("x", &|s| s.1[0]),
                series("x_d", &|s| reference(s.0)[0][0]),
                series("y", &|s| s.1[1]),
                series("y_d", &|s| reference(s.0)[1][0]),
                series("z", &|s| s.1[2]),
                series("z_d", &|s| reference(s.0)[2][0]),
            ],
        },
        Panel {
            title: "yaw and reference".into(),
            y_label: "[rad]".into(),
            distinct: true,
            series: vec![
                series("psi", &|s| s.1[8]),
                series("psi_d", &|s| reference(s.0)[3][0]),
            ],
        },
        Panel {
            title: "tracking errors".into(),
            y_label: "[m], [rad]".into(),
            distinct: false,
            series: vec![
                series("e_x", &|s| s.3[0]),
                series("e_y", &|s| s.3[1]),
                series("e_z", &|s| s.3[2]),
                series("e_psi", &|s| s.3[3]),
            ],
        },
        Panel {
            title: "thrust T (compensator state; hover m g)".into(),
            y_label: "[N]".into(),
            distinct: false,
            series: vec![series("T", &|s| s.2[0])],
        },
    ];
    plot_panels(
        path,
        "quadrotor, dynamically extended (thrust prolonged by two): circle, climb and yaw ramp",
        &panels,
    )
    .unwrap();
}

#[test]
fn the_extended_quadrotor_has_14_states_and_degrees_4_4_4_2() {
    assert_eq!(q::NX, 14);
    assert_eq!(q::RELATIVE_DEGREES, [4, 4, 4, 2]);
    assert_eq!(ext::INTEGRATORS, [2, 0, 0, 0]);
    assert_eq!(ext::COMPENSATOR_STATE_NAMES, ["T", "T_dot"]);
    assert_eq!(ext::COMPENSATOR_STATES, [12, 13]);
}

#[test]
fn the_extended_models_plant_part_is_the_plant_driven_by_plant_input() {
    // xdot of the extended model, split: the first 12 rows are the plant at u = plant_input(x_e, w), the rest the compensator dynamics.
    let p = q::Params::default();
    let mut rng = feedlin::verify::Rng(7);
    for _ in 0..20 {
        let xe = SVector::<f64, 14>::from_fn(|_, _| rng.signed(0.1, 1.0));
        let w = SVector::<f64, 4>::from_fn(|_, _| rng.signed(0.1, 1.0));
        let xd = q::xdot(&xe, &w, &p);
        let want = plant(&ext::plant_state(&xe), &ext::plant_input(&xe, &w), &p);
        let zd = ext::compensator_xdot(&xe, &w);
        for i in 0..12 {
            assert!(
                (xd[i] - want[i]).abs() <= 1e-12 * want[i].abs().max(1.0),
                "row {i}: {} vs {}",
                xd[i],
                want[i]
            );
        }
        assert_eq!((xd[12], xd[13]), (zd[0], zd[1]));
    }
}

#[test]
fn the_extended_law_tracks_a_climbing_circle_with_a_yaw_ramp() {
    let r = run(0.002, 20.0);
    // Thrust is a compensator state; it stays near hover, far from the singular set T = 0.
    let (tmin, tmax) = r.iter().fold((f64::MAX, f64::MIN), |(a, b), s| {
        (a.min(s.2[0]), b.max(s.2[0]))
    });
    let p = q::Params::default();
    let hover = p.m * p.g;
    let transient = worst(&r, 0.0);
    let settled = worst(&r, 15.0);
    println!("thrust in [{tmin:.4}, {tmax:.4}] N (hover {hover:.4} N); worst tracking error {transient:.3e} m over 0..20 s, {settled:.3e} over 15..20 s");
    assert!(
        tmin > 0.5 * hover && tmax < 1.5 * hover,
        "thrust left [0.5, 1.5] m g: [{tmin}, {tmax}]"
    );
    // The start is on the circle but at rest while the reference moves at 0.5 m/s and climbs at 0.2 m/s: the transient is the linear error system's
    // (four poles at -2 for x, y, z, two for yaw), measured 0.340 m at the peak. By 15 s its (2t)^3 e^(-2t) / 6 tail is about 4e-9 m; measured 3.3e-10 m (RK4 at 2 ms).
    if let Some(dir) = std::env::var_os("FEEDLIN_FIGURES") {
        figure(&r, &std::path::Path::new(&dir).join("circle.svg"));
    }
    assert!(transient < 0.4, "worst tracking error {transient}");
    assert!(settled < 1e-7, "worst tracking error after 15 s {settled}");
}
