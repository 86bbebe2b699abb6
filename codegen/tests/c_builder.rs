//! `Builder::lang(Lang::C)`: a build script (or a CMake/Make project's generator step) gets `NAME.h` and `NAME.c` per spec, which compile with
//! `-Wall -Wextra -Werror -std=c99 -pedantic` and link against only libm; a spec error writes nothing.

use feedlin_codegen::{Builder, Float, Lang};
use std::path::Path;

fn fresh(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("feedlin-cbuild-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn builder_with_lang_c_writes_a_header_and_source_that_compile_and_link() {
    let out = fresh("ok");
    let specs = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ok");
    Builder::new()
        .specs_dir(&specs)
        .out_dir(&out)
        .cargo_metadata(false)
        .lang(Lang::C)
        .compile()
        .unwrap_or_else(|e| panic!("{e}"));
    let (h, c) = (out.join("pendulum.h"), out.join("pendulum.c"));
    let header = std::fs::read_to_string(&h).expect("pendulum.h");
    assert!(header.contains("int pendulum_law(const double *x, const pendulum_params *p, const double *v, double *u, double *margin);"), "{header}");
    assert!(header.contains(
        "int pendulum_b_beta(const double *x, const pendulum_params *p, double *b, double *beta);"
    ));
    let main = out.join("main.c");
    std::fs::write(
        &main,
        "#include \"pendulum.h\"\nint main(void) { pendulum_params p; double x[2] = {0.3, 0.1}, v[1] = {0.2}, u[1], m; pendulum_params_default(&p); return pendulum_law(x, &p, v, u, &m); }\n",
    )
    .unwrap();
    let exe = out.join("main");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = std::process::Command::new(cc)
        .args(["-Wall", "-Wextra", "-Werror", "-std=c99", "-pedantic"])
        .arg(&main)
        .arg(&c)
        .arg("-I")
        .arg(&out)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("a C compiler");
    assert!(
        built.status.success(),
        "{}",
        String::from_utf8_lossy(&built.stderr)
    );
    let ran = std::process::Command::new(&exe).status().unwrap();
    assert_eq!(ran.code(), Some(0), "the law returns 0 at a regular state");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn builder_with_lang_c_and_f32_writes_single_precision() {
    let out = fresh("f32");
    let specs = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ok");
    Builder::new()
        .specs_dir(&specs)
        .out_dir(&out)
        .cargo_metadata(false)
        .lang(Lang::C)
        .float(Float::F32)
        .compile()
        .unwrap_or_else(|e| panic!("{e}"));
    let header = std::fs::read_to_string(out.join("pendulum.h")).unwrap();
    assert!(header.contains("int pendulum_law(const float *x, const pendulum_params *p, const float *v, float *u, float *margin);"), "{header}");
    let _ = std::fs::remove_dir_all(&out);
}
