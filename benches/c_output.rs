//! The C output against the Rust output on the tri-rotor (issue 32): b_beta, full_b_beta, law and full_law of `feedlin-codegen emit
//! --lang c` (compiled with `gcc -O3` into a shared library, loaded with dlopen) beside the same functions of the compiled-in Rust module,
//! in one round-robin timing loop over the same 256 random states as benches/vs_casadi.rs (a table on stdout).
//! Run with `tools/bench_c.sh`, which emits and compiles the C and passes the library's path in `FEEDLIN_C_LIB`. Both sides are checked to
//! agree to 1e-14 relative (and to refuse alike) before anything is timed. `TIMES_JSON=path` writes the medians; `COUNT_KERNEL=name` runs
//! only that kernel through `fl_measure` (`COUNT_ROUNDS` passes, nothing timed) for `valgrind --tool=callgrind --toggle-collect=fl_measure`.

use feedlin::verify::Rng;
use feedlin_generated::trirotor as tr;
use nalgebra::{SMatrix, SVector};
use std::ffi::CString;
use std::hint::black_box;
use std::time::Instant;

type V6 = SVector<f64, 6>;
type M6 = SMatrix<f64, 6, 6>;
type X = SVector<f64, { tr::NX }>;
type Xa = SVector<f64, { tr::NA }>;

/// `int trirotor_b_beta(const double *x, const trirotor_params *p, double *b, double *beta)` and friends (the params struct is one
/// double per spec parameter in spec order, so `Params::to_array` is its layout).
type BBeta = unsafe extern "C" fn(*const f64, *const f64, *mut f64, *mut f64) -> i32;
type FullBBeta =
    unsafe extern "C" fn(*const f64, *const f64, *const f64, *mut f64, *mut f64) -> i32;
type Law = unsafe extern "C" fn(*const f64, *const f64, *const f64, *mut f64, *mut f64) -> i32;
type FullLaw =
    unsafe extern "C" fn(*const f64, *const f64, *const f64, *const f64, *mut f64, *mut f64) -> i32;
type ParamsDefault = unsafe extern "C" fn(*mut f64);

struct C {
    b_beta: BBeta,
    full_b_beta: FullBBeta,
    law: Law,
    full_law: FullLaw,
    p: [f64; tr::NP],
}

impl C {
    fn load(path: &str) -> C {
        let c = CString::new(path).unwrap();
        // SAFETY: dlopen with a NUL-terminated path; the library is plain C99 without initialisers.
        let lib = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW) };
        assert!(!lib.is_null(), "cannot dlopen {path}");
        let sym = |n: &str| {
            let c = CString::new(n).unwrap();
            // SAFETY: dlsym on a handle returned by dlopen, with a NUL-terminated name.
            let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
            assert!(!p.is_null(), "symbol {n} not found in {path}");
            p
        };
        // SAFETY: the C output declares exactly these signatures (trirotor.h).
        unsafe {
            let pd: ParamsDefault = std::mem::transmute(sym("trirotor_params_default"));
            let mut p = [0.0; tr::NP];
            pd(p.as_mut_ptr());
            C {
                b_beta: std::mem::transmute(sym("trirotor_b_beta")),
                full_b_beta: std::mem::transmute(sym("trirotor_full_b_beta")),
                law: std::mem::transmute(sym("trirotor_law")),
                full_law: std::mem::transmute(sym("trirotor_full_law")),
                p,
            }
        }
    }
    fn b_beta(&self, x: &X) -> ([f64; 6], [f64; 36]) {
        let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
        // SAFETY: buffers of the sizes trirotor.h documents.
        unsafe {
            (self.b_beta)(
                x.as_ptr(),
                self.p.as_ptr(),
                b.as_mut_ptr(),
                beta.as_mut_ptr(),
            )
        };
        (b, beta)
    }
    fn full_b_beta(&self, x: &X, xa: &Xa) -> ([f64; 6], [f64; 36]) {
        let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
        // SAFETY: as above.
        unsafe {
            (self.full_b_beta)(
                x.as_ptr(),
                xa.as_ptr(),
                self.p.as_ptr(),
                b.as_mut_ptr(),
                beta.as_mut_ptr(),
            )
        };
        (b, beta)
    }
    fn law(&self, x: &X, v: &V6) -> Result<[f64; 6], i32> {
        let mut u = [0.0; 6];
        // SAFETY: as above; a NULL margin is allowed.
        let rc = unsafe {
            (self.law)(
                x.as_ptr(),
                self.p.as_ptr(),
                v.as_ptr(),
                u.as_mut_ptr(),
                std::ptr::null_mut(),
            )
        };
        if rc == 0 {
            Ok(u)
        } else {
            Err(rc)
        }
    }
    fn full_law(&self, x: &X, xa: &Xa, v: &V6) -> Result<[f64; 6], i32> {
        let mut u = [0.0; 6];
        // SAFETY: as above.
        let rc = unsafe {
            (self.full_law)(
                x.as_ptr(),
                xa.as_ptr(),
                self.p.as_ptr(),
                v.as_ptr(),
                u.as_mut_ptr(),
                std::ptr::null_mut(),
            )
        };
        if rc == 0 {
            Ok(u)
        } else {
            Err(rc)
        }
    }
}

/// The trampoline every kernel goes through in the instruction-count mode (`COUNT_KERNEL`): callgrind collects only inside it.
#[no_mangle]
#[inline(never)]
fn fl_measure(f: &mut dyn FnMut(&State), s: &State) {
    f(s)
}

struct State {
    x: X,
    xa: Xa,
    v: V6,
}

/// The states of benches/vs_casadi.rs (same seed and ranges).
fn states(n: usize) -> Vec<State> {
    let mut rng = Rng(11);
    (0..n)
        .map(|_| {
            let x = X::from_fn(|_, _| rng.signed(0.05, 0.6));
            let xa = Xa::from_fn(|i, _| {
                if i < 3 {
                    rng.range(450.0, 750.0)
                } else {
                    rng.range(0.0, 0.15)
                }
            });
            let v = V6::from_fn(|_, _| rng.signed(0.1, 1.0));
            let _vdot = V6::from_fn(|_, _| rng.signed(0.1, 1.0));
            State { x, xa, v }
        })
        .collect()
}

/// Worst relative difference, max-norm scaled by the Rust value.
fn rel(rust: &[f64], c: &[f64]) -> f64 {
    let scale = rust.iter().fold(f64::MIN_POSITIVE, |a, v| a.max(v.abs()));
    rust.iter()
        .zip(c)
        .fold(0.0, |a, (r, c)| a.max((r - c).abs() / scale))
}

/// Beta row-major from nalgebra's column-major matrix.
fn rows(m: &M6) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

fn agreement(c: &C, ss: &[State], p: &tr::Params) -> [f64; 4] {
    let mut w = [0.0f64; 4];
    for s in ss {
        let (rb, rbeta) = tr::b_beta(&s.x, p);
        let (cb, cbeta) = c.b_beta(&s.x);
        w[0] = w[0]
            .max(rel(rb.as_slice(), &cb))
            .max(rel(&rows(&rbeta), &cbeta));
        let (rb, rbeta) = tr::full_b_beta(&s.x, &s.xa, p);
        let (cb, cbeta) = c.full_b_beta(&s.x, &s.xa);
        w[1] = w[1]
            .max(rel(rb.as_slice(), &cb))
            .max(rel(&rows(&rbeta), &cbeta));
        match (tr::law(&s.x, p, &s.v), c.law(&s.x, &s.v)) {
            (Ok(r), Ok(cu)) => w[2] = w[2].max(rel(r.as_slice(), &cu)),
            (r, cu) => assert!(r.is_err() && cu.is_err(), "law: Rust {r:?}, C {cu:?}"),
        }
        match (
            tr::full_law(&s.x, &s.xa, p, &s.v),
            c.full_law(&s.x, &s.xa, &s.v),
        ) {
            (Ok(r), Ok(cu)) => w[3] = w[3].max(rel(r.as_slice(), &cu)),
            (r, cu) => assert!(r.is_err() && cu.is_err(), "full_law: Rust {r:?}, C {cu:?}"),
        }
    }
    w
}

type Timed<'a> = (String, Box<dyn FnMut(&State) + 'a>);

/// Per-kernel nanoseconds per call: one pass over every state per round, kernels interleaved round-robin.
fn time_round_robin(kernels: &mut [Timed<'_>], ss: &[State], rounds: usize) -> Vec<Vec<f64>> {
    let mut samples = vec![vec![]; kernels.len()];
    for round in 0..rounds + 5 {
        for (k, (_, f)) in kernels.iter_mut().enumerate() {
            let t = Instant::now();
            for s in ss {
                f(black_box(s));
            }
            if round >= 5 {
                samples[k].push(t.elapsed().as_nanos() as f64 / ss.len() as f64);
            }
        }
    }
    samples
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

#[inline(never)]
fn bb(x: &X, p: &tr::Params) -> (V6, M6) {
    tr::b_beta(x, p)
}

#[inline(never)]
fn fbb(x: &X, xa: &Xa, p: &tr::Params) -> (V6, M6) {
    tr::full_b_beta(x, xa, p)
}

#[inline(never)]
fn law(x: &X, p: &tr::Params, v: &V6) -> Result<V6, feedlin_generated::LawError> {
    tr::law(x, p, v)
}

#[inline(never)]
fn full_law(x: &X, xa: &Xa, p: &tr::Params, v: &V6) -> Result<V6, feedlin_generated::LawError> {
    tr::full_law(x, xa, p, v)
}

fn main() {
    let Ok(path) = std::env::var("FEEDLIN_C_LIB") else {
        println!("FEEDLIN_C_LIB is not set: run tools/bench_c.sh, which emits the tri-rotor's C, compiles it and passes its shared library here.");
        return;
    };
    let c = C::load(&path);
    let p = tr::Params::default();
    assert_eq!(c.p, p.to_array(), "C and Rust default parameters");
    let ss = states(256);
    let count = std::env::var("COUNT_KERNEL").ok();
    if count.is_none() {
        let w = agreement(&c, &ss, &p);
        println!("C against Rust over {} states (worst relative difference): b_beta {:.1e}, full_b_beta {:.1e}, law {:.1e}, full_law {:.1e}", ss.len(), w[0], w[1], w[2], w[3]);
        assert!(
            w.iter().all(|e| *e <= 1e-14),
            "C and Rust disagree beyond 1e-14: not timing"
        );
    }
    let (pp, cc) = (&p, &c);
    let rows = ["b_beta", "full_b_beta", "law", "full_law"];
    let mut kernels: Vec<Timed> = vec![
        (
            "b_beta|Rust".into(),
            Box::new(|s: &State| {
                black_box(bb(&s.x, pp));
            }),
        ),
        ("b_beta|C".into(), {
            // Outputs into buffers the closure keeps (not zeroed and returned per call: that cost 200 instructions of harness per call).
            let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
            Box::new(move |s: &State| {
                // SAFETY: buffers of the sizes trirotor.h documents.
                unsafe {
                    (cc.b_beta)(
                        s.x.as_ptr(),
                        cc.p.as_ptr(),
                        b.as_mut_ptr(),
                        beta.as_mut_ptr(),
                    )
                };
                black_box((&b, &beta));
            })
        }),
        (
            "full_b_beta|Rust".into(),
            Box::new(|s: &State| {
                black_box(fbb(&s.x, &s.xa, pp));
            }),
        ),
        ("full_b_beta|C".into(), {
            let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
            Box::new(move |s: &State| {
                // SAFETY: as above.
                unsafe {
                    (cc.full_b_beta)(
                        s.x.as_ptr(),
                        s.xa.as_ptr(),
                        cc.p.as_ptr(),
                        b.as_mut_ptr(),
                        beta.as_mut_ptr(),
                    )
                };
                black_box((&b, &beta));
            })
        }),
        (
            "law|Rust".into(),
            Box::new(|s: &State| {
                let _ = black_box(law(&s.x, pp, &s.v));
            }),
        ),
        ("law|C".into(), {
            let mut u = [0.0; 6];
            Box::new(move |s: &State| {
                // SAFETY: as above; a NULL margin is allowed.
                let rc = unsafe {
                    (cc.law)(
                        s.x.as_ptr(),
                        cc.p.as_ptr(),
                        s.v.as_ptr(),
                        u.as_mut_ptr(),
                        std::ptr::null_mut(),
                    )
                };
                black_box((rc, &u));
            })
        }),
        (
            "full_law|Rust".into(),
            Box::new(|s: &State| {
                let _ = black_box(full_law(&s.x, &s.xa, pp, &s.v));
            }),
        ),
        ("full_law|C".into(), {
            let mut u = [0.0; 6];
            Box::new(move |s: &State| {
                // SAFETY: as above.
                let rc = unsafe {
                    (cc.full_law)(
                        s.x.as_ptr(),
                        s.xa.as_ptr(),
                        cc.p.as_ptr(),
                        s.v.as_ptr(),
                        u.as_mut_ptr(),
                        std::ptr::null_mut(),
                    )
                };
                black_box((rc, &u));
            })
        }),
    ];
    if let Some(which) = count {
        let n: usize = std::env::var("COUNT_ROUNDS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(4);
        let k = kernels
            .iter()
            .position(|(name, _)| *name == which)
            .unwrap_or_else(|| panic!("COUNT_KERNEL {which:?} is no kernel"));
        let f = &mut kernels[k].1;
        for _ in 0..n {
            for s in &ss {
                fl_measure(f, black_box(s));
            }
        }
        println!("calls {}", n * ss.len());
        return;
    }
    let rounds: usize = std::env::var("ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let samples = time_round_robin(&mut kernels, &ss, rounds);
    let med: Vec<f64> = samples.iter().map(|s| quantile(s, 0.5)).collect();
    println!(
        "\n{rounds} rounds over {} states; ns/call: median (10 %-90 % of rounds)\n",
        ss.len()
    );
    println!("| function | Rust ns | C ns | C / Rust |");
    println!("|---|---|---|---|");
    let cell = |k: usize| {
        format!(
            "{:.1} ({:.1}-{:.1})",
            med[k],
            quantile(&samples[k], 0.1),
            quantile(&samples[k], 0.9)
        )
    };
    let mut json = vec![];
    for (r, name) in rows.iter().enumerate() {
        let (kr, kc) = (2 * r, 2 * r + 1);
        println!(
            "| {name} | {} | {} | {:.2} |",
            cell(kr),
            cell(kc),
            med[kc] / med[kr]
        );
        json.push(format!(
            "\"{name}|Rust\": {:.2}, \"{name}|C\": {:.2}",
            med[kr], med[kc]
        ));
    }
    if let Ok(out) = std::env::var("TIMES_JSON") {
        std::fs::write(out, format!("{{{}}}\n", json.join(", "))).expect("TIMES_JSON is writable");
    }
}
