//! Side-by-side benchmark: feedlin's generated tri-rotor functions against CasADi's generated C for the same quantities, in one timing loop over the same 256 random states (a table on stdout).
//! Run with `tools/bench_vs_casadi.sh`, which derives the CasADi kernels (tools/casadi_trirotor.py), compiles them with `gcc -O3` into a shared library and passes its path in `CASADI_KERNELS`.
//! Every dense solve (in the laws and, for CasADi, after its b and beta) is the same unrolled LU, `tr::lu_solve6`, and both two-stage steps factorise the plant's beta once
//! for u and u' (`tr::beta_factor_solve`, `BetaLu::solve`); feedlin's two-stage inner law solves with the actuator's diagonal beta_a through `act_law` (the pattern-specialised `act_beta_solve`).
//! Both sides are checked to agree to 1e-10 relative before anything is timed; kernels are timed round-robin (one pass over all states per kernel per round), and the table shows the median and the 10-90 % spread over rounds.
//! Peers (issue 23): `PEER_KERNELS=name=lib.so:prefix,...` adds other generators' plant and full-system kernels (wrenfold's Rust and C++, SymForce's C++; tools/bench_vs_casadi.sh builds them),
//! each exporting `{prefix}plant_bb(x, p, b, beta)` and `{prefix}full_bb(x, xa, p, b, beta)` (beta row-major), checked against CasADi to 1e-10 before timing and timed in the same round-robin;
//! their law rows are their b and beta followed by the same `lu_solve6` (behind the non-inlined `unrolled_solve`, as CasADi's, so that callgrind can attribute it). `TIMES_JSON=path` writes the medians; `COUNT_KERNEL="row|column"` runs only that kernel through `fl_measure`
//! (`COUNT_ROUNDS` passes, nothing timed) for `valgrind --tool=callgrind --toggle-collect=fl_measure`, which the script uses for instruction counts per call.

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

/// CasADi's calling convention for generated functions.
type CasFn = unsafe extern "C" fn(*const *const f64, *mut *mut f64, *mut i64, *mut f64, i32) -> i32;
type CasWork = unsafe extern "C" fn(*mut i64, *mut i64, *mut i64, *mut i64) -> i32;

/// One CasADi function from the shared library with its work arrays.
struct Kernel {
    f: CasFn,
    /// Argument and result pointer arrays: CasADi may use entries past its inputs and outputs as scratch, up to the sizes its work query reports.
    arg: Vec<*const f64>,
    res: Vec<*mut f64>,
    iw: Vec<i64>,
    w: Vec<f64>,
}

impl Kernel {
    fn load(lib: *mut libc::c_void, name: &str) -> Kernel {
        let sym = |n: &str| {
            let c = CString::new(n).unwrap();
            // SAFETY: dlsym on a handle returned by dlopen, with a NUL-terminated name.
            let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
            assert!(!p.is_null(), "symbol {n} not found in CASADI_KERNELS");
            p
        };
        // SAFETY: CasADi exports these symbols with exactly these C signatures.
        let (f, work): (CasFn, CasWork) = unsafe {
            (
                std::mem::transmute::<*mut libc::c_void, CasFn>(sym(name)),
                std::mem::transmute::<*mut libc::c_void, CasWork>(sym(&format!("{name}_work"))),
            )
        };
        let (mut a, mut r, mut iw, mut w) = (0, 0, 0, 0);
        // SAFETY: the work query writes four integers.
        unsafe { work(&mut a, &mut r, &mut iw, &mut w) };
        Kernel {
            f,
            arg: vec![std::ptr::null(); a.max(4) as usize],
            res: vec![std::ptr::null_mut(); r.max(6) as usize],
            iw: vec![0; iw.max(1) as usize],
            w: vec![0.0; w.max(1) as usize],
        }
    }

    #[inline(never)]
    fn call(&mut self, args: &[&[f64]], res: &mut [&mut [f64]]) {
        for (k, s) in args.iter().enumerate() {
            self.arg[k] = s.as_ptr();
        }
        for (k, s) in res.iter_mut().enumerate() {
            self.res[k] = s.as_mut_ptr();
        }
        // SAFETY: argument and result buffers have the sizes the CasADi function was generated for (checked by the agreement test below).
        let rc = unsafe {
            (self.f)(
                self.arg.as_ptr(),
                self.res.as_mut_ptr(),
                self.iw.as_mut_ptr(),
                self.w.as_mut_ptr(),
                0,
            )
        };
        debug_assert_eq!(rc, 0);
    }
}

/// CasADi's kernels behind typed wrappers with the same shapes as feedlin's functions.
struct Cas {
    plant: Kernel,
    full: Kernel,
    aux: Kernel,
}

/// What the two-stage step needs besides b and beta (CasADi computes it in one fused function).
struct Aux {
    b_dot: V6,
    beta_dot: M6,
    yd: V6,
    jac: M6,
    ba: V6,
    betaa: M6,
}

fn row_major(m: &mut M6, s: &[f64; 36]) {
    *m = M6::from_row_slice(s);
}

impl Cas {
    fn b_beta(&mut self, x: &X, p: &[f64]) -> (V6, M6) {
        let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
        self.plant
            .call(&[x.as_slice(), p], &mut [&mut b, &mut beta]);
        (V6::from(b), M6::from_row_slice(&beta))
    }
    fn full_b_beta(&mut self, x: &X, xa: &Xa, p: &[f64]) -> (V6, M6) {
        let (mut b, mut beta) = ([0.0; 6], [0.0; 36]);
        self.full
            .call(&[x.as_slice(), xa.as_slice(), p], &mut [&mut b, &mut beta]);
        (V6::from(b), M6::from_row_slice(&beta))
    }
    fn aux(&mut self, x: &X, xa: &Xa, u: &V6, p: &[f64]) -> Aux {
        let mut o = (
            [0.0; 6], [0.0; 36], [0.0; 6], [0.0; 36], [0.0; 6], [0.0; 36],
        );
        self.aux.call(
            &[x.as_slice(), xa.as_slice(), u.as_slice(), p],
            &mut [&mut o.0, &mut o.1, &mut o.2, &mut o.3, &mut o.4, &mut o.5],
        );
        let mut a = Aux {
            b_dot: V6::from(o.0),
            beta_dot: M6::zeros(),
            yd: V6::from(o.2),
            jac: M6::zeros(),
            ba: V6::from(o.4),
            betaa: M6::zeros(),
        };
        row_major(&mut a.beta_dot, &o.1);
        row_major(&mut a.jac, &o.3);
        row_major(&mut a.betaa, &o.5);
        a
    }
}

/// A peer generator's kernels from its shared library: `{prefix}plant_bb(x, p, b, beta)` and `{prefix}full_bb(x, xa, p, b, beta)`, beta row-major.
struct Peer {
    name: String,
    plant: PeerPlant,
    full: PeerFull,
}

type PeerPlant = unsafe extern "C" fn(*const f64, *const f64, *mut f64, *mut f64);
type PeerFull = unsafe extern "C" fn(*const f64, *const f64, *const f64, *mut f64, *mut f64);

/// Result buffers for the peers, 32-byte aligned (SymForce writes Eigen's fixed-size matrices in place).
#[repr(C, align(32))]
struct PeerOut {
    b: [f64; 8],
    beta: [f64; 36],
}

impl Peer {
    /// `spec` is `name=path:prefix`.
    fn load(spec: &str) -> Peer {
        let (name, rest) = spec
            .split_once('=')
            .expect("PEER_KERNELS entries are name=lib.so:prefix");
        let (path, prefix) = rest
            .rsplit_once(':')
            .expect("PEER_KERNELS entries are name=lib.so:prefix");
        let c = CString::new(path).unwrap();
        // SAFETY: dlopen with a NUL-terminated path.
        let lib = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW) };
        assert!(!lib.is_null(), "cannot dlopen {path}");
        let sym = |n: String| {
            let c = CString::new(n.clone()).unwrap();
            // SAFETY: dlsym on a handle returned by dlopen, with a NUL-terminated name.
            let p = unsafe { libc::dlsym(lib, c.as_ptr()) };
            assert!(!p.is_null(), "symbol {n} not found in {path}");
            p
        };
        // SAFETY: the peer scripts export exactly these C signatures.
        unsafe {
            Peer {
                name: name.to_string(),
                plant: std::mem::transmute::<*mut libc::c_void, PeerPlant>(sym(format!(
                    "{prefix}plant_bb"
                ))),
                full: std::mem::transmute::<*mut libc::c_void, PeerFull>(sym(format!(
                    "{prefix}full_bb"
                ))),
            }
        }
    }
    #[inline(never)]
    fn b_beta(&self, x: &X, p: &[f64]) -> (V6, M6) {
        let mut o = PeerOut {
            b: [0.0; 8],
            beta: [0.0; 36],
        };
        // SAFETY: input and output buffers have the sizes the peer was generated for.
        unsafe {
            (self.plant)(
                x.as_ptr(),
                p.as_ptr(),
                o.b.as_mut_ptr(),
                o.beta.as_mut_ptr(),
            )
        };
        (
            V6::from_column_slice(&o.b[..6]),
            M6::from_row_slice(&o.beta),
        )
    }
    #[inline(never)]
    fn full_b_beta(&self, x: &X, xa: &Xa, p: &[f64]) -> (V6, M6) {
        let mut o = PeerOut {
            b: [0.0; 8],
            beta: [0.0; 36],
        };
        // SAFETY: as above.
        unsafe {
            (self.full)(
                x.as_ptr(),
                xa.as_ptr(),
                p.as_ptr(),
                o.b.as_mut_ptr(),
                o.beta.as_mut_ptr(),
            )
        };
        (
            V6::from_column_slice(&o.b[..6]),
            M6::from_row_slice(&o.beta),
        )
    }
}

/// Worst relative error of a peer against CasADi over the states: b, beta, b_f, beta_f.
fn peer_agreement(peer: &Peer, c: &mut Cas, ss: &[State], pv: &[f64]) -> [f64; 4] {
    let mut w = [0.0f64; 4];
    for s in ss {
        let (pb, pbeta) = peer.b_beta(&s.x, pv);
        let (cb, cbeta) = c.b_beta(&s.x, pv);
        let (pfb, pfbeta) = peer.full_b_beta(&s.x, &s.xa, pv);
        let (cfb, cfbeta) = c.full_b_beta(&s.x, &s.xa, pv);
        let e = [
            rel_err(&pb, &cb),
            rel_err(&pbeta, &cbeta),
            rel_err(&pfb, &cfb),
            rel_err(&pfbeta, &cfbeta),
        ];
        for (w, e) in w.iter_mut().zip(e) {
            *w = w.max(e);
        }
    }
    w
}

/// The trampoline every kernel goes through in the instruction-count mode (`COUNT_KERNEL`): callgrind collects only inside it.
#[no_mangle]
#[inline(never)]
fn fl_measure(f: &mut dyn FnMut(&State), s: &State) {
    f(s)
}

/// One sample: plant and actuator state, virtual input and its rate.
struct State {
    /// Position in the sample list.
    i: usize,
    x: X,
    xa: Xa,
    v: V6,
    vdot: V6,
}

fn states(n: usize) -> Vec<State> {
    let mut rng = Rng(11);
    (0..n)
        .map(|i| State {
            i,
            x: X::from_fn(|_, _| rng.signed(0.05, 0.6)),
            xa: Xa::from_fn(|i, _| {
                if i < 3 {
                    rng.range(450.0, 750.0)
                } else {
                    rng.range(0.0, 0.15)
                }
            }),
            v: V6::from_fn(|_, _| rng.signed(0.1, 1.0)),
            vdot: V6::from_fn(|_, _| rng.signed(0.1, 1.0)),
        })
        .collect()
}

/// The inner-loop gain of benches/laws.rs.
const INNER_GAIN: f64 = 150.0;

/// feedlin's two-stage step: outer law, u' = beta^-1 (v' - b' - beta' u) along x', reference and its rate, inner first-order backstepping.
/// b, beta, b' and beta' come from one function (`b_beta_rates`, trigonometry once), the reference and its Jacobian from one function, and the inner law
/// solves with the actuator's diagonal beta_a through the pattern-specialised solve (`act_law`). beta is factorised once for u and u' (`beta_factor_solve`,
/// then `BetaLu::solve`: the same bits as two fused `lu_solve6`).
#[inline(never)]
fn feedlin_two_stage(s: &State, p: &tr::Params) -> V6 {
    let (b, beta, b_dot, beta_dot) = tr::b_beta_rates(&s.x, &s.xa, p);
    let (u, lu) = tr::beta_factor_solve(&beta, &(s.v - b)).unwrap();
    let udot = lu.solve(&(s.vdot - b_dot - beta_dot * u)).unwrap();
    let (yd, jac) = tr::reference_with_jacobian(&u, p);
    let va = jac * udot - (s.xa - yd) * INNER_GAIN;
    tr::act_law(&s.xa, p, &va).unwrap()
}

/// The step with two fused solves instead of one factorisation (a breakdown row; the second round's step).
#[inline(never)]
fn feedlin_two_stage_two_solves(s: &State, p: &tr::Params) -> V6 {
    let (b, beta, b_dot, beta_dot) = tr::b_beta_rates(&s.x, &s.xa, p);
    let u = tr::lu_solve6(&beta, &(s.v - b)).unwrap();
    let udot = tr::lu_solve6(&beta, &(s.vdot - b_dot - beta_dot * u)).unwrap();
    let (yd, jac) = tr::reference_with_jacobian(&u, p);
    let va = jac * udot - (s.xa - yd) * INNER_GAIN;
    tr::act_law(&s.xa, p, &va).unwrap()
}

/// The step with b' + beta' u from `b_beta_u_dot` along `xdot(drive)` instead of `b_beta_rates` (a breakdown row).
#[inline(never)]
fn feedlin_two_stage_u_dot(s: &State, p: &tr::Params) -> V6 {
    let (b, beta) = tr::b_beta(&s.x, p);
    let u = tr::lu_solve6(&beta, &(s.v - b)).unwrap();
    let xdot = tr::xdot(&s.x, &tr::drive(&s.xa, p), p);
    let udot = tr::lu_solve6(&beta, &(s.vdot - tr::b_beta_u_dot(&s.x, &xdot, &u, p))).unwrap();
    let (yd, jac) = tr::reference_with_jacobian(&u, p);
    let va = jac * udot - (s.xa - yd) * INNER_GAIN;
    tr::act_law(&s.xa, p, &va).unwrap()
}

/// The same step composed as before issue 8's second round: three dense 6 x 6 solves, b' and beta' separately.
#[inline(never)]
fn feedlin_two_stage_composed(s: &State, p: &tr::Params) -> V6 {
    let (b, beta) = tr::b_beta(&s.x, p);
    let u = tr::lu_solve6(&beta, &(s.v - b)).unwrap();
    let xdot = tr::xdot(&s.x, &tr::drive(&s.xa, p), p);
    let rhs = s.vdot - tr::b_dot(&s.x, &xdot, p) - tr::beta_dot(&s.x, &xdot, p) * u;
    let udot = tr::lu_solve6(&beta, &rhs).unwrap();
    let yd_dot = tr::reference_jacobian(&u, p) * udot;
    let va = yd_dot - (s.xa - tr::reference(&u, p)) * INNER_GAIN;
    tr::lu_solve6(&tr::act_beta(&s.xa, p), &(va - tr::act_b(&s.xa, p))).unwrap()
}

/// The same step with CasADi's kernels and the same plant solves (one factorisation for u and u'); the actuator law solves CasADi's dense beta_a with `lu_solve6`.
#[inline(never)]
fn casadi_two_stage(c: &mut Cas, s: &State, p: &[f64]) -> V6 {
    let (b, beta) = c.b_beta(&s.x, p);
    let (u, lu) = tr::beta_factor_solve(&beta, &(s.v - b)).unwrap();
    let a = c.aux(&s.x, &s.xa, &u, p);
    let udot = lu.solve(&(s.vdot - a.b_dot - a.beta_dot * u)).unwrap();
    let va = a.jac * udot - (s.xa - a.yd) * INNER_GAIN;
    tr::lu_solve6(&a.betaa, &(va - a.ba)).unwrap()
}

fn rel_err<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) -> f64 {
    let scale = b.amax().max(f64::MIN_POSITIVE);
    (a - b).amax() / scale
}

/// Checks that both sides compute the same numbers at every state; returns the worst relative error per quantity.
fn agreement(c: &mut Cas, ss: &[State], p: &tr::Params, pv: &[f64]) -> Vec<(&'static str, f64)> {
    let mut worst = vec![
        ("b", 0.0f64),
        ("beta", 0.0),
        ("b_f", 0.0),
        ("beta_f", 0.0),
        ("b_dot", 0.0),
        ("beta_dot", 0.0),
        ("reference", 0.0),
        ("ref jacobian", 0.0),
        ("act_b", 0.0),
        ("act_beta", 0.0),
        ("two-stage u_a", 0.0),
        ("fused vs composed step", 0.0),
        ("b_beta_u_dot step", 0.0),
        ("two fused solves step", 0.0),
    ];
    for s in ss {
        let (fb, fbeta) = tr::b_beta(&s.x, p);
        let (cb, cbeta) = c.b_beta(&s.x, pv);
        let (ffb, ffbeta) = tr::full_b_beta(&s.x, &s.xa, p);
        let (cfb, cfbeta) = c.full_b_beta(&s.x, &s.xa, pv);
        let u = tr::law(&s.x, p, &s.v).unwrap();
        let xdot = tr::xdot(&s.x, &tr::drive(&s.xa, p), p);
        let a = c.aux(&s.x, &s.xa, &u, pv);
        let e = [
            rel_err(&fb, &cb),
            rel_err(&fbeta, &cbeta),
            rel_err(&ffb, &cfb),
            rel_err(&ffbeta, &cfbeta),
            rel_err(&tr::b_dot(&s.x, &xdot, p), &a.b_dot),
            rel_err(&tr::beta_dot(&s.x, &xdot, p), &a.beta_dot),
            rel_err(&tr::reference(&u, p), &a.yd),
            rel_err(&tr::reference_jacobian(&u, p), &a.jac),
            rel_err(&tr::act_b(&s.xa, p), &a.ba),
            rel_err(&tr::act_beta(&s.xa, p), &a.betaa),
            rel_err(&feedlin_two_stage(s, p), &casadi_two_stage(c, s, pv)),
            rel_err(&feedlin_two_stage_composed(s, p), &feedlin_two_stage(s, p)),
            rel_err(&feedlin_two_stage_u_dot(s, p), &feedlin_two_stage(s, p)),
            rel_err(
                &feedlin_two_stage_two_solves(s, p),
                &feedlin_two_stage(s, p),
            ),
        ];
        for (w, e) in worst.iter_mut().zip(e) {
            w.1 = w.1.max(e);
        }
    }
    worst
}

/// A named kernel called once per state.
type Timed<'a> = (&'static str, Box<dyn FnMut(&State) + 'a>);

/// Per-kernel nanoseconds per call: one pass over every state per round, kernels interleaved round-robin.
fn time_round_robin(kernels: &mut [Timed<'_>], ss: &[State], rounds: usize) -> Vec<Vec<f64>> {
    let mut samples = vec![vec![]; kernels.len()];
    for round in 0..rounds + 5 {
        for (k, (_, f)) in kernels.iter_mut().enumerate() {
            let t = Instant::now();
            for s in ss {
                f(black_box(s));
            }
            let ns = t.elapsed().as_nanos() as f64 / ss.len() as f64;
            // The first rounds warm caches and branch predictors.
            if round >= 5 {
                samples[k].push(ns);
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

fn main() {
    let Some(path) = std::env::var_os("CASADI_KERNELS") else {
        println!("CASADI_KERNELS is not set: run tools/bench_vs_casadi.sh, which builds CasADi's kernels and passes their shared library here.");
        return;
    };
    let c = CString::new(path.to_string_lossy().as_bytes()).unwrap();
    // SAFETY: dlopen with a NUL-terminated path; the library has no initialisers beyond CasADi's plain C.
    let lib = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW) };
    assert!(!lib.is_null(), "cannot dlopen {}", path.to_string_lossy());
    let mut cas = Cas {
        plant: Kernel::load(lib, "plant_bb"),
        full: Kernel::load(lib, "full_bb"),
        aux: Kernel::load(lib, "two_aux"),
    };
    let peers: Vec<Peer> = std::env::var("PEER_KERNELS")
        .unwrap_or_default()
        .split(',')
        .filter(|e| !e.is_empty())
        .map(Peer::load)
        .collect();
    let p = tr::Params::default();
    let pv = p.to_array();
    let ss = states(256);
    let count_kernel = std::env::var("COUNT_KERNEL").ok();
    if count_kernel.is_none() {
        let agree = agreement(&mut cas, &ss, &p, &pv);
        println!(
            "agreement over {} states (worst relative error, max-norm scaled):",
            ss.len()
        );
        for (n, e) in &agree {
            println!("  {n:<14} {e:.2e}");
        }
        assert!(
            agree.iter().all(|(_, e)| *e < 1e-10),
            "feedlin and CasADi disagree beyond 1e-10 relative: not timing"
        );
        for peer in &peers {
            let w = peer_agreement(peer, &mut cas, &ss, &pv);
            println!(
                "  {} against CasADi: b {:.2e}, beta {:.2e}, b_f {:.2e}, beta_f {:.2e}",
                peer.name, w[0], w[1], w[2], w[3]
            );
            assert!(
                w.iter().all(|e| *e < 1e-10),
                "{} and CasADi disagree beyond 1e-10 relative: not timing",
                peer.name
            );
        }
    }
    let rounds: usize = std::env::var("ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    // The solve alone, on each state's beta and v - b: the interface's generic LU against the emitted unrolled one.
    let systems: Vec<(M6, V6)> = ss
        .iter()
        .map(|s| {
            let (b, beta) = tr::b_beta(&s.x, &p);
            (beta, s.v - b)
        })
        .collect();
    let sys = &systems;
    let cas = std::cell::RefCell::new(cas);
    let pvs = &pv;
    let pp = &p;
    let us: Vec<V6> = ss
        .iter()
        .map(|s| tr::law(&s.x, pp, &s.v).unwrap())
        .collect();
    let usr = &us;
    let xdots: Vec<X> = ss
        .iter()
        .map(|s| tr::xdot(&s.x, &tr::drive(&s.xa, pp), pp))
        .collect();
    let xds = &xdots;
    let rows = [
        "plant b + beta",
        "full b_f + beta_f",
        "plant law (solve included)",
        "classical full law",
        "two-stage step",
    ];
    let mut columns = vec!["feedlin".to_string(), "CasADi".to_string()];
    columns.extend(peers.iter().map(|q| q.name.clone()));
    // (row, column, kernel): the table's cells.
    let mut cells: Vec<(usize, usize, Timed)> = vec![
        (
            0,
            0,
            (
                "feedlin b_beta",
                Box::new(|s: &State| consume(black_box(bb(&s.x, pp)))),
            ),
        ),
        (
            0,
            1,
            (
                "casadi plant_bb",
                Box::new(|s: &State| consume(black_box(cas.borrow_mut().b_beta(&s.x, pvs)))),
            ),
        ),
        (
            1,
            0,
            (
                "feedlin full_b_beta",
                Box::new(|s: &State| consume(black_box(fbb(&s.x, &s.xa, pp)))),
            ),
        ),
        (
            1,
            1,
            (
                "casadi full_bb",
                Box::new(|s: &State| {
                    consume(black_box(cas.borrow_mut().full_b_beta(&s.x, &s.xa, pvs)))
                }),
            ),
        ),
        (
            2,
            0,
            (
                "feedlin law",
                Box::new(|s: &State| consume(black_box(law(&s.x, pp, &s.v)))),
            ),
        ),
        (
            2,
            1,
            (
                "casadi plant_bb + solve",
                Box::new(|s: &State| {
                    let (b, beta) = cas.borrow_mut().b_beta(&s.x, pvs);
                    consume(black_box(unrolled_solve(&beta, &(s.v - b))))
                }),
            ),
        ),
        (
            3,
            0,
            (
                "feedlin full_law",
                Box::new(|s: &State| consume(black_box(full_law(&s.x, &s.xa, pp, &s.v)))),
            ),
        ),
        (
            3,
            1,
            (
                "casadi full_bb + solve",
                Box::new(|s: &State| {
                    let (b, beta) = cas.borrow_mut().full_b_beta(&s.x, &s.xa, pvs);
                    consume(black_box(unrolled_solve(&beta, &(s.v - b))))
                }),
            ),
        ),
        (
            4,
            0,
            (
                "feedlin two-stage",
                Box::new(|s: &State| consume(black_box(feedlin_two_stage(s, pp)))),
            ),
        ),
        (
            4,
            1,
            (
                "casadi two-stage",
                Box::new(|s: &State| {
                    consume(black_box(casadi_two_stage(&mut cas.borrow_mut(), s, pvs)))
                }),
            ),
        ),
    ];
    for (k, q) in peers.iter().enumerate() {
        let col = 2 + k;
        cells.push((
            0,
            col,
            (
                "peer plant_bb",
                Box::new(move |s: &State| consume(black_box(q.b_beta(&s.x, pvs)))),
            ),
        ));
        cells.push((
            1,
            col,
            (
                "peer full_bb",
                Box::new(move |s: &State| consume(black_box(q.full_b_beta(&s.x, &s.xa, pvs)))),
            ),
        ));
        cells.push((
            2,
            col,
            (
                "peer plant_bb + solve",
                Box::new(move |s: &State| {
                    let (b, beta) = q.b_beta(&s.x, pvs);
                    consume(black_box(unrolled_solve(&beta, &(s.v - b))))
                }),
            ),
        ));
        cells.push((
            3,
            col,
            (
                "peer full_bb + solve",
                Box::new(move |s: &State| {
                    let (b, beta) = q.full_b_beta(&s.x, &s.xa, pvs);
                    consume(black_box(unrolled_solve(&beta, &(s.v - b))))
                }),
            ),
        ));
    }
    let ncells = cells.len();
    let cell_at: Vec<(usize, usize)> = cells.iter().map(|c| (c.0, c.1)).collect();
    let mut kernels: Vec<Timed> = cells.into_iter().map(|c| c.2).collect();
    let solve_at = kernels.len();
    kernels.push((
        "generic solve",
        Box::new(move |s: &State| {
            let (a, r) = &sys[s.i];
            consume(black_box(generic_solve(a, r)))
        }),
    ));
    kernels.push((
        "unrolled lu_solve6",
        Box::new(move |s: &State| {
            let (a, r) = &sys[s.i];
            consume(black_box(unrolled_solve(a, r)))
        }),
    ));
    // The two-stage step's pieces, for the breakdown below the table.
    let pieces: Vec<Timed> = vec![
        (
            "two-stage, composed as before",
            Box::new(|s: &State| consume(black_box(feedlin_two_stage_composed(s, pp)))),
        ),
        (
            "two-stage with two fused solves",
            Box::new(|s: &State| consume(black_box(feedlin_two_stage_two_solves(s, pp)))),
        ),
        (
            "two-stage with b_beta_u_dot",
            Box::new(|s: &State| consume(black_box(feedlin_two_stage_u_dot(s, pp)))),
        ),
        (
            "b_beta_rates",
            Box::new(|s: &State| consume(black_box(tr::b_beta_rates(&s.x, &s.xa, pp)))),
        ),
        (
            "reference_with_jacobian",
            Box::new(move |s: &State| {
                consume(black_box(tr::reference_with_jacobian(&usr[s.i], pp)))
            }),
        ),
        (
            "xdot(drive)",
            Box::new(|s: &State| consume(black_box(tr::xdot(&s.x, &tr::drive(&s.xa, pp), pp)))),
        ),
        (
            "b_beta_u_dot",
            Box::new(move |s: &State| {
                consume(black_box(tr::b_beta_u_dot(&s.x, &xds[s.i], &usr[s.i], pp)))
            }),
        ),
        (
            "b_dot + beta_dot u",
            Box::new(move |s: &State| {
                let xd = &xds[s.i];
                consume(black_box(
                    tr::b_dot(&s.x, xd, pp) + tr::beta_dot(&s.x, xd, pp) * usr[s.i],
                ))
            }),
        ),
        (
            "reference + jacobian",
            Box::new(move |s: &State| {
                consume(black_box((
                    tr::reference(&usr[s.i], pp),
                    tr::reference_jacobian(&usr[s.i], pp),
                )))
            }),
        ),
        (
            "act_law",
            Box::new(|s: &State| consume(black_box(tr::act_law(&s.xa, pp, &s.v)))),
        ),
        (
            "libm sin_cos, the 3 plant angles",
            Box::new(|s: &State| consume(black_box(trig_floor::<3>(&[s.x[6], s.x[7], s.x[8]])))),
        ),
        (
            "libm sin_cos, the 6 full angles",
            Box::new(|s: &State| {
                consume(black_box(trig_floor::<6>(&[
                    s.x[6], s.x[7], s.x[8], s.xa[3], s.xa[4], s.xa[5],
                ])))
            }),
        ),
    ];
    let npieces = pieces.len();
    kernels.extend(pieces);
    if let Some(which) = count_kernel {
        // Instruction-count mode: one kernel, every call through fl_measure, nothing timed or printed but the call count.
        let k = (0..ncells)
            .find(|&k| format!("{}|{}", rows[cell_at[k].0], columns[cell_at[k].1]) == which)
            .unwrap_or_else(|| panic!("COUNT_KERNEL {which:?} is no table cell"));
        let n: usize = std::env::var("COUNT_ROUNDS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(4);
        let f = &mut kernels[k].1;
        for _ in 0..n {
            for s in &ss {
                fl_measure(f, black_box(s));
            }
        }
        println!("calls {}", n * ss.len());
        return;
    }
    let samples = time_round_robin(&mut kernels, &ss, rounds);
    let med: Vec<f64> = samples.iter().map(|s| quantile(s, 0.5)).collect();
    println!(
        "\n{rounds} rounds over {} states; ns/call: median (10 %-90 % of rounds)\n",
        ss.len()
    );
    let cell = |k: usize| {
        format!(
            "{:.1} ({:.1}-{:.1})",
            med[k],
            quantile(&samples[k], 0.1),
            quantile(&samples[k], 0.9)
        )
    };
    println!(
        "| quantity | {} ns | feedlin / CasADi | feedlin / best peer |",
        columns.join(" ns | ")
    );
    println!("|---|{}---|---|", "---|".repeat(columns.len()));
    let mut json = String::from("{");
    for (r, name) in rows.iter().enumerate() {
        let ks: Vec<Option<usize>> = (0..columns.len())
            .map(|col| (0..ncells).find(|&k| cell_at[k] == (r, col)))
            .collect();
        let text: Vec<String> = ks.iter().map(|k| k.map_or("".into(), cell)).collect();
        let f = med[ks[0].unwrap()];
        let best = ks[1..]
            .iter()
            .flatten()
            .map(|&k| med[k])
            .fold(f64::INFINITY, f64::min);
        println!(
            "| {name} | {} | {:.2} | {:.2} |",
            text.join(" | "),
            f / med[ks[1].unwrap()],
            f / best
        );
        for (col, k) in ks.iter().enumerate() {
            if let Some(k) = k {
                json += &format!(
                    "{}\"{}|{}\": [{:.2}, {:.2}, {:.2}]",
                    if json.len() > 1 { ", " } else { "" },
                    name,
                    columns[col],
                    med[*k],
                    quantile(&samples[*k], 0.1),
                    quantile(&samples[*k], 0.9)
                );
            }
        }
    }
    json += "}";
    if let Ok(out) = std::env::var("TIMES_JSON") {
        std::fs::write(out, json + "\n").expect("TIMES_JSON is writable");
    }
    println!(
        "\nsolve alone (6 x 6, the states' beta and v - b): generic solve {:.1} ns, unrolled lu_solve6 {:.1} ns",
        med[solve_at], med[solve_at + 1]
    );
    println!("\ntwo-stage pieces (feedlin) and the libm floor, ns/call:");
    for k in kernels.len() - npieces..kernels.len() {
        println!("  {:<30} {:.1}", kernels[k].0, med[k]);
    }
    println!(
        "\nfeedlin law / b_beta = {:.2}; two-stage step / law = {:.2}",
        med[4] / med[0],
        med[8] / med[4]
    );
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

/// The trigonometric floor of the kernels: one `sin_cos` (one libm sincos) per angle the tri-rotor's b, beta (3) and b_f, beta_f (6) need.
#[inline(never)]
fn trig_floor<const N: usize>(a: &[f64; N]) -> [(f64, f64); N] {
    a.map(f64::sin_cos)
}

/// Keeps a result alive for the optimiser without `drop` on `Copy` values.
fn consume<T>(t: T) {
    let _ = black_box(t);
}

#[inline(never)]
fn generic_solve(a: &M6, r: &V6) -> Result<V6, feedlin_generated::LawError> {
    feedlin_generated::solve(a, r)
}

#[inline(never)]
fn unrolled_solve(a: &M6, r: &V6) -> Result<V6, feedlin_generated::LawError> {
    tr::lu_solve6(a, r)
}
