//! Firmware build of the C output: every bundled model's `--lang c --float f32` files cross-compile for a Cortex-M4F
//! (`arm-none-eabi-gcc -Os -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16`) with `-Werror`, call no double-precision
//! code (the M4F's FPU is single precision: a double would be software arithmetic), and link into an image against newlib.
//! Runs where arm-none-eabi-gcc is installed (`ARM_CC` names another); otherwise it says that it skipped and passes, since the cross
//! compiler is no dependency of the build. tools/firmware_sizes.py measures the flash bytes the README's "Firmware figures" give.

use std::path::{Path, PathBuf};
use std::process::Command;

const CPU: &[&str] = &[
    "-Os",
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfloat-abi=hard",
    "-mfpu=fpv4-sp-d16",
];
/// The C tests' warning set (tests/c_emitter.rs), and every implicit float-to-double promotion.
const WARN: &[&str] = &[
    "-std=c99",
    "-pedantic",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wdouble-promotion",
];
/// Double-precision libm entries and the EABI's software double arithmetic and conversions.
const DOUBLE: &[&str] = &[
    "sin", "cos", "tan", "exp", "log", "sqrt", "atan", "sinh", "cosh", "tanh", "pow", "fabs",
    "atan2",
];

fn compiler() -> Option<String> {
    let cc = std::env::var("ARM_CC").unwrap_or_else(|_| "arm-none-eabi-gcc".into());
    Command::new(&cc)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
        .then_some(cc)
}

fn run(cmd: &mut Command, what: &str) -> String {
    let o = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        o.status.success(),
        "{what} failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn every_bundled_models_f32_c_cross_compiles_for_a_cortex_m4f_without_warnings_or_doubles() {
    let Some(cc) = compiler() else {
        eprintln!("skipped: arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi to run the firmware build)");
        return;
    };
    let nm = cc.trim_end_matches("gcc").to_string() + "nm";
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let specs = feedlin_codegen::spec_files(&root.join("models")).unwrap();
    assert!(specs.len() > 1, "no bundled models found");
    let dir = tempdir("feedlin-firmware");
    run(
        Command::new(env!("CARGO_BIN_EXE_feedlin-codegen"))
            .arg("emit")
            .args(&specs)
            .args(["--lang", "c", "--float", "f32", "--out-dir"])
            .arg(&dir),
        "feedlin-codegen emit --lang c --float f32",
    );
    for spec in &specs {
        let name = spec.file_stem().unwrap().to_str().unwrap();
        let obj = dir.join(format!("{name}.o"));
        run(
            Command::new(&cc)
                .args(CPU)
                .args(WARN)
                .arg("-c")
                .arg(dir.join(format!("{name}.c")))
                .arg("-o")
                .arg(&obj),
            &format!("{name}.c for the Cortex-M4F"),
        );
        let undefined = run(Command::new(&nm).arg("-u").arg(&obj), "nm -u");
        let doubles: Vec<&str> = undefined
            .split_whitespace()
            .filter(|s| *s != "U")
            .filter(|s| {
                DOUBLE.contains(s) || s.starts_with("__aeabi_d") || s.starts_with("__aeabi_f2d")
            })
            .collect();
        assert!(
            doubles.is_empty(),
            "{name}.o calls double-precision code on a single-precision FPU: {doubles:?}"
        );
        // Every table function through NAME_call, so the linker keeps them all and each libm call must resolve in newlib.
        let main = dir.join(format!("main_{name}.c"));
        std::fs::write(
            &main,
            format!(
                "#include \"{name}.h\"\nstatic float buf[4096];\nint main(void) {{\n    {name}_params p;\n    int fn, err = 0;\n    {name}_params_default(&p);\n    \
                 for (fn = 0; fn < {name}_FN_COUNT; fn++) {{\n        err |= {name}_call(fn, buf, buf, buf, buf, buf, &p, buf);\n    }}\n    return err;\n}}\n"
            ),
        )
        .unwrap();
        run(
            Command::new(&cc)
                .args(CPU)
                .args(WARN)
                .args([
                    "-ffunction-sections",
                    "-Wl,--gc-sections",
                    "--specs=nano.specs",
                    "--specs=nosys.specs",
                ])
                .arg(format!("-I{}", dir.display()))
                .arg(&main)
                .arg(&obj)
                .arg("-lm")
                .arg("-o")
                .arg(dir.join(format!("{name}.elf"))),
            &format!("linking {name} against newlib"),
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
