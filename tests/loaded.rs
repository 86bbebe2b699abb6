//! Plants loaded at run time (`feedlin::loaded`): every bundled spec, loaded from models/ at test time and run on the
//! instruction-list interpreter, computes what its compiled model computes: every table function at random states to 1e-12
//! relative, the same refusals, and the same description (names, table, checks, report).
//! Run with `--test-threads=1` (the generator's symbolica runs unlicensed: one thread).

use feedlin::loaded;
use feedlin::verify::{Rng, Sample};
use feedlin::{Model, MODELS};
use std::path::Path;

/// The bundled spec of this name, loaded once per test process (the tests share it).
fn load(name: &str) -> &'static dyn Model {
    static CACHE: std::sync::Mutex<Vec<(String, &'static dyn Model)>> =
        std::sync::Mutex::new(Vec::new());
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, m)) = cache.iter().find(|(n, _)| n == name) {
        return *m;
    }
    // Relative, as build.rs names the specs (the tests run in the package folder), so `spec_path` and the docs agree.
    let path = Path::new("models").join(format!("{name}.toml"));
    let m: &'static dyn Model = loaded::load(&path)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .model;
    cache.push((name.to_string(), m));
    m
}

/// Largest |loaded - compiled| of one output relative to the largest |entry| of the compiled output (so an entry that cancels to
/// nearly zero is held to the precision of its function, as the C output's test does).
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn every_function_of_every_loaded_model_agrees_with_the_compiled_one_to_1e_12() {
    let mut worst = vec![];
    for compiled in MODELS {
        let info = compiled.info();
        let m = load(info.name);
        let li = m.info();
        assert_eq!(
            li.functions.len(),
            info.functions.len(),
            "{}: function tables differ",
            info.name
        );
        let mut rng = Rng(7);
        let mut compared = 0;
        for _ in 0..40 {
            let s = Sample::random(*compiled, &mut rng);
            for (k, f) in info.functions.iter().enumerate() {
                assert_eq!(
                    (
                        li.functions[k].id,
                        li.functions[k].rows,
                        li.functions[k].cols
                    ),
                    (f.id, f.rows, f.cols)
                );
                // A law reads one v per output of its system.
                let v = if f.args.contains(&feedlin::Arg::V) {
                    &s.v[..f.rows]
                } else {
                    &s.v[..]
                };
                let a = feedlin::Args { v, ..s.args() };
                let n = f.rows * f.cols;
                let (mut want, mut got) = (vec![0.0; n], vec![0.0; n]);
                let rw = compiled.call(k, &a, &mut want);
                let rg = m.call(k, &a, &mut got);
                match (&rw, &rg) {
                    (Ok(()), Ok(())) => {
                        if want.iter().all(|v| v.is_finite()) {
                            let d = rel_diff(&got, &want);
                            worst.push((d, info.name, f.name));
                            assert!(
                                d <= 1e-12,
                                "{} {}: loaded {got:?} compiled {want:?} (relative {d:e})",
                                info.name,
                                f.name
                            );
                            compared += 1;
                        } else {
                            assert_eq!(
                                want.iter().map(|v| v.is_finite()).collect::<Vec<_>>(),
                                got.iter().map(|v| v.is_finite()).collect::<Vec<_>>(),
                                "{} {}",
                                info.name,
                                f.name
                            );
                        }
                    }
                    (Err(e), Err(g)) => assert_eq!(
                        std::mem::discriminant(e),
                        std::mem::discriminant(g),
                        "{} {}",
                        info.name,
                        f.name
                    ),
                    _ => panic!("{} {}: compiled {rw:?}, loaded {rg:?}", info.name, f.name),
                }
            }
        }
        assert!(
            compared > 20 * info.functions.len(),
            "{}: only {compared} finite comparisons",
            info.name
        );
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    eprintln!(
        "worst relative differences: {:?}",
        &worst[..5.min(worst.len())]
    );
}

#[test]
fn a_loaded_model_describes_itself_as_the_compiled_one() {
    assert_eq!(
        std::env::current_dir().unwrap(),
        Path::new(env!("CARGO_MANIFEST_DIR"))
    );
    for compiled in MODELS {
        let (c, l) = (compiled.info(), load(compiled.info().name).info());
        assert_eq!((c.name, c.spec_path), (l.name, l.spec_path));
        assert_eq!(c.spec_hash, l.spec_hash, "{}", c.name);
        assert_eq!(c.state_names, l.state_names);
        assert_eq!(c.state_descriptions, l.state_descriptions);
        assert_eq!(
            (c.input_names, c.output_names, c.param_names),
            (l.input_names, l.output_names, l.param_names)
        );
        assert_eq!(
            (
                c.actuator_state_names,
                c.actuator_input_names,
                c.actuator_output_names
            ),
            (
                l.actuator_state_names,
                l.actuator_input_names,
                l.actuator_output_names
            )
        );
        assert_eq!(c.param_defaults, l.param_defaults);
        assert_eq!(
            (
                c.relative_degrees,
                c.full_relative_degrees,
                c.actuator_relative_degrees
            ),
            (
                l.relative_degrees,
                l.full_relative_degrees,
                l.actuator_relative_degrees
            )
        );
        assert_eq!(
            (c.has_actuators, c.has_c1c2, c.has_reference),
            (l.has_actuators, l.has_c1c2, l.has_reference)
        );
        assert_eq!(
            (c.det_beta_factored, c.singular_set, c.undefined_where),
            (l.det_beta_factored, l.singular_set, l.undefined_where)
        );
        assert_eq!(
            (
                c.full_det_beta_factored,
                c.full_singular_set,
                c.full_undefined_where
            ),
            (
                l.full_det_beta_factored,
                l.full_singular_set,
                l.full_undefined_where
            )
        );
        assert_eq!(c.report_text, l.report_text, "{}: report text", c.name);
        assert_eq!(c.report_json, l.report_json, "{}: report JSON", c.name);
        assert_eq!(c.doc, l.doc);
        assert_eq!(format!("{:?}", c.functions), format!("{:?}", l.functions));
        assert_eq!(format!("{:?}", c.checks), format!("{:?}", l.checks));
        assert_eq!(c.actuator_limits, l.actuator_limits);
        assert_eq!(c.actuator_rate_limits, l.actuator_rate_limits);
        assert_eq!(c.scenario, l.scenario);
        assert_eq!(c.uncertainty, l.uncertainty);
        let m = load(c.name);
        assert_eq!(compiled.estimation(), m.estimation(), "{}", c.name);
    }
}

#[test]
fn a_spec_error_is_the_located_message_of_check() {
    let dir = std::env::temp_dir().join(format!("feedlin-loaded-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.toml");
    std::fs::write(&p, "[parameters]\nm = 1.0\n[states]\nx = \"position [m]\"\n[inputs]\nu = \"force [N]\"\n[dynamics]\nx = \"u*q\"\n[outputs]\ny = \"x\"\n").unwrap();
    let e = loaded::load(&p)
        .err()
        .expect("an unknown symbol is refused");
    let text = e.to_string();
    assert!(
        text.contains(&format!("{}:8:", p.display())) && text.contains('q'),
        "{text}"
    );
    assert!(matches!(
        loaded::load(&dir.join("missing.toml")),
        Err(loaded::LoadError::Io(_))
    ));
}
