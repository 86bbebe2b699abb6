//! The trigonometric normal form (issue 34): every identity it applies keeps the value (checked at probe points), the classic identities
//! come out exactly, and a kinetic energy written from velocity components gives the mass matrix of the hand-simplified writing.

use feedlin_codegen::expr::trig::{arguments, mass_matrix, normal_form, quadratic_form, rewrite};
use feedlin_codegen::expr::{parse, Expr, SymId};

fn names(n: &str) -> Option<SymId> {
    ["a", "b", "c", "m", "l", "w", "u"]
        .iter()
        .position(|m| *m == n)
        .map(SymId::new)
}

fn nf(s: &str) -> Expr {
    normal_form(&parse(s, &names, false).unwrap())
        .unwrap()
        .to_expr()
}

/// The two expressions agree at random points (the identity holds numerically).
fn agree(a: &Expr, b: &Expr) {
    let mut r = feedlin_model::Rng(0x7126);
    for _ in 0..50 {
        let p: Vec<f64> = (0..7).map(|_| 6.0 * r.uniform() - 3.0).collect();
        let (x, y) = (a.eval(&p, None), b.eval(&p, None));
        assert!(
            x.is_finite() && (x - y).abs() <= 1e-12 * (1.0 + x.abs()),
            "{x} vs {y}"
        );
    }
}

#[test]
fn pythagoras_and_the_cosine_of_a_difference_come_out_exactly() {
    assert_eq!(nf("sin(a)^2 + cos(a)^2"), Expr::int(1));
    assert_eq!(nf("sin(a)*sin(b) + cos(a)*cos(b)"), nf("cos(b - a)"));
    assert_eq!(nf("sin(a+b)*cos(b) - cos(a+b)*sin(b)"), nf("sin(a)"));
    assert_eq!(nf("sin(-a) + sin(a)"), Expr::int(0));
    assert_eq!(nf("cos(a - a)"), Expr::int(1));
}

#[test]
fn every_rewrite_keeps_the_value_at_probe_points() {
    for s in [
        "sin(a)^2 + cos(a)^2",
        "(m*l*sin(a)*w + l*sin(a + b)*(w + u))^2 + (l*cos(a)*w - 2*l*cos(a+b)*u)^3",
        "sin(2*a - b/3)*cos(a)^3*sin(c)^2/(m*l^2)",
        "cos(a)^4 - sin(a)^4 - cos(2*a)",
        "exp(a)*sin(a*b)*cos(b)^2 + sqrt(1 + m^2)*(sin(a) + l)^2/(1 + m^2)",
        "tan(a)*cos(a)^2 - sin(-3*a)*cos(-b)",
    ] {
        let e = parse(s, &names, false).unwrap();
        agree(&e, &nf(s));
    }
}

#[test]
fn a_kinetic_energy_from_velocity_components_gives_the_hand_simplified_mass_matrix() {
    // Two links: vx2 = -l1 sin(a) w - c2 sin(a + b) (w + u), vy2 likewise with cos.
    let t = parse(
        "m*((-l*sin(a)*w - c*sin(a+b)*(w+u))^2 + (l*cos(a)*w + c*cos(a+b)*(w+u))^2)/2",
        &names,
        false,
    )
    .unwrap();
    let hand = parse(
        "m*(l^2*w^2 + c^2*(w+u)^2 + 2*l*c*cos(b)*w*(w+u))/2",
        &names,
        false,
    )
    .unwrap();
    let vel = [SymId::new(5), SymId::new(6)];
    let mc = mass_matrix(&t, &vel).unwrap();
    let hand_p = normal_form(&hand).unwrap();
    assert_eq!(hand_p.rewrites, 0);
    let mh = quadratic_form(&hand_p, &vel).unwrap();
    for j in 0..2 {
        for k in 0..2 {
            // Exactly the polynomial the hand form gives: the difference normalises to the literal zero.
            let d = Expr::Add(vec![
                mc[j][k].clone(),
                Expr::Neg(Box::new(mh[j][k].clone())),
            ]);
            assert_eq!(nf_expr(&d), Expr::int(0), "entry {j} {k}");
            agree(&mc[j][k], &mh[j][k]);
        }
    }
    // No product of waves: the form leaves T to the symbolic path.
    assert!(mass_matrix(&hand, &vel).is_none());
}

fn nf_expr(e: &Expr) -> Expr {
    normal_form(e).unwrap().to_expr()
}

#[test]
fn arguments_are_collected_with_a_canonical_sign_and_keep_the_value() {
    let e = parse(
        "m*cos(-(a + b) + a + b + c) + sin(b - a)*l + cos(a - a)*sin(c - c) + exp(sin(2*a - a))",
        &names,
        false,
    )
    .unwrap();
    let r = arguments(&e);
    assert_eq!(
        r,
        parse(
            "m*cos(c) + -sin(a - b)*l + 1*0 + exp(sin(a))",
            &names,
            false
        )
        .unwrap()
    );
    agree(&e, &r);
}

#[test]
fn overflow_and_nonlinear_arguments_give_up_or_stay_opaque() {
    let big = parse(
        "170141183460469231731687303715884105727*a*170141183460469231731687303715884105727",
        &names,
        false,
    )
    .unwrap();
    assert!(normal_form(&big).is_none(), "an i128 overflow gives up");
    let e = parse("sin(a*b)^2 + cos(a*b)^2", &names, false).unwrap();
    assert!(
        rewrite(&e).is_none(),
        "sin of a nonlinear argument is opaque"
    );
}
