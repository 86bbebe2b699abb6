//! examples/downstream, a user's crate with its own models/, a five-line build.rs on `feedlin_codegen::Builder` and the generic CLI as main.rs:
//! it builds (with this workspace's target folder, so symbolica is not compiled again), lists its own model, passes `verify`,
//! and its `eval` agrees with the independent SymPy derivation.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn build_downstream() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let target = Path::new(env!("CARGO_BIN_EXE_feedlin"))
        .parent()
        .and_then(Path::parent)
        .expect("binaries live in TARGET/PROFILE/");
    let o = Command::new(env!("CARGO"))
        .args(["build", "--release", "--locked", "--manifest-path"])
        .arg(root.join("examples/downstream/Cargo.toml"))
        .env("CARGO_TARGET_DIR", target)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "examples/downstream does not build:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    target
        .join("release")
        .join(format!("downstream{}", std::env::consts::EXE_SUFFIX))
}

fn run(bin: &Path, args: &[&str]) -> std::process::Output {
    Command::new(bin).args(args).output().unwrap()
}

#[test]
fn downstream_crate_gets_the_whole_cli_for_its_own_model() {
    let bin = build_downstream();
    let models = run(&bin, &["models"]);
    assert!(models.status.success());
    assert_eq!(
        String::from_utf8_lossy(&models.stdout).trim(),
        "cart_pole",
        "only the crate's own models, not the bundled ones"
    );

    let verify = run(&bin, &["verify"]);
    assert!(
        verify.status.success(),
        "verify failed:\n{}{}",
        String::from_utf8_lossy(&verify.stdout),
        String::from_utf8_lossy(&verify.stderr)
    );

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut errs = vec![];
    for (k, states) in [
        [0.1, 0.3, -0.2, 0.5],
        [-1.0, -0.7, 0.4, -1.2],
        [2.0, 1.1, 0.0, 0.3],
    ]
    .iter()
    .enumerate()
    {
        let point = std::env::temp_dir().join(format!(
            "feedlin-downstream-{}-{k}.json",
            std::process::id()
        ));
        std::fs::write(&point, serde_json::json!({ "states": states }).to_string()).unwrap();
        let ours = run(
            &bin,
            &["eval", "cart_pole", "--at", point.to_str().unwrap()],
        );
        assert!(
            ours.status.success(),
            "{}",
            String::from_utf8_lossy(&ours.stderr)
        );
        let a: serde_json::Value = serde_json::from_slice(&ours.stdout).unwrap();
        let b = common::independent(
            &root.join("examples/downstream/models/cart_pole.toml"),
            &point,
        );
        common::close(&a, &b, "cart_pole", &mut errs);
        let _ = std::fs::remove_file(&point);
    }
    assert!(errs.is_empty(), "{}", errs.join("\n"));

    let usage = run(
        &bin,
        &["simulate", "no_such_model", "--case", "1", "--out-dir", "x"],
    );
    assert_eq!(
        usage.status.code(),
        Some(2),
        "an unknown model is a usage error, as in feedlin itself"
    );
}
