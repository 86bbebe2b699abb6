//! `feedlin report MODEL` prints the generator's report embedded at build time: the same JSON as `feedlin-codegen report SPEC --json`,
//! with the zero-dynamics verdicts, for every bundled model.

use std::path::Path;
use std::process::Command;

fn json(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON document on stdout")
}

#[test]
fn embedded_report_equals_the_generators_report_of_the_spec() {
    let feedlin = Path::new(env!("CARGO_BIN_EXE_feedlin"));
    // `cargo test --workspace` builds the generator's binary beside ours.
    let codegen = feedlin.with_file_name("feedlin-codegen");
    assert!(
        codegen.exists(),
        "{} is built by cargo test --workspace",
        codegen.display()
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for m in feedlin::MODELS {
        let name = m.info().name;
        let embedded = json(Command::new(feedlin).args(["report", name, "--json"]));
        let spec = root.join("models").join(format!("{name}.toml"));
        let direct = json(
            Command::new(&codegen)
                .current_dir(root)
                .arg("report")
                .arg(&spec)
                .arg("--json"),
        );
        assert_eq!(embedded, direct, "{name}");
        for sys in ["plant", "full"] {
            if !embedded[sys].is_null() {
                assert!(
                    embedded[sys]["zero_dynamics"]["dimension"].is_u64(),
                    "{name} {sys}"
                );
            }
        }
    }
}

#[test]
fn report_text_of_pvtol_says_not_minimum_phase_and_models_json_carries_the_verdict() {
    let out = Command::new(env!("CARGO_BIN_EXE_feedlin"))
        .args(["report", "pvtol"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("NOT minimum phase"));
    let models = json(Command::new(env!("CARGO_BIN_EXE_feedlin")).args(["models", "--json"]));
    let pvtol = models["models"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == "pvtol")
        .unwrap();
    assert_eq!(pvtol["zero_dynamics"]["minimum_phase"], false);
    let cart = models["models"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == "cart_pole")
        .unwrap();
    assert_eq!(cart["singular_set"], "cos(theta) = 0");
    assert_eq!(cart["undefined_where"], "M + m*sin(theta)^2 = 0");
}
