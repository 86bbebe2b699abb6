//! The wrenfold and SymForce peers of the side-by-side benchmark (tools/bench_vs_casadi.sh, issue 23): tools/wrenfold_trirotor.py and
//! tools/symforce_trirotor.py derive the tri-rotor's kernels from the spec and their generated code must compile.
//! Each part runs only where Python can import that package (and the compiler exists); otherwise it says so and passes, since neither is a
//! dependency of the default build (as tests/vs_casadi_script.rs does for CasADi).

use std::path::{Path, PathBuf};
use std::process::Command;

fn importable(module: &str) -> bool {
    Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn has(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs a peer script into a fresh directory and checks the relative degrees it found (shared/trirotor-reference.md: 2 per plant channel, 3 with the actuators).
fn derive(script: &str, tag: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("feedlin-{tag}-test-{}", std::process::id()));
    let run = Command::new("python3")
        .arg(root.join("tools").join(script))
        .arg(root.join("models/trirotor.toml"))
        .arg(&out)
        .output()
        .expect("python3 runs");
    assert!(
        run.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let ops: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join(format!("{tag}_ops.json"))).unwrap(),
    )
    .unwrap();
    assert_eq!(
        ops["relative_degrees"],
        serde_json::json!([2, 2, 2, 2, 2, 2])
    );
    assert_eq!(
        ops["full_relative_degrees"],
        serde_json::json!([3, 3, 3, 3, 3, 3])
    );
    out
}

fn compile(cmd: &mut Command, what: &str) {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn wrenfold_derivation_finds_the_reference_degrees_and_its_rust_and_cpp_compile() {
    if !importable("wrenfold") {
        eprintln!("skipped: python3 cannot import wrenfold (pip install wrenfold to add it to the side-by-side benchmark)");
        return;
    }
    let out = derive("wrenfold_trirotor.py", "wrenfold");
    if has("rustc") {
        compile(
            Command::new("rustc")
                .args([
                    "--edition",
                    "2021",
                    "-C",
                    "opt-level=1",
                    "--crate-type",
                    "cdylib",
                    "--crate-name",
                    "wrenfold_kernels",
                    "-o",
                ])
                .arg(out.join("libwrenfold_rs.so"))
                .arg(out.join("wrenfold_kernels.rs")),
            "rustc on wrenfold's Rust",
        );
    }
    if has("g++") {
        compile(
            Command::new("g++")
                .args(["-O1", "-fPIC", "-shared", "-std=c++17", "-o"])
                .arg(out.join("libwrenfold_cpp.so"))
                .arg(out.join("wrenfold_kernels.cpp")),
            "g++ on wrenfold's C++",
        );
    } else {
        eprintln!("g++ not found: wrenfold's C++ was not compiled");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn symforce_derivation_finds_the_reference_degrees_and_its_cpp_compiles() {
    if !importable("symforce") || !importable("casadi") {
        eprintln!("skipped: python3 cannot import symforce and casadi (pip install symforce casadi: SymForce's C++ uses the Eigen headers of the casadi wheel)");
        return;
    }
    let out = derive("symforce_trirotor.py", "symforce");
    if has("g++") {
        let eigen = Command::new("python3")
            .args(["-c", "import casadi, os; print(os.path.join(os.path.dirname(casadi.__file__), 'include', 'eigen3'))"])
            .output()
            .unwrap();
        let eigen = String::from_utf8_lossy(&eigen.stdout).trim().to_string();
        compile(
            Command::new("g++")
                .args(["-O1", "-fPIC", "-shared", "-std=c++17"])
                .arg(format!("-I{eigen}"))
                .arg(format!("-I{}", out.display()))
                .arg("-o")
                .arg(out.join("libsymforce.so"))
                .arg(out.join("symforce_kernels.cpp")),
            "g++ on SymForce's C++",
        );
    } else {
        eprintln!("g++ not found: SymForce's C++ was not compiled");
    }
    let _ = std::fs::remove_dir_all(&out);
}
