//! The laws stay free of the generator (issue 33, item 4): built with `default-features = false`, the runtime library `feedlin`
//! does not depend on symbolica, nor do the generated laws (`feedlin-generated`) or the interface they implement (`feedlin-model`);
//! only the default feature `generator` (plants loaded at run time) brings it in, and with it the loaded plants' JIT (Cranelift),
//! which the same builds are free of. A user shipping compiled laws therefore does not ship symbolica. Checked with `cargo tree` on this workspace's lock file (it compiles nothing and needs no network: `--offline`).

use std::process::Command;

/// The packages `package` depends on for its own code (normal dependencies, transitively; build scripts and tests excluded, as
/// they are not part of what a user ships), with the given extra `cargo tree` flags.
fn shipped_dependencies(package: &str, flags: &[&str]) -> Vec<String> {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args([
            "--manifest-path",
            concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"),
        ])
        .args(["-p", package])
        .args(flags)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package} {flags:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("cargo tree prints UTF-8")
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

fn has(deps: &[String], name: &str) -> bool {
    deps.iter().any(|d| d == name)
}

#[test]
fn without_default_features_neither_the_runtime_nor_the_generated_laws_depend_on_symbolica() {
    let runtime = shipped_dependencies("feedlin", &["--no-default-features"]);
    assert!(
        has(&runtime, "feedlin-model"),
        "the listing is of feedlin: {runtime:?}"
    );
    assert!(
        !has(&runtime, "symbolica"),
        "feedlin --no-default-features depends on symbolica"
    );
    assert!(
        !has(&runtime, "feedlin-codegen"),
        "feedlin --no-default-features depends on the generator"
    );
    // Nor on the loaded plants' JIT (Cranelift), which only the generator's loaded models use.
    assert!(
        !runtime
            .iter()
            .any(|d| d == "feedlin-jit" || d.starts_with("cranelift")),
        "feedlin --no-default-features depends on the JIT: {runtime:?}"
    );
    // What a user's laws are: the generated crate (its build script runs the generator, which is not shipped) and the interface.
    for package in ["feedlin-generated", "feedlin-model"] {
        let deps = shipped_dependencies(package, &[]);
        assert!(!has(&deps, "symbolica"), "{package} depends on symbolica");
        assert!(
            !has(&deps, "cranelift-codegen"),
            "{package} depends on Cranelift"
        );
    }
}

#[test]
fn the_default_features_bring_the_generator_and_symbolica() {
    // The other side of the check above, so that it can fail: the same query sees symbolica where it is.
    let full = shipped_dependencies("feedlin", &[]);
    assert!(
        has(&full, "feedlin-codegen") && has(&full, "symbolica"),
        "{full:?}"
    );
    assert!(
        has(&full, "feedlin-jit") && has(&full, "cranelift-jit"),
        "{full:?}"
    );
    let laws = shipped_dependencies(
        "feedlin",
        &["--no-default-features", "--features", "bundled"],
    );
    assert!(
        has(&laws, "feedlin-generated")
            && !has(&laws, "symbolica")
            && !has(&laws, "cranelift-codegen"),
        "{laws:?}"
    );
}
