//! Emits the tri-rotor standalone for no_std twice, in f64 and in f32, with the same Builder a firmware crate would use.

fn main() {
    for (dir, float) in [
        ("f64", feedlin_codegen::Float::F64),
        ("f32", feedlin_codegen::Float::F32),
    ] {
        let out =
            std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"))
                .join(dir);
        let built = feedlin_codegen::Builder::new()
            .specs_dir("../models")
            .display_prefix("models")
            .file("trirotor.toml")
            .out_dir(&out)
            .standalone(true)
            .no_std(true)
            .float(float)
            .compile();
        if let Err(e) = built {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
