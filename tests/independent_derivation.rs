//! `feedlin eval` against an independent SymPy derivation (tools/independent_derivation.py) of b, beta, det beta and, with actuators, b_f, beta_f, det beta_f, N, C1, C2, for every model in models/ at random points, to 1e-8.
//! Needs python3 with sympy (.ci/run installs it).

use std::path::Path;
use std::process::Command;

fn close(a: &serde_json::Value, b: &serde_json::Value, path: &str, errs: &mut Vec<String>) {
    match (a, b) {
        (serde_json::Value::Array(x), serde_json::Value::Array(y)) => {
            if x.len() != y.len() {
                errs.push(format!("{path}: length {} vs {}", x.len(), y.len()));
                return;
            }
            let scale = x
                .iter()
                .flat_map(|v| v.as_array().cloned().unwrap_or_else(|| vec![v.clone()]))
                .filter_map(|v| v.as_f64())
                .fold(0.0f64, |m, v| m.max(v.abs()));
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                match (p.as_f64(), q.as_f64()) {
                    (Some(p), Some(q)) => {
                        if (p - q).abs() > 1e-8 * p.abs().max(q.abs()).max(scale * 1e-3).max(1e-300)
                        {
                            errs.push(format!("{path}[{i}]: feedlin {p} vs sympy {q}"));
                        }
                    }
                    _ => close(p, q, &format!("{path}[{i}]"), errs),
                }
            }
        }
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, v) in x {
                match y.get(k) {
                    Some(w) => close(v, w, &format!("{path}.{k}"), errs),
                    None => errs.push(format!("{path}.{k}: missing in the independent derivation")),
                }
            }
        }
        (p, q) => match (p.as_f64(), q.as_f64()) {
            (Some(p), Some(q)) if (p - q).abs() <= 1e-8 * p.abs().max(q.abs()).max(1e-300) => {}
            _ if p == q => {}
            _ => errs.push(format!("{path}: feedlin {p} vs sympy {q}")),
        },
    }
}

#[test]
fn eval_agrees_with_an_independent_sympy_derivation_for_every_model() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut rng = feedlin::verify::Rng(99);
    let mut errs = vec![];
    for m in feedlin::MODELS {
        let info = m.info();
        let point = serde_json::json!({
            "states": (0..info.state_names.len()).map(|_| rng.signed(0.1, 1.0)).collect::<Vec<_>>(),
            "actuator_states": (0..info.actuator_state_names.len()).map(|_| rng.range(0.3, 1.5)).collect::<Vec<_>>(),
        });
        let mut point = point;
        if !info.has_actuators {
            point.as_object_mut().unwrap().remove("actuator_states");
        }
        let file = std::env::temp_dir().join(format!(
            "feedlin-point-{}-{}.json",
            info.name,
            std::process::id()
        ));
        std::fs::write(&file, point.to_string()).unwrap();
        let ours = Command::new(env!("CARGO_BIN_EXE_feedlin"))
            .args(["eval", info.name, "--at"])
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            ours.status.success(),
            "{}",
            String::from_utf8_lossy(&ours.stderr)
        );
        let theirs = Command::new("python3")
            .arg(root.join("tools/independent_derivation.py"))
            .arg(root.join(info.spec_path))
            .arg(&file)
            .output()
            .expect("python3 with sympy is needed (pip install sympy)");
        assert!(
            theirs.status.success(),
            "independent derivation failed for {}: {}",
            info.name,
            String::from_utf8_lossy(&theirs.stderr)
        );
        let a: serde_json::Value = serde_json::from_slice(&ours.stdout).unwrap();
        let b: serde_json::Value = serde_json::from_slice(
            theirs
                .stdout
                .rsplit(|c| *c == b'\n')
                .find(|l| !l.is_empty())
                .unwrap(),
        )
        .unwrap();
        close(&a, &b, info.name, &mut errs);
        let _ = std::fs::remove_file(&file);
    }
    assert!(errs.is_empty(), "{}", errs.join("\n"));
}
