//! Mechanics specs (issue 19): the derived q'' satisfies the Euler-Lagrange equations by finite differences of the spec's own energies,
//! agrees with hand-derived models of the same machines, and specs the generator has not seen build with a report of M.

use feedlin_codegen::front::model::Model;
use feedlin_codegen::symbolic::cas::Cas;
use feedlin_codegen::symbolic::mechanics::Plant;
use feedlin_codegen::{equations_of_motion, generate};

fn read(path: &str) -> String {
    std::fs::read_to_string(format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// An acrobot (Spong 1995): two links, a torque at the elbow only, output the elbow angle.
const ACROBOT: &str = r#"
[parameters]
m1 = 1.0
m2 = 1.0
l1 = 1.0
lc1 = 0.5
lc2 = 0.5
I1 = 0.083
I2 = 0.33
g = 9.81

[coordinates]
q1 = "shoulder angle from down [rad]"
q2 = "elbow angle [rad]"

[inputs]
tau = "elbow torque [N m]"

[lagrangian]
kinetic = "(m1*lc1^2 + I1)*q1_dot^2/2 + m2*(l1^2*q1_dot^2 + lc2^2*(q1_dot + q2_dot)^2 + 2*l1*lc2*cos(q2)*q1_dot*(q1_dot + q2_dot))/2 + I2*(q1_dot + q2_dot)^2/2"
potential = "-m1*g*lc1*cos(q1) - m2*g*(l1*cos(q1) + lc2*cos(q1 + q2))"

[forces]
q2 = "tau"

[outputs]
y = "q2"
"#;

/// A cart-pole given by its mass matrix (Florian 2007's machine, as models/cart_pole.toml writes it by hand).
const CART_POLE_MASS: &str = r#"
[parameters]
M = 1.0
m = 0.1
l = 0.5
g = 9.81

[coordinates]
s = "cart position [m]"
theta = "pole angle from upright [rad]"

[velocities]
s = "v"
theta = "omega"

[inputs]
F = "force on the cart [N]"

[lagrangian]
mass_matrix = [["M + m", "m*l*cos(theta)"], ["m*l*cos(theta)", "m*l^2"]]
potential = "m*g*l*cos(theta)"

[forces]
s = "F"

[outputs]
angle = "theta"
"#;

/// A planar three-link arm with viscous joint friction, from its energies, written out here (not by tools/nlink_arm.py).
const ARM3_FRICTION: &str = r#"
[parameters]
m = 1.0
l = 0.5
g = 9.81
c = 0.05

[coordinates]
q1 = "joint 1 [rad]"
q2 = "joint 2 [rad]"
q3 = "joint 3 [rad]"

[inputs]
u1 = "torque 1 [N m]"
u2 = "torque 2 [N m]"
u3 = "torque 3 [N m]"

[definitions]
a2 = "q1 + q2"
a3 = "q1 + q2 + q3"
o1 = "q1_dot"
o2 = "q1_dot + q2_dot"
o3 = "q1_dot + q2_dot + q3_dot"
x1d = "-l*sin(q1)*o1"
y1d = "l*cos(q1)*o1"
x2d = "x1d - l*sin(a2)*o2"
y2d = "y1d + l*cos(a2)*o2"
x3d = "x2d - l*sin(a3)*o3"
y3d = "y2d + l*cos(a3)*o3"

[lagrangian]
kinetic = "m*(x1d^2 + y1d^2 + x2d^2 + y2d^2 + x3d^2 + y3d^2)/2"
potential = "m*g*l*(3*sin(q1) + 2*sin(a2) + sin(a3))"
dissipation = "c*(q1_dot^2 + q2_dot^2 + q3_dot^2)/2"

[forces]
q1 = "u1"
q2 = "u2"
q3 = "u3"

[outputs]
y1 = "q1"
y2 = "q2"
y3 = "q3"
"#;

/// The spec with `inverse = "implicit"` under [lagrangian].
fn implicit(text: &str) -> String {
    text.replacen(
        "[lagrangian]\n",
        "[lagrangian]\ninverse = \"implicit\"\n",
        1,
    )
}

fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut r = feedlin_model::Rng(seed);
    move || 2.0 * r.uniform() - 1.0
}

/// Values of every symbol: parameters at their defaults, states and inputs drawn.
fn random_values(m: &Model, next: &mut impl FnMut() -> f64) -> Vec<f64> {
    let mut v = m.default_values();
    for &k in m.states.iter().chain(&m.inputs) {
        v[k.index()] = 1.5 * next();
    }
    v
}

/// max_i |M q'' + h - Q|_i / scale, with every term of the Euler-Lagrange equations by central differences of the spec's L = T - V and D.
fn euler_lagrange_residual(p: &Plant, vals: &[f64]) -> f64 {
    let m = &p.model;
    let mech = m.mechanics.as_ref().unwrap();
    let (q, qd) = (&mech.coordinates, &mech.velocities);
    let n = q.len();
    let kinetic = |v: &[f64]| match (&mech.kinetic, &mech.mass_matrix) {
        (Some(t), _) => t.expr.eval(v, None),
        (None, Some(mm)) => (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        0.5 * mm[i][j].expr.eval(v, None) * v[qd[i].index()] * v[qd[j].index()]
                    })
                    .sum::<f64>()
            })
            .sum(),
        _ => unreachable!(),
    };
    let value = |e: &Option<feedlin_codegen::front::model::Named>, v: &[f64]| {
        e.as_ref().map_or(0.0, |e| e.expr.eval(v, None))
    };
    let lagrangian = |v: &[f64]| kinetic(v) - value(&mech.potential, v);
    let partial = |f: &dyn Fn(&[f64]) -> f64, v: &[f64], k: usize, h: f64| {
        let (mut a, mut b) = (v.to_vec(), v.to_vec());
        a[k] += h;
        b[k] -= h;
        (f(&a) - f(&b)) / (2.0 * h)
    };
    // x' = (q', q'') from the derived dynamics.
    let xdot: Vec<f64> = m
        .dynamics
        .iter()
        .map(|d| d.expr.eval(vals, p.w()))
        .collect();
    let ht = 1e-4;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let momentum = |v: &[f64]| partial(&lagrangian, v, qd[i].index(), 1e-5);
        let moved = |s: f64| {
            let mut v = vals.to_vec();
            for (k, &st) in m.states.iter().enumerate() {
                v[st.index()] += s * xdot[k];
            }
            v
        };
        let dpdt = (momentum(&moved(ht)) - momentum(&moved(-ht))) / (2.0 * ht);
        let dldq = partial(&lagrangian, vals, q[i].index(), 1e-5);
        let dissipation = |v: &[f64]| value(&mech.dissipation, v);
        let dddq = partial(&dissipation, vals, qd[i].index(), 1e-5);
        let force = mech.forces[i]
            .as_ref()
            .map_or(0.0, |f| f.expr.eval(vals, None));
        let scale = dpdt
            .abs()
            .max(dldq.abs())
            .max(dddq.abs())
            .max(force.abs())
            .max(1.0);
        worst = worst.max((dpdt - dldq + dddq - force).abs() / scale);
    }
    worst
}

#[test]
fn derived_accelerations_satisfy_euler_lagrange_by_finite_differences_of_the_energies() {
    let cas = Cas::acquire().unwrap();
    let specs = [
        ("arm_lagrange.toml", read("models/arm_lagrange.toml")),
        (
            "cart_double_pendulum.toml",
            read("models/cart_double_pendulum.toml"),
        ),
        ("acrobot.toml", ACROBOT.to_string()),
        ("cart_pole_mass.toml", CART_POLE_MASS.to_string()),
        ("arm3_friction.toml", ARM3_FRICTION.to_string()),
        (
            "arm3_friction_bundled.toml",
            read("models/arm3_friction.toml"),
        ),
        // The implicit M^-1 (W's symbols evaluated from M at the point) for the underactuated and the mass-matrix specs too.
        (
            "cart_double_pendulum_implicit.toml",
            implicit(&read("models/cart_double_pendulum.toml")),
        ),
        ("cart_pole_mass_implicit.toml", implicit(CART_POLE_MASS)),
        ("acrobot_implicit.toml", implicit(ACROBOT)),
    ];
    let mut next = rng(0x1A6_0019);
    for (name, text) in &specs {
        let p = equations_of_motion(name, text, &cas).unwrap_or_else(|e| panic!("{name}: {e}"));
        let m = &p.model;
        assert_eq!(
            p.inverse_mass.is_some(),
            name.contains("implicit") || name.contains("bundled"),
            "{name}: the inverse asked for"
        );
        assert_eq!(
            m.dynamics.len(),
            m.states.len(),
            "{name}: one row per state"
        );
        for _ in 0..20 {
            let vals = random_values(m, &mut next);
            let r = euler_lagrange_residual(&p, &vals);
            assert!(
                r < 1e-6,
                "{name}: Euler-Lagrange residual {r:e} at {vals:?}"
            );
        }
    }
}

/// The rate of every state of `a`, and of the state of `b` with the same name, agree at random points (inputs matched by name too).
fn same_dynamics(pa: &Plant, pb: &Plant, what: &str) {
    let (a, b) = (&pa.model, &pb.model);
    let mut next = rng(0xC0_4415);
    let by_name = |m: &Model, name: &str| m.syms.iter().position(|s| s.name == name);
    for _ in 0..50 {
        let va = random_values(a, &mut next);
        let mut vb = b.default_values();
        for (k, s) in a.syms.iter().enumerate() {
            if let Some(j) = by_name(b, &s.name) {
                vb[j] = va[k];
            }
        }
        for (i, d) in a.dynamics.iter().enumerate() {
            let name = &a.syms[a.states[i].index()].name;
            let j = b
                .states
                .iter()
                .position(|k| &b.syms[k.index()].name == name)
                .unwrap_or_else(|| panic!("{what}: no state {name}"));
            let (x, y) = (
                d.expr.eval(&va, pa.w()),
                b.dynamics[j].expr.eval(&vb, pb.w()),
            );
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0),
                "{what}: {name}' = {x} against {y}"
            );
        }
    }
}

#[test]
fn energies_give_the_same_dynamics_as_the_hand_derived_models() {
    let cas = Cas::acquire().unwrap();
    let lag =
        equations_of_motion("arm_lagrange.toml", &read("models/arm_lagrange.toml"), &cas).unwrap();
    let hand = equations_of_motion("arm_servo.toml", &read("models/arm_servo.toml"), &cas).unwrap();
    same_dynamics(&lag, &hand, "arm_lagrange against arm_servo");
    let mass = equations_of_motion("cart_pole_mass.toml", CART_POLE_MASS, &cas).unwrap();
    let hand = equations_of_motion("cart_pole.toml", &read("models/cart_pole.toml"), &cas).unwrap();
    same_dynamics(
        &mass,
        &hand,
        "cart-pole from its mass matrix against models/cart_pole.toml",
    );
    let inv = equations_of_motion("cart_pole_mass.toml", &implicit(CART_POLE_MASS), &cas).unwrap();
    same_dynamics(
        &inv,
        &hand,
        "cart-pole with an implicit M^-1 against models/cart_pole.toml",
    );
}

#[test]
fn unseen_mechanics_specs_build_and_report_their_mass_matrix_and_degrees() {
    let cas = Cas::acquire().unwrap();
    for (name, text, degrees) in [
        ("acrobot.toml", ACROBOT, vec![2]),
        ("cart_pole_mass.toml", CART_POLE_MASS, vec![2]),
        ("arm3_friction.toml", ARM3_FRICTION, vec![2, 2, 2]),
        ("acrobot_implicit.toml", &implicit(ACROBOT), vec![2]),
    ] {
        let g = generate(name, text, &cas).unwrap_or_else(|e| panic!("{name}: {e}"));
        let j = g.report.json();
        assert_eq!(
            j["plant"]["relative_degrees"],
            serde_json::json!(degrees),
            "{name}"
        );
        let mm = j["mechanics"]["mass_matrix"]
            .as_array()
            .expect("mass matrix in the report");
        let coordinates = j["mechanics"]["coordinates"].as_array().unwrap().len();
        assert!(
            mm.len() == coordinates
                && mm
                    .iter()
                    .all(|r| r.as_array().unwrap().len() == coordinates),
            "{name}: M is n x n"
        );
        assert!(
            g.report.text().contains("M[1][1] = "),
            "{name}: text report shows M"
        );
    }
}

/// `n` uncoupled pendula (a block-diagonal mass matrix: every off-diagonal entry structurally zero), one torque each.
fn decoupled_pendula(n: usize, inverse: &str) -> String {
    let mut s = String::from("[parameters]\ng = 9.81\n");
    for i in 1..=n {
        s.push_str(&format!("m{i} = {}.0\nl{i} = 0.{i}\n", i));
    }
    s.push_str("\n[coordinates]\n");
    for i in 1..=n {
        s.push_str(&format!("q{i} = \"angle {i} [rad]\"\n"));
    }
    s.push_str("\n[inputs]\n");
    for i in 1..=n {
        s.push_str(&format!("t{i} = \"torque {i} [N m]\"\n"));
    }
    let kinetic: Vec<String> = (1..=n)
        .map(|i| format!("m{i}*l{i}^2*q{i}_dot^2/2"))
        .collect();
    let potential: Vec<String> = (1..=n).map(|i| format!("-m{i}*g*l{i}*cos(q{i})")).collect();
    s.push_str(&format!(
        "\n[lagrangian]\ninverse = \"{inverse}\"\nkinetic = \"{}\"\npotential = \"{}\"\n\n[forces]\n",
        kinetic.join(" + "),
        potential.join(" ")
    ));
    for i in 1..=n {
        s.push_str(&format!("q{i} = \"t{i}\"\n"));
    }
    s.push_str("\n[outputs]\n");
    for i in 1..=n {
        s.push_str(&format!("y{i} = \"q{i}\"\n"));
    }
    s
}

#[test]
fn a_block_diagonal_mass_matrix_builds_with_the_implicit_inverse_and_matches_the_explicit_one() {
    let cas = Cas::acquire().unwrap();
    for n in [2, 4] {
        let imp = decoupled_pendula(n, "implicit");
        let g = generate("pendula_implicit.toml", &imp, &cas)
            .unwrap_or_else(|e| panic!("n = {n}: {e}"));
        let r = g.report.json();
        assert_eq!(
            r["plant"]["relative_degrees"],
            serde_json::json!(vec![2; n])
        );
        // det M is positive definite: never a place where beta is undefined.
        assert_eq!(r["plant"]["undefined_where"], "", "{}", r["plant"]);
        let m = equations_of_motion("pendula_implicit.toml", &imp, &cas).unwrap();
        let e = equations_of_motion(
            "pendula_explicit.toml",
            &decoupled_pendula(n, "explicit"),
            &cas,
        )
        .unwrap();
        // Only the diagonal of W is a symbol: the entries between blocks are zero, not probed.
        let inv = m.inverse_mass.clone().expect("implicit");
        assert_eq!(inv.symbols.len(), n, "one W entry per block of size 1");
        same_dynamics(&m, &e, "implicit vs explicit, block-diagonal M");
    }
}

#[test]
fn a_mass_matrix_not_finite_at_any_probe_is_refused_at_its_line() {
    let cas = Cas::acquire().unwrap();
    let spec = "[parameters]\nm = 1.0\n\n[coordinates]\nq1 = \"q\"\n\n[inputs]\nu = \"u\"\n\n[lagrangian]\nmass_matrix = [[\"sqrt(q1 - 5) - 1\"]]\n\n[forces]\nq1 = \"u\"\n\n[outputs]\ny = \"q1\"\n";
    let err = match generate("nan_mass.toml", spec, &cas) {
        Ok(_) => panic!("a mass matrix undefined everywhere probed must be refused"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("not finite at any of the"), "{err}");
    // The location is the [lagrangian] entry's line (11: mass_matrix), not the outputs'.
    assert!(err.contains("nan_mass.toml:11:"), "{err}");
}

/// Issue 34: one arm with distinct links (tools/nlink_arm.py --links 3), T written from the centre-of-mass velocity components and by hand
/// with cos(th_a - th_b), gives the same mass matrix and the same emitted operation counts, and the same accelerations at random states.
#[test]
fn an_arm_written_from_velocity_components_generates_what_the_hand_simplified_writing_does() {
    let cas = Cas::acquire().unwrap();
    let components = include_str!("arms/arm3_links_components.toml");
    let hand = include_str!("arms/arm3_links_hand.toml");
    let gc =
        generate("arm3_links_components.toml", components, &cas).unwrap_or_else(|e| panic!("{e}"));
    let gh = generate("arm3_links_hand.toml", hand, &cas).unwrap_or_else(|e| panic!("{e}"));
    let (mc, mh) = (
        gc.report.mechanics.as_ref().unwrap(),
        gh.report.mechanics.as_ref().unwrap(),
    );
    assert_eq!(mc.mass_matrix, mh.mass_matrix, "the same M, entry by entry");
    // Within 5 % in every function (the issue's criterion; the two DAGs may share one subexpression differently).
    for ((f, _, a), (_, _, b)) in gc.report.ops.iter().zip(&gh.report.ops) {
        assert!(
            a.abs_diff(*b) * 20 <= *b.max(&1),
            "{f}: {a} operations from components, {b} by hand"
        );
    }
    let a = equations_of_motion("c.toml", components, &cas).unwrap();
    let b = equations_of_motion("h.toml", hand, &cas).unwrap();
    same_dynamics(&a, &b, "arm3 links: components against hand");
    assert!(euler_lagrange_residual(&a, &random_values(&a.model, &mut rng(34))) < 1e-6);
}

/// Issue 34 item 4: the report prints M and det M in the trigonometric normal form (sums of sines and cosines of angle combinations,
/// no cos(q2)^2 or cos(q2) cos(q3) left for the reader to simplify): the printed text is a fixed point of the normal form, and it is the
/// derived M and det M (the same values at random states).
#[test]
fn the_report_prints_m_and_det_m_in_the_trigonometric_normal_form() {
    use feedlin_codegen::expr::{parse, trig};
    let cas = Cas::acquire().unwrap();
    let spec = include_str!("arms/arm2_links_components.toml");
    let g = generate("arm2_links_components.toml", spec, &cas).unwrap_or_else(|e| panic!("{e}"));
    let plant = equations_of_motion("arm2.toml", spec, &cas).unwrap();
    let m = &plant.model;
    let eq = plant.equations.as_ref().unwrap();
    let mech = g.report.mechanics.as_ref().unwrap();
    let lookup = |n: &str| {
        m.syms
            .iter()
            .position(|s| s.name == n)
            .map(feedlin_codegen::expr::SymId::new)
    };
    let read = |text: &str| parse(text, &lookup, false).unwrap_or_else(|e| panic!("{text}: {e:?}"));
    let det = read(&mech.det);
    assert!(
        trig::rewrite(&eq.det).is_some(),
        "det M as derived holds products of cosines (the case this test is about)"
    );
    assert!(
        trig::rewrite(&det).is_none(),
        "printed det M is in the normal form: {}",
        mech.det
    );
    let mut next = rng(0x34);
    for _ in 0..20 {
        let v = random_values(m, &mut next);
        let (a, b) = (det.eval(&v, None), eq.det.eval(&v, None));
        assert!(
            (a - b).abs() <= 1e-12 * b.abs().max(1.0),
            "det M printed {a} vs derived {b}"
        );
        for (i, row) in mech.mass_matrix.iter().enumerate() {
            for (j, text) in row.iter().enumerate().skip(i) {
                let e = read(text);
                assert!(
                    trig::rewrite(&e).is_none(),
                    "M[{i}][{j}] printed in the normal form: {text}"
                );
                let (a, b) = (e.eval(&v, None), eq.mass[i][j].eval(&v, None));
                assert!(
                    (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                    "M[{i}][{j}] printed {a} vs derived {b}"
                );
            }
        }
    }
}
