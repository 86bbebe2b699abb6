//! Runs the generator over ../models/*.toml into OUT_DIR; a spec error fails the build with the rendered message.

fn main() {
    let manifest = std::path::PathBuf::from(
        std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"),
    );
    let models = manifest.join("../models");
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    println!("cargo:rerun-if-changed={}", models.display());
    println!("cargo:rerun-if-env-changed=FEEDLIN_LOCK_DIR");
    match feedlin_codegen::compile_dir(&models, "models", &out) {
        Ok(report) => {
            for f in &report.inputs {
                println!("cargo:rerun-if-changed={}", f.display());
            }
            for g in &report.models {
                for w in &g.warnings {
                    for line in w.to_string().lines() {
                        println!("cargo:warning={line}");
                    }
                }
            }
        }
        Err(errs) => {
            eprintln!("{errs}");
            eprintln!("run `cargo run -p feedlin-codegen -- check models/*.toml` for the same messages outside the build");
            std::process::exit(1);
        }
    }
}
