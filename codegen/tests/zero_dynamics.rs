//! The generator's verdicts on plants whose outputs do not account for every state: zero dynamics that are stable, unstable, marginal,
//! unreachable or undefined at the reference; singular sets that hold only positive-exponent factors; determinants printed as people write them.

use feedlin_codegen::error::Problem;
use feedlin_codegen::generate;
use feedlin_codegen::symbolic::cas::Cas;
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

/// Every `equilibria` entry's value of one state.
fn equilibria_of(g: &Generated, state: &str) -> Vec<f64> {
    g.report.json()["plant"]["equilibria"]
        .as_array()
        .expect("equilibria")
        .iter()
        .map(|e| e["state"][state].as_f64().unwrap())
        .collect()
}

/// The van de Vusse reactor with its scenario's `[scenario.initial]` replaced, and a `[scenario.trim]` where given.
fn reactor(initial: &str, trim: Option<&str>) -> String {
    let base = bundled("van_de_vusse");
    let i = base.find("[scenario.initial]").unwrap();
    let j = base.find("[scenario.reference]").unwrap();
    let trim = trim.map_or(String::new(), |t| format!("[scenario.trim]\n{t}\n\n"));
    format!(
        "{}[scenario.initial]\n{initial}\n\n{trim}{}",
        &base[..i],
        &base[j..]
    )
}

#[test]
fn reactor_lists_both_steady_states_and_judges_the_stable_branch_it_starts_on() {
    // c_B = 1.25: q(c_A) = -50 (c_A - 4)(c_A - 5), so c_A = 4 (zero dynamics +50, unstable) and c_A = 5 (-50, stable).
    let g = gen("van_de_vusse", &bundled("van_de_vusse"));
    let mut found = equilibria_of(&g, "c_A");
    found.sort_by(f64::total_cmp);
    assert_eq!(found.len(), 2, "{found:?}");
    assert!(
        (found[0] - 4.0).abs() < 1e-9 && (found[1] - 5.0).abs() < 1e-9,
        "{found:?}"
    );
    let z = zd(&g);
    assert!(
        (z["equilibrium"]["c_A"].as_f64().unwrap() - 5.0).abs() < 1e-9,
        "{z}"
    );
    assert_eq!(z["minimum_phase"], true, "{z}");
    assert!((eigen_re(&z)[0] + 50.0).abs() < 1e-6, "{z}");
    assert!(
        z["chosen_because"]
            .as_str()
            .unwrap()
            .contains("initial state"),
        "{z}"
    );
    assert!(
        !not_minimum_phase_warned(&g),
        "no build warning on the stable branch"
    );
    // The unstable branch is listed with its own verdict.
    let list = g.report.json()["plant"]["equilibria"].clone();
    let at4 = list
        .as_array()
        .unwrap()
        .iter()
        .find(|e| (e["state"]["c_A"].as_f64().unwrap() - 4.0).abs() < 1e-9)
        .unwrap()
        .clone();
    assert_eq!(at4["minimum_phase"], false, "{at4}");
    assert!(
        (at4["input"][0].as_f64().unwrap() - 60.0).abs() < 1e-6,
        "dilution 60 1/h there: {at4}"
    );
    assert!(g
        .report
        .text()
        .contains("equilibria found for the reference"));
}

#[test]
fn reactor_verdict_follows_the_declared_operating_point_exactly_at_an_equilibrium_and_by_trim() {
    // Started exactly at the stable steady state: that one, not the other.
    let g = gen("vdv_at5", &reactor("c_A = 5.0\nc_B = 1.25", None));
    assert_eq!(zd(&g)["minimum_phase"], true);
    // Started near the unstable one: the verdict (and the build warning) are for c_A = 4, and the warning names both branches.
    let g = gen("vdv_at4", &reactor("c_A = 3.9\nc_B = 1.2", None));
    let z = zd(&g);
    assert!(
        (z["equilibrium"]["c_A"].as_f64().unwrap() - 4.0).abs() < 1e-9,
        "{z}"
    );
    assert_eq!(z["minimum_phase"], false);
    assert!(not_minimum_phase_warned(&g));
    let w = g
        .warnings
        .iter()
        .find(|w| matches!(w.problem, Problem::NotMinimumPhase { .. }))
        .unwrap();
    assert!(
        w.notes.iter().any(|n| n.contains("verdicts differ")),
        "{:?}",
        w.notes
    );
    // A trim decides over the initial state.
    let g = gen(
        "vdv_trim5",
        &reactor("c_A = 3.9\nc_B = 1.2", Some("c_A = 5.0")),
    );
    let z = zd(&g);
    assert!(
        (z["equilibrium"]["c_A"].as_f64().unwrap() - 5.0).abs() < 1e-9,
        "{z}"
    );
    assert!(
        z["chosen_because"].as_str().unwrap().contains("trim"),
        "{z}"
    );
    assert_eq!(z["minimum_phase"], true);
}

#[test]
fn an_unreachable_reference_says_none_found_with_the_starts_and_residual_not_none_exists() {
    let held = format!(
        "{}\n[scenario]\n[scenario.reference]\nangle = 0.2\n",
        bundled("cart_pole")
    );
    let z = zd(&gen("cart_pole_held2", &held));
    let note = z["note"].as_str().unwrap();
    assert!(
        note.contains("found from") && note.contains("smallest residual"),
        "{note}"
    );
    assert!(z["search"]["starts"].as_u64().unwrap() > 2, "{z}");
    assert!(
        z["search"]["smallest_residual"].as_f64().unwrap() > 1e-6,
        "{z}"
    );
}

#[test]
fn report_json_never_shortens_determinants_or_sets() {
    // One state whose input gain is a long polynomial in it: det beta is that polynomial (over 120 characters printed), in the
    // numerator (singular set) and, divided, in the denominator (undefined where). The text may cut it; the JSON never does.
    let poly: Vec<String> = (0..14).map(|k| format!("c{k}*x^{k}")).collect();
    let params: String = (0..14).map(|k| format!("c{k} = {}.5\n", k + 1)).collect();
    let poly = poly.join(" + ");
    let polz = poly.replace("*x^", "*z^");
    let spec = format!(
        "[parameters]\n{params}[states]\nx = \"x\"\nz = \"z\"\n[inputs]\nu = \"u\"\nw = \"w\"\n[dynamics]\nx = \"({poly})*u\"\nz = \"w/({polz})\"\n[outputs]\ny = \"x\"\nq = \"z\"\n"
    );
    let g = gen("long_det", &spec);
    let j = g.report.json();
    let factored = j["plant"]["det_beta_factored"].as_str().unwrap();
    assert!(
        factored.len() > 240,
        "the test needs a long determinant: {factored}"
    );
    for key in ["det_beta_factored", "singular_set", "undefined_where"] {
        let s = j["plant"][key].as_str().unwrap();
        assert!(!s.contains("..."), "{key}: {s}");
    }
    for f in j["plant"]["factors"].as_array().unwrap() {
        assert!(!f["factor"].as_str().unwrap().contains("..."), "{f}");
    }
}
