//! `feedlin eval` against an independent SymPy derivation (tools/independent_derivation.py) of b, beta, det beta and, with actuators, b_f, beta_f, det beta_f, N, C1, C2, for every model in models/ at random points, to 1e-8.
//! Needs python3 with sympy (.ci/run installs it).

mod common;

use common::{close, independent};
use std::path::Path;
use std::process::Command;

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
        let a: serde_json::Value = serde_json::from_slice(&ours.stdout).unwrap();
        let b = independent(&root.join(info.spec_path), &file);
        close(&a, &b, info.name, &mut errs);
        let _ = std::fs::remove_file(&file);
    }
    assert!(errs.is_empty(), "{}", errs.join("\n"));
}
