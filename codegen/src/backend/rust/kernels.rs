//! Emission of the two-stage law's typed kernels (beside [`crate::backend::rust`]): a `pub struct Kernels` that binds the plant's and the controller's
//! parameters and implements `feedlin_model::TwoStageKernels` with the module's own typed functions, and the `Model` method that lends it out.
//!
//! Every model with an actuator subsystem, a reference map and an unrolled plant solve gets it, so a simulation of Case 1 or 3 on any such model
//! (a downstream crate's too) runs without the function table; before, the runtime held hand-written glue for four bundled models.
//!
//! [`lane_items`] adds `lanes::Kernels2`, the same kernels for two runs at once (`feedlin_model::TwoStageKernels2`), and
//! [`lane_model_method`] the `Model` method that lends it.

use proc_macro2::{Ident, TokenStream};
use quote::quote;

/// What the kernels call beyond the functions every two-stage model has.
pub struct KernelSpec {
    /// The plant law's singular-factor margin function, where its det beta has a vanishing state-dependent factor (the law checks it first).
    pub plant_guard: Option<Ident>,
    /// The actuator law's, likewise.
    pub act_guard: Option<Ident>,
    /// The actuator law's solve (pattern-specialised, dense unrolled or the interface's generic one), called as `solve(&beta, &rhs)`.
    pub act_solve: TokenStream,
    /// The module has the split beta = L K (`b_beta_left`, `INPUT_ROWS`, `left_factor_solve`, `input_factor_solve`): the kernels factor K once
    /// when built and solve with L per evaluation, instead of factoring the dense beta.
    pub split: bool,
}

/// `if margin < tolerance { refuse }` for a law with a singular-factor guard, nothing without one.
fn guard(f: &Option<Ident>, arg: TokenStream) -> TokenStream {
    match f {
        Some(f) => quote! {
            let fm = #f(&#arg, &self.pc);
            if fm < ::feedlin_model::SINGULARITY_TOLERANCE {
                return Err(::feedlin_model::LawError::Singular { margin: fm });
            }
        },
        None => quote!(),
    }
}

/// The helpers, `Kernels` and its trait impl (module items).
pub fn items(spec: &KernelSpec) -> TokenStream {
    let law_guard = guard(&spec.plant_guard, quote!(x));
    // The state enters the actuator solve only through its guard.
    let (xa_arg, act_guard) = match &spec.act_guard {
        Some(_) => {
            let g = guard(&spec.act_guard, quote!(xa));
            (quote!(xa), quote!(let xa = kernel_vector::<NA>(xa); #g))
        }
        None => (quote!(_xa), quote!()),
    };
    let act_solve = &spec.act_solve;
    let (core, law, u_dot) = if spec.split {
        split_core(&law_guard)
    } else {
        dense_core(&law_guard)
    };
    quote! {
        /// A fixed-size vector from the first N entries of a slice.
        #[inline(always)]
        fn kernel_vector<const N: usize>(s: &[f64]) -> nalgebra::SVector<f64, N> {
            nalgebra::SVector::<f64, N>::from_fn(|i, _| s[i])
        }
        /// Writes a fixed-size matrix into a row-major slice.
        #[inline(always)]
        fn kernel_put<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>, out: &mut [f64]) {
            for i in 0..R {
                for j in 0..C {
                    out[i * C + j] = m[(i, j)];
                }
            }
        }

        #core

        impl ::feedlin_model::TwoStageKernels for Kernels {
            fn h(&self, x: &[f64], y: &mut [f64]) {
                kernel_put(&h(&kernel_vector::<NX>(x), &self.p), y);
            }
            #law
            fn xdot(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
                kernel_put(&xdot(&kernel_vector::<NX>(x), &kernel_vector::<NU>(u), &self.p), out);
            }
            fn drive_xdot(&self, x: &[f64], xa: &[f64], u_out: &mut [f64], xdot_out: &mut [f64]) {
                let ud = drive(&kernel_vector::<NA>(xa), &self.p);
                kernel_put(&ud, u_out);
                kernel_put(&xdot(&kernel_vector::<NX>(x), &ud, &self.p), xdot_out);
            }
            #u_dot
            fn reference(&self, u: &[f64], u_dot: &[f64], yd: &mut [f64], yd_dot: &mut [f64]) {
                let (y, jac) = reference_with_jacobian(&kernel_vector::<NU>(u), &self.pc);
                kernel_put(&y, yd);
                let u_dot: &[f64; NU] = u_dot.try_into().expect("NU inputs");
                for (i, o) in yd_dot[..NUA].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..NU {
                        acc += jac[(i, j)] * u_dot[j];
                    }
                    *o = acc;
                }
            }
            fn act(&mut self, xa: &[f64], zeta: &mut [f64], b: &mut [f64]) {
                let xa = kernel_vector::<NA>(xa);
                kernel_put(&act_t(&xa, &self.pc), zeta);
                let (ab, abeta) = act_b_beta(&xa, &self.pc);
                kernel_put(&ab, b);
                self.act_beta = abeta;
            }
            fn act_solve(&self, #xa_arg: &[f64], rhs: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
                #act_guard
                let s = #act_solve(&self.act_beta, &kernel_vector::<NUA>(rhs))?;
                kernel_put(&s, rhs);
                Ok(())
            }
            fn act_beta(&self, beta: &mut [f64]) {
                kernel_put(&self.act_beta, beta);
            }
            fn fa_ga(&self, xa: &[f64], fa_out: &mut [f64], ga_out: &mut [f64]) {
                let xa = kernel_vector::<NA>(xa);
                kernel_put(&fa(&xa, &self.p), fa_out);
                kernel_put(&ga(&xa, &self.p), ga_out);
            }
            fn act_rate(&self, xa: &[f64], ua: &[f64], out: &mut [f64]) {
                let xa = kernel_vector::<NA>(xa);
                let (f, g) = (fa(&xa, &self.p), ga(&xa, &self.p));
                let ua: &[f64; NUA] = ua.try_into().expect("NUA actuator inputs");
                for (i, o) in out[..NA].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..NUA {
                        acc += g[(i, j)] * ua[j];
                    }
                    *o = f[i] + acc;
                }
            }
        }
    }
}

/// What depends on how beta is solved: the struct with `new`; the trait's `law` and `y_top`; its `u_dot`. Dense: beta factored per evaluation (the model's `law`, bit for bit).
fn dense_core(law_guard: &TokenStream) -> (TokenStream, TokenStream, TokenStream) {
    let head = quote! {
        /// The two-stage law's step as typed kernels (`feedlin_model::TwoStageKernels`), with the plant's parameters (the plant's and
        /// actuators' motion: h, drive, x', f_a, G_a) and the controller's (its model: b, beta, their rates, the reference map, the actuator law)
        /// bound, and beta's factorisation from the last `law` kept for `u_dot`. Its law is the model's `law` (guard, `b_beta`, the unrolled solve).
        pub struct Kernels {
            p: Params,
            pc: Params,
            lu: Option<BetaLu>,
            b: nalgebra::SVector<f64, NU>,
            beta: nalgebra::SMatrix<f64, NU, NU>,
            act_beta: nalgebra::SMatrix<f64, NUA, NUA>,
        }

        impl Kernels {
            /// The kernels for the plant's parameters `plant` and the controller's `ctrl`.
            pub fn new(plant: Params, ctrl: Params) -> Kernels {
                Kernels {
                    p: plant,
                    pc: ctrl,
                    lu: None,
                    b: nalgebra::SVector::<f64, NU>::zeros(),
                    beta: nalgebra::SMatrix::<f64, NU, NU>::zeros(),
                    act_beta: nalgebra::SMatrix::<f64, NUA, NUA>::zeros(),
                }
            }
        }

    };
    let law = quote! {
            fn law(&mut self, x: &[f64], v: &[f64], u: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
                let x = kernel_vector::<NX>(x);
                // The model's `law`: its guard, b_beta, then its unrolled solve, here the variant that keeps the factors (the same bits).
                #law_guard
                let (bb, be) = b_beta(&x, &self.pc);
                self.lu = None;
                let (sol, lu) = beta_factor_solve(&be, &(kernel_vector::<NU>(v) - bb))?;
                kernel_put(&sol, u);
                self.lu = Some(lu);
                self.b = bb;
                self.beta = be;
                Ok(())
            }
            fn y_top(&self, u: &[f64], out: &mut [f64]) {
                let u: &[f64; NU] = u.try_into().expect("NU inputs");
                for (i, o) in out[..NU].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..NU {
                        acc += self.beta[(i, j)] * u[j];
                    }
                    *o = self.b[i] + acc;
                }
            }
    };
    let u_dot = quote! {
        fn u_dot(&mut self, x: &[f64], x_rate: &[f64], u: &[f64], rhs: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
            let d = b_beta_u_dot(&kernel_vector::<NX>(x), &kernel_vector::<NX>(x_rate), &kernel_vector::<NU>(u), &self.pc);
            let r = kernel_vector::<NU>(rhs) - d;
            let sol = match &self.lu {
                Some(lu) => lu.solve(&r)?,
                None => {
                    let (sol, lu) = beta_factor_solve(&self.beta, &r)?;
                    self.lu = Some(lu);
                    sol
                }
            };
            kernel_put(&sol, rhs);
            Ok(())
        }
    };
    (head, law, u_dot)
}

/// [`dense_core`] for a split beta = L K: K = G[INPUT_ROWS, :] is inverted once in `new` (by its guarded solve), and each evaluation factors
/// only L (`b_beta_left`), so u = K^-1 L^-1 (v - b) and u' = K^-1 L^-1 (v' - b' - beta' u). The law then refuses where L's pivot ratio (or K's, for every state) is
/// below the tolerance, and agrees with the model's `law` to rounding, not bit for bit.
fn split_core(law_guard: &TokenStream) -> (TokenStream, TokenStream, TokenStream) {
    let head = quote! {
        /// The two-stage law's step as typed kernels (`feedlin_model::TwoStageKernels`), with the plant's parameters (the plant's and
        /// actuators' motion: h, drive, x', f_a, G_a) and the controller's (its model: b, beta, their rates, the reference map, the actuator law)
        /// bound. beta = L(x) K with K constant (`b_beta_left`): K is inverted here once (by its guarded solve), L factored per `law`, and L's factors are kept for `u_dot`.
        /// Its law agrees with the model's `law` to rounding (the same guard; the solves refuse where L or K is numerically singular).
        pub struct Kernels {
            p: Params,
            pc: Params,
            lu: Option<LeftLu>,
            k: nalgebra::SMatrix<f64, NU, NU>,
            k_inv: Result<nalgebra::SMatrix<f64, NU, NU>, ::feedlin_model::LawError>,
            b: nalgebra::SVector<f64, NU>,
            left: nalgebra::SMatrix<f64, NU, NU>,
            act_beta: nalgebra::SMatrix<f64, NUA, NUA>,
        }

        impl Kernels {
            /// The kernels for the plant's parameters `plant` and the controller's `ctrl` (K inverted here; a singular K makes every law refuse).
            pub fn new(plant: Params, ctrl: Params) -> Kernels {
                let g0 = g(&nalgebra::SVector::<f64, NX>::zeros(), &ctrl);
                let k = nalgebra::SMatrix::<f64, NU, NU>::from_fn(|i, j| g0[(INPUT_ROWS[i], j)]);
                // K^-1 column by column from K's guarded solve: a product per evaluation instead of replaying the factorisation's
                // row swaps (K is the same for the whole run).
                let k_inv = input_factor_solve(&k, &nalgebra::SVector::<f64, NU>::zeros()).and_then(|(_, f)| {
                    let mut inv = nalgebra::SMatrix::<f64, NU, NU>::zeros();
                    for j in 0..NU {
                        let mut e = nalgebra::SVector::<f64, NU>::zeros();
                        e[j] = 1.0;
                        inv.set_column(j, &f.solve(&e)?);
                    }
                    Ok(inv)
                });
                Kernels {
                    p: plant,
                    pc: ctrl,
                    lu: None,
                    k,
                    k_inv,
                    b: nalgebra::SVector::<f64, NU>::zeros(),
                    left: nalgebra::SMatrix::<f64, NU, NU>::zeros(),
                    act_beta: nalgebra::SMatrix::<f64, NUA, NUA>::zeros(),
                }
            }
        }

    };
    let law = quote! {
            fn law(&mut self, x: &[f64], v: &[f64], u: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
                let x = kernel_vector::<NX>(x);
                #law_guard
                let k_inv = match &self.k_inv {
                    Ok(m) => m,
                    Err(e) => return Err(e.clone()),
                };
                let (bb, left) = b_beta_left(&x, &self.pc);
                self.lu = None;
                let (w, lu) = left_factor_solve(&left, &(kernel_vector::<NU>(v) - bb))?;
                kernel_put(&(k_inv * w), u);
                self.lu = Some(lu);
                self.b = bb;
                self.left = left;
                Ok(())
            }
            fn y_top(&self, u: &[f64], out: &mut [f64]) {
                let u: &[f64; NU] = u.try_into().expect("NU inputs");
                // beta u = L (K u).
                let mut ku = [0.0; NU];
                for (i, o) in ku.iter_mut().enumerate() {
                    for j in 0..NU {
                        *o += self.k[(i, j)] * u[j];
                    }
                }
                for (i, o) in out[..NU].iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for j in 0..NU {
                        acc += self.left[(i, j)] * ku[j];
                    }
                    *o = self.b[i] + acc;
                }
            }
    };
    let u_dot = split_u_dot();
    (head, law, u_dot)
}

/// `u_dot` of the split kernels: u' = beta^-1 (v' - b' - beta' u) with L's kept factors and K^-1.
fn split_u_dot() -> TokenStream {
    quote! {
        fn u_dot(&mut self, x: &[f64], x_rate: &[f64], u: &[f64], rhs: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
            let k_inv = match &self.k_inv {
                Ok(m) => *m,
                Err(e) => return Err(e.clone()),
            };
            // b' + beta' u = (b + L w)' at w = K u, K being constant.
            let ku = self.k * kernel_vector::<NU>(u);
            let d = b_left_w_dot(&kernel_vector::<NX>(x), &kernel_vector::<NX>(x_rate), &ku, &self.pc);
            let r = kernel_vector::<NU>(rhs) - d;
            let w = match &self.lu {
                Some(lu) => lu.solve(&r)?,
                None => {
                    let (w, lu) = left_factor_solve(&self.left, &r)?;
                    self.lu = Some(lu);
                    w
                }
            };
            kernel_put(&(k_inv * w), rhs);
            Ok(())
        }
    }
}

/// `Model::with_two_stage_kernels` for a module with [`items`].
pub(crate) fn model_method() -> TokenStream {
    quote! {
        fn with_two_stage_kernels(&self, plant: &[f64], ctrl: &[f64], f: &mut dyn FnMut(&mut dyn ::feedlin_model::TwoStageKernels)) -> bool {
            // A wrong length is left to the function table, which reports it.
            if plant.len() != NP || ctrl.len() != NP {
                return false;
            }
            f(&mut Kernels::new(Params::from_slice(plant), Params::from_slice(ctrl)));
            true
        }
    }
}

/// `if margin < tolerance { refuse }` of [`guard`] for lane `k` of a lane vector `arg` (the f64 guard, on that lane's state and parameters).
fn lane_guard(f: &Option<Ident>, arg: TokenStream, n: TokenStream) -> TokenStream {
    match f {
        Some(f) => quote! {
            for k in 0..2 {
                let fm = super::#f(&lane_vector::<#n>(#arg, k), &self.pcs[k]);
                if fm < ::feedlin_model::SINGULARITY_TOLERANCE {
                    return Err(::feedlin_model::LawError::Singular { margin: fm });
                }
            }
        },
        None => quote!(),
    }
}

/// `Kernels2` and its `feedlin_model::TwoStageKernels2` impl, items of the lane module (codegen/src/backend/rust/mod.rs `lane_module`): the f64
/// kernels' steps on two lanes, with the module's lane solves (the same pivot decisions per lane, as selects) and lane by lane the f64
/// guards, so that lane k's results are the f64 kernels' for run k bit for bit. The lane module has the actuator law's solve on lanes
/// under the f64 one's name.
pub(crate) fn lane_items(spec: &KernelSpec) -> TokenStream {
    let law_guard = lane_guard(&spec.plant_guard, quote!(x), quote!(NX));
    let act_guard = lane_guard(&spec.act_guard, quote!(xa), quote!(NA));
    let xa_arg = if spec.act_guard.is_some() {
        quote!(xa)
    } else {
        quote!(_xa)
    };
    let act_solve = &spec.act_solve;
    let act_solve_body = quote! {
        let s = #act_solve(&self.act_beta, &lane_array::<NUA>(rhs))?;
        rhs[..NUA].copy_from_slice(&s);
    };
    let guards = spec.plant_guard.is_some() || spec.act_guard.is_some();
    let lane_vector = lane_vector_helper(guards);
    // Each run's f64 controller parameters, for the guards.
    let (pcs_field, pcs_init) = if guards {
        (quote!(pcs: [super::Params; 2],), quote!(pcs: ctrl,))
    } else {
        (quote!(), quote!())
    };
    let (head, law, u_dot) = if spec.split {
        lane_split_core(&law_guard, &pcs_field, &pcs_init)
    } else {
        lane_dense_core(&law_guard, &pcs_field, &pcs_init)
    };
    quote! {
        #lane_vector
        /// The first N entries of a lane slice.
        #[inline(always)]
        fn lane_array<const N: usize>(s: &[F2]) -> [F2; N] {
            core::array::from_fn(|i| s[i])
        }
        /// A lane column as a vector.
        #[inline(always)]
        fn column<const N: usize>(m: &[[F2; 1]; N]) -> [F2; N] {
            core::array::from_fn(|i| m[i][0])
        }
        /// Writes a lane column into a lane slice.
        #[inline(always)]
        fn put_column<const N: usize>(m: &[[F2; 1]; N], out: &mut [F2]) {
            for i in 0..N {
                out[i] = m[i][0];
            }
        }

        #head

        impl ::feedlin_model::TwoStageKernels2 for Kernels2 {
            fn h(&self, x: &[F2], y: &mut [F2]) {
                put_column(&h(&lane_array::<NX>(x), &self.p), y);
            }
            #law
            fn drive_xdot(&self, x: &[F2], xa: &[F2], u_out: &mut [F2], xdot_out: &mut [F2]) {
                let ud = column(&drive(&lane_array::<NA>(xa), &self.p));
                put_column(&xdot(&lane_array::<NX>(x), &ud, &self.p), xdot_out);
                u_out[..NU].copy_from_slice(&ud);
            }
            #u_dot
            fn reference(&self, u: &[F2], u_dot: &[F2], yd: &mut [F2], yd_dot: &mut [F2]) {
                let (y, jac) = reference_with_jacobian(&lane_array::<NU>(u), &self.pc);
                put_column(&y, yd);
                for (i, o) in yd_dot[..NUA].iter_mut().enumerate() {
                    let mut acc = F2::ZERO;
                    for j in 0..NU {
                        acc += jac[i][j] * u_dot[j];
                    }
                    *o = acc;
                }
            }
            fn act(&mut self, xa: &[F2], zeta: &mut [F2], b: &mut [F2]) {
                let xa = lane_array::<NA>(xa);
                put_column(&act_t(&xa, &self.pc), zeta);
                let (ab, abeta) = act_b_beta(&xa, &self.pc);
                put_column(&ab, b);
                self.act_beta = abeta;
            }
            fn act_solve(&self, #xa_arg: &[F2], rhs: &mut [F2]) -> Result<(), ::feedlin_model::LawError> {
                #act_guard
                #act_solve_body
                Ok(())
            }
            fn act_rate(&self, xa: &[F2], ua: &[F2], out: &mut [F2]) {
                let xa = lane_array::<NA>(xa);
                let (f, g) = (fa(&xa, &self.p), ga(&xa, &self.p));
                for (i, o) in out[..NA].iter_mut().enumerate() {
                    let mut acc = F2::ZERO;
                    for j in 0..NUA {
                        acc += g[i][j] * ua[j];
                    }
                    *o = f[i][0] + acc;
                }
            }
        }
    }
}

/// The struct and `new`, `law` with `y_top`, and `u_dot` of [`lane_items`] where beta is factored per evaluation ([`dense_core`] on lanes).
fn lane_dense_core(
    law_guard: &TokenStream,
    pcs_field: &TokenStream,
    pcs_init: &TokenStream,
) -> (TokenStream, TokenStream, TokenStream) {
    let head = quote! {
        /// The two-stage kernels of two runs at once (`feedlin_model::TwoStageKernels2`): lane k is run k, with run k's plant and
        /// controller parameters; each lane's results are that run's f64 `Kernels`' bits.
        pub struct Kernels2 {
            p: Params,
            pc: Params,
            #pcs_field
            lu: Option<BetaLu>,
            b: [F2; NU],
            beta: [[F2; NU]; NU],
            act_beta: [[F2; NUA]; NUA],
        }

        impl Kernels2 {
            /// The kernels of two runs: run k's plant parameters `plant[k]` and controller parameters `ctrl[k]`.
            pub fn new(plant: [super::Params; 2], ctrl: [super::Params; 2]) -> Kernels2 {
                Kernels2 {
                    p: Params::from_pair(&plant[0], &plant[1]),
                    pc: Params::from_pair(&ctrl[0], &ctrl[1]),
                    #pcs_init
                    lu: None,
                    b: [F2::ZERO; NU],
                    beta: [[F2::ZERO; NU]; NU],
                    act_beta: [[F2::ZERO; NUA]; NUA],
                }
            }
        }
    };
    let law = quote! {
        fn law(&mut self, x: &[F2], v: &[F2], u: &mut [F2]) -> Result<(), ::feedlin_model::LawError> {
            #law_guard
            let (bb, be) = b_beta(&lane_array::<NX>(x), &self.pc);
            let bb = column(&bb);
            self.lu = None;
            let r: [F2; NU] = core::array::from_fn(|i| v[i] - bb[i]);
            let (sol, lu) = beta_factor_solve(&be, &r)?;
            u[..NU].copy_from_slice(&sol);
            self.lu = Some(lu);
            self.b = bb;
            self.beta = be;
            Ok(())
        }
        fn y_top(&self, u: &[F2], out: &mut [F2]) {
            for (i, o) in out[..NU].iter_mut().enumerate() {
                let mut acc = F2::ZERO;
                for j in 0..NU {
                    acc += self.beta[i][j] * u[j];
                }
                *o = self.b[i] + acc;
            }
        }
    };
    let u_dot = quote! {
        fn u_dot(&mut self, x: &[F2], x_rate: &[F2], u: &[F2], rhs: &mut [F2]) -> Result<(), ::feedlin_model::LawError> {
            let d = column(&b_beta_u_dot(&lane_array::<NX>(x), &lane_array::<NX>(x_rate), &lane_array::<NU>(u), &self.pc));
            let r: [F2; NU] = core::array::from_fn(|i| rhs[i] - d[i]);
            let sol = match &self.lu {
                Some(lu) => lu.solve(&r)?,
                None => {
                    let (sol, lu) = beta_factor_solve(&self.beta, &r)?;
                    self.lu = Some(lu);
                    sol
                }
            };
            rhs[..NU].copy_from_slice(&sol);
            Ok(())
        }
    };
    (head, law, u_dot)
}

/// `lane_vector`, the guards' view of one lane as an f64 vector (only where the kernels have guards).
fn lane_vector_helper(guards: bool) -> TokenStream {
    if !guards {
        return quote!();
    }
    quote! {
        /// The entries of lane `k` of a lane slice as a fixed-size vector.
        #[inline(always)]
        fn lane_vector<const N: usize>(s: &[F2], k: usize) -> super::nalgebra::SVector<f64, N> {
            super::nalgebra::SVector::<f64, N>::from_fn(|i, _| s[i].lane(k))
        }
    }
}

/// [`lane_dense_core`] for a split beta = L K ([`split_core`] on lanes; K and K^-1 from each run's f64 `Kernels::new`).
fn lane_split_core(
    law_guard: &TokenStream,
    pcs_field: &TokenStream,
    pcs_init: &TokenStream,
) -> (TokenStream, TokenStream, TokenStream) {
    let head = quote! {
        /// m w with each row summed as nalgebra's product of the f64 kernels sums it (the first product, then the others in order).
        #[inline(always)]
        fn mat_vec<const N: usize>(m: &[[F2; N]; N], w: &[F2; N]) -> [F2; N] {
            // A loop rather than `array::from_fn`, whose closure was not inlined here.
            let mut out = [F2::ZERO; N];
            for (o, row) in out.iter_mut().zip(m) {
                let mut acc = row[0] * w[0];
                for j in 1..N {
                    acc = row[j] * w[j] + acc;
                }
                *o = acc;
            }
            out
        }
        /// Two f64 matrices as one lane matrix.
        #[inline(always)]
        fn lanes_of<const R: usize, const C: usize>(a: &super::nalgebra::SMatrix<f64, R, C>, b: &super::nalgebra::SMatrix<f64, R, C>) -> [[F2; C]; R] {
            core::array::from_fn(|i| core::array::from_fn(|j| F2::new(a[(i, j)], b[(i, j)])))
        }

        /// The two-stage kernels of two runs at once (`feedlin_model::TwoStageKernels2`): lane k is run k, with run k's plant and
        /// controller parameters; K and K^-1 are each run's f64 `Kernels`' (formed once), L is factored on both lanes per `law`, and
        /// each lane's results are that run's f64 `Kernels`' bits.
        pub struct Kernels2 {
            p: Params,
            pc: Params,
            #pcs_field
            lu: Option<LeftLu>,
            k: [[F2; NU]; NU],
            k_inv: Result<[[F2; NU]; NU], ::feedlin_model::LawError>,
            b: [F2; NU],
            left: [[F2; NU]; NU],
            act_beta: [[F2; NUA]; NUA],
        }

        impl Kernels2 {
            /// The kernels of two runs: run k's plant parameters `plant[k]` and controller parameters `ctrl[k]`.
            pub fn new(plant: [super::Params; 2], ctrl: [super::Params; 2]) -> Kernels2 {
                let s = [super::Kernels::new(plant[0], ctrl[0]), super::Kernels::new(plant[1], ctrl[1])];
                let k_inv = match (&s[0].k_inv, &s[1].k_inv) {
                    (Ok(a), Ok(b)) => Ok(lanes_of(a, b)),
                    (Err(e), _) | (_, Err(e)) => Err(e.clone()),
                };
                Kernels2 {
                    p: Params::from_pair(&plant[0], &plant[1]),
                    pc: Params::from_pair(&ctrl[0], &ctrl[1]),
                    #pcs_init
                    lu: None,
                    k: lanes_of(&s[0].k, &s[1].k),
                    k_inv,
                    b: [F2::ZERO; NU],
                    left: [[F2::ZERO; NU]; NU],
                    act_beta: [[F2::ZERO; NUA]; NUA],
                }
            }
        }
    };
    let law = lane_split_law(law_guard);
    let u_dot = lane_split_u_dot();
    (head, law, u_dot)
}

/// `law` of the split kernels on two lanes, behind the plant's guard `law_guard`.
fn lane_split_law(law_guard: &TokenStream) -> TokenStream {
    quote! {
        fn law(&mut self, x: &[F2], v: &[F2], u: &mut [F2]) -> Result<(), ::feedlin_model::LawError> {
            #law_guard
            let k_inv = match &self.k_inv {
                Ok(m) => m,
                Err(e) => return Err(e.clone()),
            };
            let (bb, left) = b_beta_left(&lane_array::<NX>(x), &self.pc);
            let bb = column(&bb);
            self.lu = None;
            let r: [F2; NU] = core::array::from_fn(|i| v[i] - bb[i]);
            let (w, lu) = left_factor_solve(&left, &r)?;
            u[..NU].copy_from_slice(&mat_vec(k_inv, &w));
            self.lu = Some(lu);
            self.b = bb;
            self.left = left;
            Ok(())
        }
        fn y_top(&self, u: &[F2], out: &mut [F2]) {
            // beta u = L (K u), the f64 kernels' order.
            let mut ku = [F2::ZERO; NU];
            for (i, o) in ku.iter_mut().enumerate() {
                for j in 0..NU {
                    *o += self.k[i][j] * u[j];
                }
            }
            for (i, o) in out[..NU].iter_mut().enumerate() {
                let mut acc = F2::ZERO;
                for j in 0..NU {
                    acc += self.left[i][j] * ku[j];
                }
                *o = self.b[i] + acc;
            }
        }
    }
}

/// [`split_u_dot`] on two lanes.
fn lane_split_u_dot() -> TokenStream {
    quote! {
        fn u_dot(&mut self, x: &[F2], x_rate: &[F2], u: &[F2], rhs: &mut [F2]) -> Result<(), ::feedlin_model::LawError> {
            let k_inv = match &self.k_inv {
                Ok(m) => *m,
                Err(e) => return Err(e.clone()),
            };
            let ku = mat_vec(&self.k, &lane_array::<NU>(u));
            let d = column(&b_left_w_dot(&lane_array::<NX>(x), &lane_array::<NX>(x_rate), &ku, &self.pc));
            let r: [F2; NU] = core::array::from_fn(|i| rhs[i] - d[i]);
            let w = match &self.lu {
                Some(lu) => lu.solve(&r)?,
                None => {
                    let (w, lu) = left_factor_solve(&self.left, &r)?;
                    self.lu = Some(lu);
                    w
                }
            };
            rhs[..NU].copy_from_slice(&mat_vec(&k_inv, &w));
            Ok(())
        }
    }
}

/// `Model::with_two_stage_kernels2` for a module with [`lane_items`].
pub(crate) fn lane_model_method() -> TokenStream {
    quote! {
        fn with_two_stage_kernels2(&self, plant: [&[f64]; 2], ctrl: [&[f64]; 2], f: &mut dyn FnMut(&mut dyn ::feedlin_model::TwoStageKernels2)) -> bool {
            if plant.iter().chain(&ctrl).any(|p| p.len() != NP) {
                return false;
            }
            let (p, c) = (plant.map(Params::from_slice), ctrl.map(Params::from_slice));
            f(&mut lanes::Kernels2::new(p, c));
            true
        }
    }
}
