//! The lane sine and cosine of the C output (codegen/src/backend/c/sincos_lanes.c, `feedlin_codegen::backend::c::lanes::TEXT`), compiled with the system C
//! compiler under `-std=c99 -pedantic -Wall -Wextra -Werror`, tested as codegen/tests/sincos_lanes.rs tests the Rust kernel: within 1 ulp
//! of the platform libm over [-1100, 1100] (every path) and on the special values, every lane within 1 ulp alone and in mixed calls;
//! and bit for bit the Rust kernel's result for every call (so C and Rust outputs get the same sines and cosines).

use feedlin_codegen::backend::rust::lanes::imp::lanes as rust_lanes;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn ulps(a: f64, b: f64) -> u64 {
    if a.is_nan() || b.is_nan() {
        return if a.is_nan() && b.is_nan() {
            0
        } else {
            u64::MAX
        };
    }
    let key = |v: f64| {
        let i = v.to_bits() as i64;
        if i < 0 {
            i64::MIN.wrapping_sub(i)
        } else {
            i
        }
    };
    key(a).abs_diff(key(b))
}

/// The kernel behind a driver that reads calls (an i32 lane count, then the lanes) from stdin and writes each call's sines then cosines.
fn driver() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("feedlin-sincos-c-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = format!(
        "#include <math.h>\n#include <stdint.h>\n#include <stdio.h>\n{}\n\
         int main(void) {{\n  int32_t n;\n  double x[8], s[8], c[8];\n\
           while (fread(&n, sizeof n, 1, stdin) == 1) {{\n\
             if (n < 1 || n > 8 || fread(x, sizeof x[0], (size_t)n, stdin) != (size_t)n) return 1;\n\
             feedlin_sincos_lanes(n, x, s, c);\n\
             fwrite(s, sizeof s[0], (size_t)n, stdout);\n  fwrite(c, sizeof c[0], (size_t)n, stdout);\n\
           }}\n  return 0;\n}}\n",
        feedlin_codegen::backend::c::lanes::TEXT
    );
    let c = dir.join("sincos.c");
    std::fs::write(&c, src).unwrap();
    let exe = dir.join("sincos");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(cc)
        .args([
            "-std=c99",
            "-pedantic",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-O2",
        ])
        .arg(&c)
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("a C compiler (cc)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Every call through the C kernel: per call its sines and cosines.
fn run(calls: &[Vec<f64>]) -> Vec<(Vec<f64>, Vec<f64>)> {
    let exe = driver();
    let mut input = Vec::new();
    for x in calls {
        input.extend_from_slice(&(x.len() as i32).to_ne_bytes());
        for v in x {
            input.extend_from_slice(&v.to_ne_bytes());
        }
    }
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&input).unwrap());
    let mut bytes = Vec::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_end(&mut bytes)
        .unwrap();
    writer.join().unwrap();
    assert!(child.wait().unwrap().success());
    let _ = std::fs::remove_dir_all(exe.parent().unwrap());
    let mut vals = bytes
        .chunks_exact(8)
        .map(|b| f64::from_ne_bytes(b.try_into().unwrap()));
    calls
        .iter()
        .map(|x| {
            let s: Vec<f64> = vals.by_ref().take(x.len()).collect();
            let c: Vec<f64> = vals.by_ref().take(x.len()).collect();
            (s, c)
        })
        .collect()
}

/// The Rust kernel on a call of 1, 2, 3 or 6 lanes.
fn rust(x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    match x.len() {
        1 => {
            let (s, c) = rust_lanes([x[0]]);
            (s.to_vec(), c.to_vec())
        }
        2 => {
            let (s, c) = rust_lanes([x[0], x[1]]);
            (s.to_vec(), c.to_vec())
        }
        3 => {
            let (s, c) = rust_lanes([x[0], x[1], x[2]]);
            (s.to_vec(), c.to_vec())
        }
        6 => {
            let (s, c) = rust_lanes(std::array::from_fn::<f64, 6, _>(|i| x[i]));
            (s.to_vec(), c.to_vec())
        }
        n => unreachable!("no call of {n} lanes"),
    }
}

/// Worst ulp distance to libm over every lane of every call, where, and whether every call equals the Rust kernel's bits.
fn check(calls: &[Vec<f64>]) -> (u64, f64, usize) {
    let out = run(calls);
    assert_eq!(out.len(), calls.len());
    let (mut max, mut at, mut differ) = (0u64, 0.0, 0usize);
    for (x, (s, c)) in calls.iter().zip(&out) {
        for i in 0..x.len() {
            let (ls, lc) = x[i].sin_cos();
            let d = ulps(s[i], ls).max(ulps(c[i], lc));
            if d > max {
                (max, at) = (d, x[i]);
            }
        }
        let (rs, rc) = rust(x);
        let same = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(p, q)| p.to_bits() == q.to_bits() || (p.is_nan() && q.is_nan()))
        };
        if !(same(s, &rs) && same(c, &rc)) {
            differ += 1;
        }
    }
    (max, at, differ)
}

fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn c_lane_sin_cos_is_within_1_ulp_of_libm_over_minus_1100_to_1100_and_equals_the_rust_kernel() {
    let mut r = rng(0x2545f4914f6cdd1d);
    let mut calls = vec![];
    for (scale, count) in [(1100.0, 1_000_000), (FRAC_PI_4, 500_000), (4.0, 500_000)] {
        for _ in 0..count {
            calls.push(vec![(2.0 * r() - 1.0) * scale]);
        }
    }
    for _ in 0..200_000 {
        let x: Vec<f64> = (0..6)
            .map(|i| (2.0 * r() - 1.0) * [0.7, 0.7, 2.0, 6.0, 50.0, 1100.0][i])
            .collect();
        calls.push(vec![x[0], x[1]]);
        calls.push(vec![x[2], x[3], x[4]]);
        calls.push(x);
    }
    let (max, at, differ) = check(&calls);
    eprintln!("C sincos_lanes against libm: at most {max} ulp (at x = {at:e}) over {} calls; {differ} differ from the Rust kernel", calls.len());
    assert!(max <= 1, "{max} ulp at x = {at:e}");
    assert_eq!(differ, 0, "calls where C and Rust kernels differ");
}

#[test]
fn c_lane_sin_cos_of_special_values_matches_libm_alone_and_beside_other_lanes() {
    let mut base = vec![
        FRAC_PI_4,
        1024.0,
        1e-300,
        5e-324,
        f64::MIN_POSITIVE,
        1.0,
        3.0,
    ];
    base.extend((1..=700).map(|k| k as f64 * FRAC_PI_2));
    let mut vals = vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    for b in base {
        for d in -4i64..=4 {
            let v = f64::from_bits((b.to_bits() as i64 + d) as u64);
            vals.push(v);
            vals.push(-v);
        }
    }
    // Alone (its own path), beside a small angle (the reduced path) and beside a large one (the fallback).
    let calls: Vec<Vec<f64>> = vals
        .iter()
        .flat_map(|&x| [vec![x], vec![0.1, x], vec![x, 2000.0]])
        .collect();
    let (max, at, differ) = check(&calls);
    assert!(max <= 1, "{max} ulp at x = {at:e}");
    assert_eq!(differ, 0, "calls where C and Rust kernels differ");
    // Signed zeros exactly as libm on every path; NaN for NaN and infinities.
    let zeros: Vec<Vec<f64>> = [0.0f64, -0.0]
        .iter()
        .flat_map(|&z| [vec![z], vec![z, 2.0], vec![z, 2000.0]])
        .collect();
    for (x, (s, c)) in zeros.iter().zip(run(&zeros)) {
        assert_eq!(
            (s[0].to_bits(), c[0]),
            (x[0].to_bits(), 1.0),
            "sin and cos of {:?}",
            x[0]
        );
    }
    let odd = vec![vec![f64::NAN], vec![f64::INFINITY], vec![f64::NEG_INFINITY]];
    for (x, (s, c)) in odd.iter().zip(run(&odd)) {
        assert!(
            s[0].is_nan() && c[0].is_nan(),
            "sin and cos of {} are NaN",
            x[0]
        );
    }
}
