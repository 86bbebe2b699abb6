//! Vendored Rust without warnings: `feedlin-codegen emit --standalone` files dropped into a crate that depends on nalgebra alone, as
//! `mod NAME;` (src/NAME.rs) or through the emitted include file, build with `RUSTFLAGS="-D warnings"`: the file carries its own
//! documentation and lint allowances as inner attributes, so the vendoring crate writes no wrapper.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn emit(specs: &[&str], out: &Path, extra: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .arg("emit")
        .args(specs.iter().map(|s| root().join(s)))
        .arg("--out-dir")
        .arg(out)
        .arg("--standalone")
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "emit failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The tri-rotor (actuators, two-stage kernels), arm_lagrange (a Lagrangian model with servos) and pendulum_motor (a nonlinear drive)
/// as private `mod NAME;` items of which only one law is used, and the f32 tri-rotor through the emitted include file, also private.
#[test]
fn standalone_files_build_as_plain_modules_of_a_crate_under_deny_warnings() {
    let dir = tempdir("feedlin-vendored");
    let src = dir.join("src");
    let models = ["trirotor", "arm_lagrange", "pendulum_motor"];
    let specs: Vec<String> = models.iter().map(|m| format!("models/{m}.toml")).collect();
    let specs: Vec<&str> = specs.iter().map(String::as_str).collect();
    emit(&specs, &src, &[]);
    // The include file of this emission is not part of the crate: the modules are declared one by one below.
    std::fs::remove_file(src.join("feedlin_models.rs")).unwrap();
    emit(
        &["models/trirotor.toml"],
        &src.join("single"),
        &["--float", "f32"],
    );
    for m in models {
        let text = std::fs::read_to_string(src.join(format!("{m}.rs"))).unwrap();
        assert!(
            text.lines()
                .nth(1)
                .is_some_and(|l| l.starts_with("//! Model `")),
            "{m}.rs does not open with its own module documentation"
        );
        assert!(
            text.contains("#![allow("),
            "{m}.rs carries no inner lint allowance"
        );
    }
    std::fs::write(
        dir.join("Cargo.toml"),
        "[package]\nname = \"vendored\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n[dependencies]\nnalgebra = \"0.33\"\n\n[workspace]\n",
    )
    .unwrap();
    std::fs::write(
        src.join("lib.rs"),
        "//! A crate that vendors emitted laws.\n\nmod trirotor;\nmod arm_lagrange;\nmod pendulum_motor;\nmod single {\n    include!(\"single/feedlin_models.rs\");\n}\n\n\
         /// One law of each kind, so the modules are code-generated, not only type-checked; everything else is unused.\n\
         pub fn step(x: &nalgebra::SVector<f64, 12>, v: &nalgebra::SVector<f64, 6>) -> Option<(nalgebra::SVector<f64, 6>, nalgebra::SVector<f32, 6>)> {\n    \
         let u = trirotor::law(x, &trirotor::Params::default(), v).ok()?;\n    \
         let u32 = single::trirotor::law(&x.cast(), &single::trirotor::Params::default(), &v.cast()).ok()?;\n    \
         Some((u, u32))\n}\n\n\
         /// The other two models' plant laws at their default parameters.\n\
         pub fn others(xa: &nalgebra::SVector<f64, 4>, xp: &nalgebra::SVector<f64, 2>) -> bool {\n    \
         arm_lagrange::law(xa, &arm_lagrange::Params::default(), &nalgebra::SVector::zeros()).is_ok()\n        \
         && pendulum_motor::law(xp, &pendulum_motor::Params::default(), &nalgebra::SVector::zeros()).is_ok()\n}\n",
    )
    .unwrap();
    // Pin the workspace's dependency versions, so the build needs no network.
    std::fs::copy(root().join("Cargo.lock"), dir.join("Cargo.lock")).unwrap();
    // A target folder of its own beside the workspace's: the running `cargo test` holds the workspace's lock, and RUSTFLAGS
    // changes every fingerprint, so sharing one would rebuild the workspace's dependencies.
    let target = Path::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("vendored-check");
    let o = Command::new(env!("CARGO"))
        .args(["build", "--release", "--offline", "--quiet"])
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .env("RUSTFLAGS", "-D warnings")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the vendoring crate does not build under -D warnings:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
