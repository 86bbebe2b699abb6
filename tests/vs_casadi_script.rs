//! The CasADi side of the side-by-side benchmark (tools/bench_vs_casadi.sh): tools/casadi_trirotor.py derives the tri-rotor's kernels and gcc compiles them into the shared library benches/vs_casadi.rs loads.
//! Runs only where Python can import casadi (and gcc exists); otherwise it says so and passes, since neither is a dependency of the default build.

use std::path::Path;
use std::process::Command;

#[test]
fn casadi_derivation_finds_the_reference_relative_degrees_and_its_c_compiles() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let importable = Command::new("python3")
        .args(["-c", "import casadi"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !importable {
        eprintln!("skipped: python3 cannot import casadi (pip install casadi to run the side-by-side benchmark)");
        return;
    }
    let out = std::env::temp_dir().join(format!("feedlin-casadi-test-{}", std::process::id()));
    let run = Command::new("python3")
        .arg(root.join("tools/casadi_trirotor.py"))
        .arg(root.join("models/trirotor.toml"))
        .arg(&out)
        .output()
        .expect("python3 runs");
    assert!(
        run.status.success(),
        "casadi_trirotor.py failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let ops: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("casadi_ops.json")).unwrap())
            .unwrap();
    // The reference (shared/trirotor-reference.md): degree 2 in every plant channel, 3 with the actuators.
    assert_eq!(
        ops["relative_degrees"],
        serde_json::json!([2, 2, 2, 2, 2, 2])
    );
    assert_eq!(
        ops["full_relative_degrees"],
        serde_json::json!([3, 3, 3, 3, 3, 3])
    );
    for f in ["plant_bb", "full_bb", "two_aux"] {
        assert!(
            ops[f].as_u64().is_some_and(|n| n > 0),
            "no operation count for {f}"
        );
    }
    if Command::new("gcc")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        let lib = out.join("libcasadi_kernels.so");
        let cc = Command::new("gcc")
            .args(["-O3", "-fPIC", "-shared", "-o"])
            .arg(&lib)
            .arg(out.join("casadi_kernels.c"))
            .output()
            .unwrap();
        assert!(
            cc.status.success(),
            "gcc failed: {}",
            String::from_utf8_lossy(&cc.stderr)
        );
        assert!(lib.exists());
    } else {
        eprintln!("gcc not found: the generated C was not compiled");
    }
    let _ = std::fs::remove_dir_all(&out);
}
