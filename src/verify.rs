//! Verification level 1 of DESIGN.md section 6: every generated function of a model against central finite differences of the function it was derived from, at random states, plus the algebraic identities of the laws.

use crate::eval::call;
use feedlin_model::{Along, Args, Check, Function, Model, System, Wrt};

/// Relative error a check may reach and still pass.
pub const TOLERANCE: f64 = 1e-6;

/// Worst result of all checks of one generated function.
#[derive(Clone, Debug)]
pub struct Row {
    pub function: String,
    /// What it was compared against.
    pub against: String,
    pub checks: usize,
    pub worst: f64,
}

impl Row {
    /// True when the worst relative error is within tolerance.
    pub fn passed(&self) -> bool {
        self.worst <= TOLERANCE
    }
}

/// Deterministic pseudo-random numbers (SplitMix64), the same generator the code generator probes with.
pub use feedlin_model::Rng;

/// One random sample of every argument kind.
#[derive(Clone, Debug)]
pub struct Sample {
    pub x: Vec<f64>,
    pub xa: Vec<f64>,
    pub u: Vec<f64>,
    pub xdot: Vec<f64>,
    pub v: Vec<f64>,
    pub p: Vec<f64>,
}

impl Sample {
    /// Random states away from zero (angles below 1.2 rad), positive actuator states and inputs (the branch where a reference map such as atan(rho1/rho4) inverts the drive), parameters at their defaults.
    pub fn random(model: &dyn Model, rng: &mut Rng) -> Sample {
        let i = model.info();
        let nx = i.state_names.len();
        let nu = i.input_names.len();
        Sample {
            x: (0..nx).map(|_| rng.signed(0.1, 1.2)).collect(),
            xa: (0..i.actuator_state_names.len())
                .map(|_| rng.range(0.2, 1.5))
                .collect(),
            u: (0..nu).map(|_| rng.range(0.2, 1.5)).collect(),
            xdot: (0..nx).map(|_| rng.signed(0.1, 1.0)).collect(),
            v: (0..nu.max(i.actuator_input_names.len()))
                .map(|_| rng.signed(0.1, 1.0))
                .collect(),
            p: i.param_defaults.to_vec(),
        }
    }

    /// The arguments as slices.
    pub fn args(&self) -> Args<'_> {
        Args {
            x: &self.x,
            xa: &self.xa,
            u: &self.u,
            xdot: &self.xdot,
            v: &self.v,
            p: &self.p,
        }
    }

    fn wrt(&self, which: Wrt) -> Vec<f64> {
        match which {
            Wrt::X => self.x.clone(),
            Wrt::Xa => self.xa.clone(),
            Wrt::U => self.u.clone(),
            Wrt::XXa => self.x.iter().chain(&self.xa).copied().collect(),
        }
    }

    fn with_wrt(&self, which: Wrt, w: &[f64]) -> Sample {
        let mut s = self.clone();
        match which {
            Wrt::X => s.x = w.to_vec(),
            Wrt::Xa => s.xa = w.to_vec(),
            Wrt::U => s.u = w.to_vec(),
            Wrt::XXa => {
                s.x = w[..self.x.len()].to_vec();
                s.xa = w[self.x.len()..].to_vec();
            }
        }
        s
    }
}

fn rel(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(scale).max(1e-300)
}

/// The rows of a verification, one per target function, in the order first seen.
#[derive(Default)]
struct Rows(Vec<Row>);

impl Rows {
    /// Adds one check's relative error (NaN counts as infinite) to the row of `f`.
    fn record(&mut self, f: &str, against: &str, err: f64) {
        let err = if err.is_nan() { f64::INFINITY } else { err };
        match self.0.iter_mut().find(|r| r.function == f) {
            Some(r) => {
                r.checks += 1;
                r.worst = r.worst.max(err);
            }
            None => self.0.push(Row {
                function: f.into(),
                against: against.into(),
                checks: 1,
                worst: err,
            }),
        }
    }
}

/// Runs every check of a model at `samples` random points; one row per target function.
pub fn verify(model: &dyn Model, samples: usize, seed: u64) -> Result<Vec<Row>, String> {
    let info = model.info();
    let mut rng = Rng(seed);
    let mut rows = Rows::default();
    for _ in 0..samples {
        let s = Sample::random(model, &mut rng);
        check_relations(model, &s, &mut rows)?;
        for sys in [System::Plant, System::Full, System::Actuator] {
            if sys == System::Plant || info.has_actuators {
                check_law(model, sys, &s, &mut rows)?;
            }
        }
        if info.has_c1c2 {
            check_c1c2(model, &s, &mut rows)?;
        }
    }
    Ok(rows.0)
}

/// The model's finite-difference relations ([`feedlin_model::Check`]) at one sample.
fn check_relations(model: &dyn Model, s: &Sample, rows: &mut Rows) -> Result<(), String> {
    let a = s.args();
    let mut cache: std::collections::HashMap<Function, Vec<f64>> = Default::default();
    for c in model.info().checks {
        let target = match cache.get(&c.target) {
            Some(v) => v.clone(),
            None => {
                let v = call(model, c.target, &a)?;
                cache.insert(c.target, v.clone());
                v
            }
        };
        let scale = target.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let fd = central_difference(model, c, s)?;
        let along = match c.along {
            Along::Unit(_) => "unit".to_string(),
            Along::Xdot => "xdot".to_string(),
            Along::Column(f, _) => f.name().to_string(),
        };
        let against = format!("d {}/d {} along {along}", c.source.name(), c.wrt.name());
        rows.record(
            c.target.name(),
            &against,
            rel(target[c.target_idx], fd, scale),
        );
    }
    Ok(())
}

/// The directional derivative of `c.source[c.source_idx]` with respect to `c.wrt` along `c.along` at `s`, by a central difference.
fn central_difference(model: &dyn Model, c: &Check, s: &Sample) -> Result<f64, String> {
    let w = s.wrt(c.wrt);
    let along: Vec<f64> = match c.along {
        Along::Unit(k) => (0..w.len())
            .map(|l| if l == k { 1.0 } else { 0.0 })
            .collect(),
        Along::Xdot => s.xdot.clone(),
        Along::Column(f, k) => {
            let fi = model
                .info()
                .get(f)
                .ok_or_else(|| format!("check names missing function {}", f.name()))?;
            let v = call(model, f, &s.args())?;
            (0..fi.rows).map(|r| v[r * fi.cols + k]).collect()
        }
    };
    let amax = along.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if amax == 0.0 {
        return Ok(0.0);
    }
    let wmax = w.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    let eps = 1e-5 * wmax / amax;
    let plus: Vec<f64> = w.iter().zip(&along).map(|(x, d)| x + eps * d).collect();
    let minus: Vec<f64> = w.iter().zip(&along).map(|(x, d)| x - eps * d).collect();
    let sp = s.with_wrt(c.wrt, &plus);
    let sm = s.with_wrt(c.wrt, &minus);
    let fp = call(model, c.source, &sp.args())?[c.source_idx];
    let fm = call(model, c.source, &sm.args())?[c.source_idx];
    Ok((fp - fm) / (2.0 * eps))
}

/// The algebraic identities of one system's law at a sample: beta u + b = v at a random v, beta alpha + b = 0, and det beta against an LU determinant of beta.
fn check_law(model: &dyn Model, sys: System, s: &Sample, rows: &mut Rows) -> Result<(), String> {
    let info = model.info();
    let nin = if sys == System::Plant {
        info.input_names.len()
    } else {
        info.actuator_input_names.len()
    };
    let a = s.args();
    let prefix = sys.prefix();
    let b = call(model, Function::B(sys), &a)?;
    let m = b.len();
    let u = call(model, Function::Law(sys), &Args { v: &s.v[..m], ..a })?;
    let beta = call(model, Function::Beta(sys), &a)?;
    let scale = b
        .iter()
        .chain(&s.v[..m])
        .fold(0.0f64, |x, v| x.max(v.abs()));
    for i in 0..m {
        let lhs: f64 = (0..nin).map(|j| beta[i * nin + j] * u[j]).sum::<f64>() + b[i];
        rows.record(
            &format!("{prefix}law"),
            "beta u + b = v",
            rel(lhs, s.v[i], scale),
        );
    }
    // alpha = -beta^-1 b, the law at v = 0: beta alpha + b = 0.
    let alpha = call(model, Function::Alpha(sys), &a)?;
    let bscale = b.iter().fold(0.0f64, |x, v| x.max(v.abs()));
    for i in 0..m {
        let lhs: f64 = (0..nin).map(|j| beta[i * nin + j] * alpha[j]).sum::<f64>() + b[i];
        rows.record(
            &format!("{prefix}alpha"),
            "beta alpha + b = 0",
            rel(lhs, 0.0, bscale),
        );
    }
    let det = call(model, Function::DetBeta(sys), &a)?[0];
    rows.record(
        &format!("{prefix}det_beta"),
        "det of beta by elimination",
        rel(det, crate::solve::determinant(&beta, m), 0.0),
    );
    Ok(())
}

/// The paper's pieces of the full system at a sample: b_f = C1 d(x_a) + C2 and beta_f = beta N G_a.
fn check_c1c2(model: &dyn Model, s: &Sample, rows: &mut Rows) -> Result<(), String> {
    let info = model.info();
    let a = s.args();
    let (m, na, ma) = (
        info.input_names.len(),
        info.actuator_state_names.len(),
        info.actuator_input_names.len(),
    );
    let c1 = call(model, Function::C1, &a)?;
    let c2 = call(model, Function::C2, &a)?;
    let d = call(model, Function::Drive, &a)?;
    let bf = call(model, Function::B(System::Full), &a)?;
    let scale = bf.iter().fold(0.0f64, |x, v| x.max(v.abs()));
    for i in 0..m {
        let v: f64 = (0..m).map(|j| c1[i * m + j] * d[j]).sum::<f64>() + c2[i];
        rows.record("c1, c2", "full_b = c1 drive + c2", rel(bf[i], v, scale));
    }
    let beta = call(model, Function::Beta(System::Plant), &a)?;
    let n = call(model, Function::N, &a)?;
    let ga = call(model, Function::Ga, &a)?;
    let betaf = call(model, Function::Beta(System::Full), &a)?;
    let scale = betaf.iter().fold(0.0f64, |x, v| x.max(v.abs()));
    for i in 0..m {
        for j in 0..ma {
            let mut v = 0.0;
            for k in 0..m {
                for l in 0..na {
                    v += beta[i * m + k] * n[k * na + l] * ga[l * ma + j];
                }
            }
            rows.record(
                "full_beta = beta n ga",
                "product of generated beta, n, ga",
                rel(betaf[i * ma + j], v, scale),
            );
        }
    }
    Ok(())
}
