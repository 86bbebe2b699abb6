//! The generator's verdicts on plants whose outputs do not account for every state: zero dynamics that are stable, unstable, marginal,
//! unreachable or undefined at the reference; singular sets that hold only positive-exponent factors; determinants printed as people write them.

use feedlin_codegen::error::Problem;
use feedlin_codegen::generate;
use feedlin_codegen::sym::Cas;
use feedlin_codegen::Generated;

fn bundled(name: &str) -> String {
    let path = format!("{}/../models/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn gen(name: &str, text: &str) -> Generated {
    let cas = Cas::acquire().expect("symbolica");
    generate(&format!("{name}.toml"), text, &cas).unwrap_or_else(|e| panic!("{e}"))
}

/// The plant's `zero_dynamics` object of the report.
fn zd(g: &Generated) -> serde_json::Value {
    g.report.json()["plant"]["zero_dynamics"].clone()
}

fn eigen_re(z: &serde_json::Value) -> Vec<f64> {
    z["eigenvalues"]
        .as_array()
        .expect("eigenvalues")
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .collect()
}

fn not_minimum_phase_warned(g: &Generated) -> bool {
    g.warnings
        .iter()
        .any(|w| w.warning && matches!(w.problem, Problem::NotMinimumPhase { .. }))
}

#[test]
fn pvtol_with_positive_coupling_is_not_minimum_phase_with_eigenvalues_plus_minus_sqrt_g_over_eps() {
    let g = gen("pvtol", &bundled("pvtol"));
    let z = zd(&g);
    assert_eq!(z["dimension"], 2);
    assert_eq!(z["minimum_phase"], false);
    let re = eigen_re(&z);
    // theta'' = (g / eps) sin(theta) at hover: +-sqrt(1 / 0.1).
    let expected = (1.0f64 / 0.1).sqrt();
    assert!(
        (re[1] - expected).abs() < 1e-9 && (re[0] + expected).abs() < 1e-9,
        "{re:?}"
    );
    assert_eq!(z["coordinates"], serde_json::json!(["theta", "omega"]));
    assert!(
        (z["equilibrium"]["x"].as_f64().unwrap() - 1.0).abs() < 1e-12,
        "{z}"
    );
    assert!(not_minimum_phase_warned(&g), "a warning at build time");
    assert!(
        g.module_doc.contains("NOT minimum phase"),
        "the generated docs say so"
    );
}

#[test]
fn pvtol_with_negative_coupling_oscillates_and_is_marginal_not_minimum_phase_nor_stable() {
    let text = bundled("pvtol").replace("eps = 0.1 ", "eps = -0.1 ");
    let g = gen("pvtol_neg", &text);
    let z = zd(&g);
    assert_eq!(z["minimum_phase"], serde_json::Value::Null, "{z}");
    let im: Vec<f64> = z["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[1].as_f64().unwrap())
        .collect();
    assert!(
        im.iter().all(|v| (v.abs() - 10f64.sqrt()).abs() < 1e-9),
        "{im:?}"
    );
    assert!(!not_minimum_phase_warned(&g));
}

#[test]
fn a_stable_internal_filter_makes_the_plant_minimum_phase() {
    let text = "[parameters]\na = 2.0\n[states]\nx1 = \"position [m]\"\nx2 = \"velocity [m/s]\"\nx3 = \"filter [m]\"\n[inputs]\nu = \"force [N]\"\n\
                [dynamics]\nx1 = \"x2\"\nx2 = \"u - sin(x1)\"\nx3 = \"-a*x3 + x1^2\"\n[outputs]\ny = \"x1\"\n";
    let g = gen("filtered", text);
    let z = zd(&g);
    assert_eq!(z["minimum_phase"], true, "{z}");
    assert!((eigen_re(&z)[0] + 2.0).abs() < 1e-12, "eta' = -a eta: {z}");
    assert_eq!(z["coordinates"], serde_json::json!(["x3"]));
}

#[test]
fn cart_pole_is_marginal_at_upright_and_has_no_equilibrium_at_a_nonzero_pole_angle() {
    let g = gen("cart_pole", &bundled("cart_pole"));
    let z = zd(&g);
    assert_eq!(z["minimum_phase"], serde_json::Value::Null);
    assert!(
        eigen_re(&z).iter().all(|v| v.abs() < 1e-6),
        "a double integrator: {z}"
    );
    let held = format!(
        "{}\n[scenario]\n[scenario.reference]\nangle = 0.2\n",
        bundled("cart_pole")
    );
    let z = zd(&gen("cart_pole_held", &held));
    assert_eq!(z["equilibrium"], serde_json::Value::Null, "{z}");
    assert_eq!(z["minimum_phase"], serde_json::Value::Null);
}

#[test]
fn cart_pole_with_the_cart_as_output_has_the_inverted_pendulum_as_unstable_zero_dynamics() {
    let text = bundled("cart_pole").replace("angle = \"theta\"", "cart = \"s\"");
    let g = gen("cart_out", &text);
    let z = zd(&g);
    assert_eq!(z["minimum_phase"], false, "{z}");
    let expected = (9.81f64 / 0.5).sqrt();
    assert!((eigen_re(&z)[1] - expected).abs() < 1e-9, "{z}");
}

#[test]
fn ball_and_beam_equilibrium_in_the_singular_set_leaves_the_verdict_undecided_with_the_reason() {
    let g = gen("ball_beam", &bundled("ball_beam"));
    let z = zd(&g);
    assert_eq!(z["dimension"], 1);
    assert_eq!(z["minimum_phase"], serde_json::Value::Null);
    assert!(z["note"].as_str().unwrap().contains("singular set"), "{z}");
    let p = &g.report.json()["plant"];
    assert_eq!(p["det_beta_factored"], "2 B dtheta r");
    assert_eq!(p["singular_set"], "dtheta = 0 or r = 0");
}

#[test]
fn denominator_factors_are_undefined_where_not_singular_set() {
    let g = gen("cart_pole", &bundled("cart_pole"));
    let p = &g.report.json()["plant"];
    assert_eq!(p["singular_set"], "cos(theta) = 0");
    assert_eq!(p["undefined_where"], "M + m*sin(theta)^2 = 0");
    assert_eq!(
        p["det_beta_factored"],
        "-cos(theta) / (l (M + m*sin(theta)^2))"
    );
    assert!(
        g.code.contains("pub fn singular_factor_margin"),
        "the law's guard checks cos(theta)"
    );
}

#[test]
fn outputs_that_account_for_every_state_give_dimension_zero_and_minimum_phase() {
    let g = gen("trirotor", &bundled("trirotor"));
    let r = g.report.json();
    for sys in ["plant", "full"] {
        let z = &r[sys]["zero_dynamics"];
        assert_eq!(z["dimension"], 0, "{sys}");
        assert_eq!(z["eigenvalues"], serde_json::json!([]), "{sys}");
        assert_eq!(z["minimum_phase"], true, "{sys}");
    }
    assert!(!not_minimum_phase_warned(&g));
    assert!(r["full"]["singular_set"]
        .as_str()
        .unwrap()
        .contains("wm1 = 0"));
}
