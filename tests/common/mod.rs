//! Helpers shared by the integration tests that compare `feedlin eval` with the independent SymPy derivation.

use std::path::Path;
use std::process::Command;

/// Keys of `feedlin eval` that the independent derivation does not compute (the normal-form coordinates, alpha, the pivot-ratio margin and the law's verdicts, DESIGN.md 4c); `close` skips them instead of reporting them missing.
pub const NOT_DERIVED: [&str; 5] = ["t", "alpha", "singularity_margin", "singular", "law"];

/// Compares two JSON documents number by number to 1e-8 relative (with a floor of 1e-3 of each array's largest entry), collecting mismatches.
pub fn close(a: &serde_json::Value, b: &serde_json::Value, path: &str, errs: &mut Vec<String>) {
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
            for (k, v) in x.iter().filter(|(k, _)| !NOT_DERIVED.contains(&k.as_str())) {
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

/// Runs tools/independent_derivation.py on a spec at a point and returns its JSON.
pub fn independent(spec: &Path, point: &Path) -> serde_json::Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let theirs = Command::new("python3")
        .arg(root.join("tools/independent_derivation.py"))
        .arg(spec)
        .arg(point)
        .output()
        .expect("python3 with sympy is needed (pip install sympy)");
    assert!(
        theirs.status.success(),
        "independent derivation failed for {}: {}",
        spec.display(),
        String::from_utf8_lossy(&theirs.stderr)
    );
    serde_json::from_slice(
        theirs
            .stdout
            .rsplit(|c| *c == b'\n')
            .find(|l| !l.is_empty())
            .unwrap(),
    )
    .unwrap()
}
