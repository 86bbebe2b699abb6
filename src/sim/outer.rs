//! Outer-loop linear controllers of the simulations: one per output channel of a feedback-linearised chain y^(r) = v, giving v and its exact time derivative v'.
//!
//! Two kinds:
//! - [`ControllerKind::Lsdp`]: the Glover-McFarlane loop-shaping controller of
//!   trirotor-reference.md section 5 ([`crate::lsdp::integrator_chain_design`]), a dynamic
//!   controller in positive feedback v = K (y - r). Its feedthrough is zero (W1 K_inf with K_inf
//!   strictly proper), so v' = C (A x_k + B e) needs only the controller state and the error.
//! - [`ControllerKind::Place`]: static pole placement on the normal-form coordinates
//!   zeta = T(x), v_i = -sum_j k_j (zeta_ij - zeta_ref_ij), all r poles at -wc
//!   ([`crate::lqr::chain_gains_repeated`]); v' follows from zeta' = (zeta_2, ..., y^(r)).
//! - [`ControllerKind::Lqr`]: the same static structure with the LQR gain of the chain for
//!   J = integral of y^2 + wc^(-2r) v^2, from the Riccati equation ([`crate::lqr::lqr`]); by the
//!   symmetric root locus its closed-loop poles lie on a Butterworth pattern of radius wc.

use crate::lqr::chain_gains_repeated;
use crate::lsdp::integrator_chain_design;
use crate::statespace::StateSpace;
use nalgebra::DVector;

/// Which outer-loop design to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    /// Loop-shaping design per channel (the paper's choice).
    Lsdp,
    /// Pole placement on the normal-form coordinates.
    Place,
    /// LQR state feedback on the normal-form coordinates.
    Lqr,
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lsdp" => Ok(ControllerKind::Lsdp),
            "place" => Ok(ControllerKind::Place),
            "lqr" => Ok(ControllerKind::Lqr),
            other => Err(format!(
                "unknown controller `{other}` (expected lsdp, lqr or place)"
            )),
        }
    }
}

#[derive(Clone, Debug)]
enum Channel {
    Dynamic { ss: StateSpace, off: usize },
    Static { gains: Vec<f64> },
}

/// Robustness figures of one loop-shaping channel design.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LsdpMargins {
    /// Smallest achievable gamma for the shaped plant, sqrt(1 + lambda_max(XZ)).
    pub gamma_min: f64,
    /// Largest normalised-coprime-factor stability margin, 1 / gamma_min.
    pub epsilon_max: f64,
    /// The gamma the central controller was built for (1.1 gamma_min).
    pub gamma: f64,
}

/// The outer controller of all channels.
#[derive(Clone, Debug)]
pub struct Outer {
    channels: Vec<Channel>,
    /// Per channel, the loop-shaping margins (LSDP designs only).
    pub margins: Vec<Option<LsdpMargins>>,
    /// Relative degree of each channel (the chain length the controller was designed for).
    pub degrees: Vec<usize>,
    nk: usize,
}

impl Outer {
    /// Designs one controller per channel of relative degree `degrees[i]` at crossover (or pole magnitude) `wc[i]`.
    pub fn design(kind: ControllerKind, degrees: &[usize], wc: &[f64]) -> Result<Outer, String> {
        if degrees.len() != wc.len() {
            return Err(format!(
                "{} crossover frequencies given for {} channels",
                wc.len(),
                degrees.len()
            ));
        }
        let mut channels = Vec::new();
        let mut margins = Vec::new();
        let mut nk = 0;
        for (&r, &w) in degrees.iter().zip(wc) {
            match kind {
                ControllerKind::Lsdp => {
                    let design = integrator_chain_design(r, w)
                        .map_err(|e| format!("LSDP design for 1/s^{r} at wc {w}: {e}"))?;
                    margins.push(Some(LsdpMargins {
                        gamma_min: design.gamma_min,
                        epsilon_max: design.epsilon_max,
                        gamma: design.gamma,
                    }));
                    let ss = design.controller;
                    if ss.d.iter().any(|&d| d != 0.0) {
                        // v' below relies on a strictly proper controller.
                        return Err("LSDP controller has feedthrough".into());
                    }
                    let n = ss.nx();
                    channels.push(Channel::Dynamic { ss, off: nk });
                    nk += n;
                }
                ControllerKind::Place => {
                    margins.push(None);
                    channels.push(Channel::Static {
                        gains: chain_gains_repeated(r, w),
                    })
                }
                ControllerKind::Lqr => {
                    margins.push(None);
                    let chain = StateSpace::integrator_chain(r);
                    let q = chain.c.transpose() * &chain.c;
                    let rho = nalgebra::DMatrix::from_element(1, 1, w.powi(-2 * r as i32));
                    let k = crate::lqr::lqr(&chain.a, &chain.b, &q, &rho)
                        .map_err(|e| format!("LQR design for 1/s^{r} at wc {w}: {e}"))?
                        .k;
                    channels.push(Channel::Static {
                        gains: k.iter().copied().collect(),
                    })
                }
            }
        }
        Ok(Outer {
            channels,
            margins,
            degrees: degrees.to_vec(),
            nk,
        })
    }

    /// Number of controller states.
    pub fn nk(&self) -> usize {
        self.nk
    }

    /// v from the controller state `xk`, the output errors `e = y - r` and the normal-form coordinates less their references `dz` (rows channel by channel).
    pub fn v(&self, xk: &[f64], e: &[f64], dz: &[f64]) -> Vec<f64> {
        let mut row = 0;
        let mut v = Vec::with_capacity(self.channels.len());
        for (i, (ch, &r)) in self.channels.iter().zip(&self.degrees).enumerate() {
            v.push(match ch {
                Channel::Dynamic { ss, off } => {
                    let x = DVector::from_column_slice(&xk[*off..*off + ss.nx()]);
                    (&ss.c * x)[0] + ss.d[(0, 0)] * e[i]
                }
                Channel::Static { gains } => -(0..r).map(|j| gains[j] * dz[row + j]).sum::<f64>(),
            });
            row += r;
        }
        v
    }

    /// v', given additionally the normal-form coordinates `z` (rows channel by channel) and the channels' top derivatives `y_top[i] = y_i^(r_i)`.
    pub fn v_dot(&self, xk: &[f64], e: &[f64], z: &[f64], y_top: &[f64]) -> Vec<f64> {
        let mut row = 0;
        let mut out = Vec::with_capacity(self.channels.len());
        for (i, (ch, &r)) in self.channels.iter().zip(&self.degrees).enumerate() {
            out.push(match ch {
                Channel::Dynamic { ss, off } => {
                    let x = DVector::from_column_slice(&xk[*off..*off + ss.nx()]);
                    (&ss.c * (&ss.a * x + &ss.b * e[i]))[0]
                }
                Channel::Static { gains } => -(0..r)
                    .map(|j| {
                        let d = if j + 1 < r { z[row + j + 1] } else { y_top[i] };
                        gains[j] * d
                    })
                    .sum::<f64>(),
            });
            row += r;
        }
        out
    }

    /// Controller state derivative for the output errors `e`, written into `dxk`.
    pub fn deriv(&self, xk: &[f64], e: &[f64], dxk: &mut [f64]) {
        for (i, ch) in self.channels.iter().enumerate() {
            if let Channel::Dynamic { ss, off } = ch {
                let n = ss.nx();
                let x = DVector::from_column_slice(&xk[*off..*off + n]);
                let d = &ss.a * x + &ss.b * e[i];
                dxk[*off..*off + n].copy_from_slice(d.as_slice());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lsdp_rate_matches_finite_difference_of_output() {
        let o = Outer::design(ControllerKind::Lsdp, &[2, 3], &[2.0, 1.0]).unwrap();
        let xk: Vec<f64> = (0..o.nk()).map(|i| 0.1 * i as f64 - 0.3).collect();
        let e = [0.4, -0.7];
        let mut d = vec![0.0; o.nk()];
        o.deriv(&xk, &e, &mut d);
        let h = 1e-6;
        let xp: Vec<f64> = xk.iter().zip(&d).map(|(x, d)| x + h * d).collect();
        let xm: Vec<f64> = xk.iter().zip(&d).map(|(x, d)| x - h * d).collect();
        let (vp, vm) = (o.v(&xp, &e, &[]), o.v(&xm, &e, &[]));
        let vd = o.v_dot(&xk, &e, &[], &[0.0, 0.0]);
        for i in 0..2 {
            let fd = (vp[i] - vm[i]) / (2.0 * h);
            assert!(
                (fd - vd[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                "{fd} vs {}",
                vd[i]
            );
        }
    }

    #[test]
    fn lqr_gains_put_the_chain_poles_on_a_butterworth_circle_of_radius_wc() {
        for r in [2usize, 3] {
            let w = 1.7;
            let o = Outer::design(ControllerKind::Lqr, &[r], &[w]).unwrap();
            let Channel::Static { gains } = &o.channels[0] else {
                panic!("static")
            };
            let chain = StateSpace::integrator_chain(r);
            let k = nalgebra::DMatrix::from_row_slice(1, r, gains);
            let acl = &chain.a - &chain.b * k;
            for ev in crate::statespace::eigenvalues(&acl).unwrap() {
                assert!(ev.re < 0.0, "unstable pole {ev}");
                assert!(
                    (ev.norm() - w).abs() < 1e-6 * w,
                    "pole {ev} not on radius {w}"
                );
            }
        }
    }

    #[test]
    fn placement_closes_chain_with_poles_at_minus_w() {
        // y'' = v with v = -(k0 y + k1 y'): (s + w)^2 gives k0 = w^2, k1 = 2 w.
        let o = Outer::design(ControllerKind::Place, &[2], &[3.0]).unwrap();
        assert_eq!(o.v(&[], &[0.0], &[1.0, 0.0]), vec![-9.0]);
        assert_eq!(o.v(&[], &[0.0], &[0.0, 1.0]), vec![-6.0]);
        // v' = -(k0 y' + k1 y'').
        assert_eq!(o.v_dot(&[], &[0.0], &[0.0, 1.0], &[2.0]), vec![-9.0 - 12.0]);
    }
}
