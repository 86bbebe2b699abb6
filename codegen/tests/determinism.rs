//! Determinism: the same spec gives byte-identical generated code whatever was generated before it in the process, and in a fresh process.
//! Runs the `feedlin-codegen` binary only (no symbolica in this test process, so the child processes never wait on its lock).

use std::path::Path;
use std::process::Command;

fn emit(specs: &[&str], dir: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
        .current_dir(&root)
        .arg("emit")
        .args(specs)
        .arg("--out-dir")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn emit_is_byte_identical_across_runs_and_generation_orders() {
    let base = std::env::temp_dir().join(format!("feedlin-determinism-{}", std::process::id()));
    let (a, b) = ("models/two_link_arm.toml", "models/trirotor.toml");
    emit(&[a], &base.join("a"));
    emit(&[b, a], &base.join("ba"));
    emit(&[a, b, a], &base.join("aba"));
    let read = |d: &str, f: &str| std::fs::read_to_string(base.join(d).join(f)).unwrap();
    let same = |x: String, y: String, what: &str| {
        let line = x.lines().zip(y.lines()).position(|(a, b)| a != b);
        assert!(
            x == y,
            "{what}: first difference at line {:?}: {:?} vs {:?}",
            line.map(|l| l + 1),
            line.and_then(|l| x.lines().nth(l)),
            line.and_then(|l| y.lines().nth(l))
        );
    };
    same(
        read("a", "two_link_arm.rs"),
        read("ba", "two_link_arm.rs"),
        "A after B differs from A alone",
    );
    same(
        read("a", "two_link_arm.rs"),
        read("aba", "two_link_arm.rs"),
        "A generated twice in one process differs",
    );
    same(
        read("ba", "trirotor.rs"),
        read("aba", "trirotor.rs"),
        "B after A differs from B first",
    );
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn two_generator_processes_started_together_wait_for_each_other_instead_of_aborting() {
    // Unlicensed symbolica aborts a second concurrent user; the generator's file lock must make the second one wait.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
            .current_dir(&root)
            .args(["check", "models/trirotor.toml", "models/arm_servo.toml"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    for child in [a, b] {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "a concurrent generator run failed ({:?}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
