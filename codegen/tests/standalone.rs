//! `feedlin-codegen emit --standalone --no-std` output builds in a fresh `#![no_std]` crate whose only dependencies are nalgebra
//! (no default features, `libm`) and libm, in f64 and f32: no feedlin crate, no symbolica, no `std::` path. And `emit --no-std`
//! (the feedlin-model interface, with the two-stage kernels and their two-lane module) builds under `#![no_std]` without warnings.
//! Both are plain private modules of the crate (`mod NAME;`, no wrapper): each file carries its own lint allowances.

use std::path::{Path, PathBuf};
use std::process::Command;

fn emit(spec: &str, out: &Path, extra: &[&str]) {
    emit_with(spec, out, &[&["--standalone"], extra].concat());
}

fn emit_with(spec: &str, out: &Path, extra: &[&str]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .args([
            "emit",
            root.join(spec).to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
            "--no-std",
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "emit failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn standalone_no_std_emission_builds_in_a_fresh_no_std_crate_with_only_nalgebra_and_libm() {
    let dir = tempdir("feedlin-standalone");
    let src = dir.join("src");
    emit("models/trirotor.toml", &src.join("f64"), &[]);
    emit(
        "models/trirotor.toml",
        &src.join("f32"),
        &["--float", "f32"],
    );
    for f in ["f64/trirotor.rs", "f32/trirotor.rs"] {
        let text = std::fs::read_to_string(src.join(f)).unwrap();
        assert_eq!(text.matches("std::").count(), 0, "{f} names std");
        assert!(
            !text.contains("feedlin_model"),
            "{f} refers to a feedlin crate"
        );
    }
    std::fs::write(
        dir.join("Cargo.toml"),
        "[package]\nname = \"firmware\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n[dependencies]\nnalgebra = { version = \"0.33\", default-features = false, features = [\"libm\"] }\nlibm = \"0.2\"\n\n[workspace]\n",
    )
    .unwrap();
    std::fs::write(
        src.join("lib.rs"),
        "#![no_std]\n#![deny(warnings)]\n#[path = \"f64/trirotor.rs\"]\nmod f64;\n#[path = \"f32/trirotor.rs\"]\nmod f32;\n\n/// Forces code generation of the laws, not only type checking.\npub fn step(x: &nalgebra::SVector<f32, 12>, v: &nalgebra::SVector<f32, 6>) -> Option<nalgebra::SVector<f32, 6>> {\n    f32::law(x, &f32::Params::default(), v).ok()\n}\n",
    )
    .unwrap();
    // Pin the same dependency versions as this workspace.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::copy(root.join("Cargo.lock"), dir.join("Cargo.lock")).unwrap();
    // A target folder of its own beside the workspace's: the running `cargo test` holds the workspace's lock.
    let target = Path::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("standalone-check");
    let o = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the standalone no_std crate does not build:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn no_std_emission_with_the_interface_builds_its_kernels_and_lane_kernels_under_no_std() {
    let dir = tempdir("feedlin-nostd-interface");
    let src = dir.join("src");
    emit_with("models/trirotor.toml", &src, &[]);
    let text = std::fs::read_to_string(src.join("trirotor.rs")).unwrap();
    assert!(
        text.contains("pub mod lanes"),
        "the two-stage kernels' lane module is emitted"
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::write(
        dir.join("Cargo.toml"),
        format!(
            "[package]\nname = \"firmware\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n[dependencies]\nfeedlin-model = {{ path = \"{}\" }}\nlibm = \"0.2\"\n\n[workspace]\n",
            root.join("model").display()
        ),
    )
    .unwrap();
    std::fs::write(
        src.join("lib.rs"),
        "#![no_std]\n#![deny(warnings)]\nmod trirotor;\n\n/// Forces code generation of both kernel sets, not only type checking.\npub fn kernels(p: trirotor::Params) -> (trirotor::Kernels, trirotor::lanes::Kernels2) {\n    (trirotor::Kernels::new(p, p), trirotor::lanes::Kernels2::new([p, p], [p, p]))\n}\n",
    )
    .unwrap();
    std::fs::copy(root.join("Cargo.lock"), dir.join("Cargo.lock")).unwrap();
    let target = Path::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("nostd-interface-check");
    let o = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the no_std crate with the interface does not build:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
