//! Output references of the simulations with their time derivatives: step (the paper's), smooth point-to-point, circle, figure-eight and sampled CSV trajectories; the outer loop uses them as v = y_d^(r) + feedback on the error and its derivatives.
//!
//! Every reference is evaluated as y_d^(k)(t) for k = 0..=order, where the order covers what the
//! controllers need: y_d^(r) in v, y_d^(r+1) in v' (Case 3's u'), and the full relative degree in
//! Case 4 ([`Trajectory::order_for`]).
//!
//! - `step`: y_d = the scenario's reference from t = 0, all derivatives zero (the paper's).
//! - `smooth`: rest-to-rest from the initial outputs y0 to the scenario's reference along the
//!   minimum-snap polynomial s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7, tau = t / T
//!   (velocity, acceleration and jerk vanish at both ends; it minimises the integral of the
//!   squared snap), T = [`Shape::duration`] (default 5 s).
//! - `circle` and `figure8`: in the first two position-like outputs (outputs named `x` and `y` or
//!   ending in `_x` and `_y`; otherwise the first two outputs; a single-output model uses the
//!   first coordinate only): a circle c + R (cos w t, sin w t), or the figure-eight (Gerono
//!   lemniscate) c + R (sin w t, sin(2 w t) / 2), centred at the scenario's reference c, with
//!   R = half the largest reference step (1 m for the tri-rotor) and period 2 pi / w = 10 s.
//!   The other outputs go to their reference as in `smooth`. To start without a jump, every
//!   output is blended from y0 into its trajectory g(t): y_d = y0 + s(t / T) (g(t) - y0), whose
//!   derivatives follow from Leibniz's rule, so the error is zero at t = 0 for a plant at rest.
//! - `FILE.csv`: a header `t,NAME,...` naming outputs (any subset, any order; an output not in
//!   the file keeps its step reference), then rows of samples at increasing times. Each column is
//!   fitted by a penalised quintic B-spline (P-spline, Eilers and Marx, Statistical Science 11(2),
//!   1996): uniform knots, one interval per sample up to 400, a third-difference penalty
//!   lambda = [`CSV_SMOOTHING`] on the coefficients; its derivatives are those of the spline
//!   (continuous up to the fourth). Before the first and after the last sample the reference
//!   holds the end value with zero derivatives.

use nalgebra::{DMatrix, DVector};
use std::path::{Path, PathBuf};

/// Third-difference penalty weight of the CSV smoothing spline, relative to the data term (per sample).
pub const CSV_SMOOTHING: f64 = 1e-3;

/// Degree of the CSV spline (quintic: continuous up to the fourth derivative).
const SPLINE_DEGREE: usize = 5;

/// Which reference `--reference` selects.
#[derive(Clone, Debug, PartialEq)]
pub enum ReferenceKind {
    Step,
    Smooth,
    Circle,
    Figure8,
    Csv(PathBuf),
}

impl std::str::FromStr for ReferenceKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "step" => Ok(ReferenceKind::Step),
            "smooth" => Ok(ReferenceKind::Smooth),
            "circle" => Ok(ReferenceKind::Circle),
            "figure8" => Ok(ReferenceKind::Figure8),
            f if f.to_ascii_lowercase().ends_with(".csv") => Ok(ReferenceKind::Csv(f.into())),
            other => Err(format!(
                "unknown reference `{other}` (expected step, smooth, circle, figure8 or FILE.csv)"
            )),
        }
    }
}

impl ReferenceKind {
    /// The name in summaries.
    pub fn name(&self) -> String {
        match self {
            ReferenceKind::Step => "step".into(),
            ReferenceKind::Smooth => "smooth".into(),
            ReferenceKind::Circle => "circle".into(),
            ReferenceKind::Figure8 => "figure8".into(),
            ReferenceKind::Csv(p) => p.display().to_string(),
        }
    }
}

/// Timing and size of the shaped references.
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    /// Duration T of the point-to-point move and of the blend into a circle or figure-eight \[s\].
    pub duration: f64,
    /// Period of the circle and figure-eight \[s\].
    pub period: f64,
    /// Radius; `None` is half the largest reference step.
    pub radius: Option<f64>,
}

impl Default for Shape {
    fn default() -> Self {
        Shape {
            duration: 5.0,
            period: 10.0,
            radius: None,
        }
    }
}

/// A reference built for one run: y_d and its derivatives at any time, without allocation.
#[derive(Clone, Debug)]
pub struct Trajectory {
    kind: Built,
    /// Highest derivative evaluated.
    pub order: usize,
    outputs: usize,
}

#[derive(Clone, Debug)]
enum Built {
    Step(Vec<f64>),
    /// y0 + s(t / T) (g(t) - y0); `planar` = (channel, amplitude, frequency multiple, sine?) per output, g = target plus those terms.
    Blend {
        y0: Vec<f64>,
        target: Vec<f64>,
        duration: f64,
        omega: f64,
        planar: Vec<Option<Wave>>,
    },
    /// Per output, a fitted spline (or the constant step reference).
    Samples(Vec<Result<Spline, f64>>),
}

/// One harmonic term a * cos(m w t) or a * sin(m w t).
#[derive(Clone, Copy, Debug)]
struct Wave {
    amp: f64,
    mult: f64,
    sine: bool,
}

impl Wave {
    /// k-th derivative at t.
    fn d(&self, omega: f64, t: f64, k: usize) -> f64 {
        let w = self.mult * omega;
        // d^k/dt^k of cos(w t) = w^k cos(w t + k pi/2); sin is cos shifted by -pi/2.
        let phase = w * t + k as f64 * std::f64::consts::FRAC_PI_2
            - if self.sine {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
        self.amp * w.powi(k as i32) * phase.cos()
    }
}

/// Coefficients (ascending in tau) of the minimum-snap rest-to-rest polynomial.
const MIN_SNAP: [f64; 8] = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];

/// k-th derivative in t of s(t / T), clamped to 0 before and 1 after the move.
fn blend(t: f64, duration: f64, k: usize) -> f64 {
    if t >= duration {
        return if k == 0 { 1.0 } else { 0.0 };
    }
    if t <= 0.0 {
        return 0.0;
    }
    let tau = t / duration;
    let mut acc = 0.0;
    for (p, &c) in MIN_SNAP.iter().enumerate().skip(k) {
        // d^k tau^p = p! / (p - k)! tau^(p - k).
        let falling: f64 = ((p - k + 1)..=p).map(|q| q as f64).product();
        acc += c * falling * tau.powi((p - k) as i32);
    }
    acc / duration.powi(k as i32)
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |b, i| b * (n - i) as f64 / (i + 1) as f64)
}

/// The two outputs a planar reference moves: position-like names first (see the module doc).
pub fn planar_channels(output_names: &[&str]) -> Vec<usize> {
    let find = |axis: &str| {
        output_names
            .iter()
            .position(|n| *n == axis || n.ends_with(&format!("_{axis}")))
    };
    match (find("x"), find("y")) {
        (Some(a), Some(b)) => vec![a, b],
        _ => (0..output_names.len().min(2)).collect(),
    }
}

impl Trajectory {
    /// Derivative order the controllers need: max over channels of the plant degree + 1 and the full degree.
    pub fn order_for(plant: &[usize], full: &[usize]) -> usize {
        plant
            .iter()
            .map(|r| r + 1)
            .chain(full.iter().copied())
            .max()
            .unwrap_or(1)
    }

    /// Builds `kind` for outputs starting at `y0` with the scenario reference `y_ref`.
    pub fn build(
        kind: &ReferenceKind,
        shape: &Shape,
        output_names: &[&str],
        y0: &[f64],
        y_ref: &[f64],
        order: usize,
    ) -> Result<Trajectory, String> {
        let outputs = y_ref.len();
        let built = match kind {
            ReferenceKind::Step => Built::Step(y_ref.to_vec()),
            ReferenceKind::Smooth | ReferenceKind::Circle | ReferenceKind::Figure8 => {
                if !(shape.duration > 0.0 && shape.duration.is_finite()) {
                    return Err(format!(
                        "reference duration {} must be positive",
                        shape.duration
                    ));
                }
                if !(shape.period > 0.0 && shape.period.is_finite()) {
                    return Err(format!(
                        "reference period {} must be positive",
                        shape.period
                    ));
                }
                let largest = y0
                    .iter()
                    .zip(y_ref)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let r = shape.radius.unwrap_or(largest / 2.0);
                let mut planar = vec![None; outputs];
                let ch = planar_channels(output_names);
                let waves = match kind {
                    ReferenceKind::Circle => [(1.0, false), (1.0, true)],
                    ReferenceKind::Figure8 => [(1.0, true), (2.0, true)],
                    _ => [(0.0, false); 2],
                };
                if *kind != ReferenceKind::Smooth {
                    for (k, &c) in ch.iter().enumerate() {
                        let amp = if waves[k].0 == 2.0 { r / 2.0 } else { r };
                        planar[c] = Some(Wave {
                            amp,
                            mult: waves[k].0,
                            sine: waves[k].1,
                        });
                    }
                }
                Built::Blend {
                    y0: y0.to_vec(),
                    target: y_ref.to_vec(),
                    duration: shape.duration,
                    omega: 2.0 * std::f64::consts::PI / shape.period,
                    planar,
                }
            }
            ReferenceKind::Csv(path) => Built::Samples(read_csv(path, output_names, y_ref)?),
        };
        Ok(Trajectory {
            kind: built,
            order,
            outputs,
        })
    }

    /// Whether [`Trajectory::eval`] gives the same values at every time (a step).
    pub fn is_constant(&self) -> bool {
        matches!(self.kind, Built::Step(_))
    }

    /// Values per output and derivative: `out[i * (order + 1) + k]` = y_d,i^(k)(t).
    pub fn eval(&self, t: f64, out: &mut [f64]) {
        let s = self.order + 1;
        debug_assert_eq!(out.len(), self.outputs * s);
        match &self.kind {
            Built::Step(r) => {
                // Element by element: `fill` on these few entries is a memset call per output, at every evaluation.
                for (row, r) in out.chunks_exact_mut(s).zip(r) {
                    row[0] = *r;
                    for d in &mut row[1..] {
                        *d = 0.0;
                    }
                }
            }
            Built::Blend {
                y0,
                target,
                duration,
                omega,
                planar,
            } => {
                for i in 0..self.outputs {
                    // g^(m): the target plus the harmonic term, g - y0 for m = 0.
                    let g = |m: usize| {
                        let w = planar[i].map_or(0.0, |w| w.d(*omega, t, m));
                        if m == 0 {
                            target[i] - y0[i] + w
                        } else {
                            w
                        }
                    };
                    for k in 0..s {
                        let leibniz: f64 = (0..=k)
                            .map(|j| binomial(k, j) * blend(t, *duration, j) * g(k - j))
                            .sum();
                        out[i * s + k] = if k == 0 { y0[i] + leibniz } else { leibniz };
                    }
                }
            }
            Built::Samples(cols) => {
                for (i, c) in cols.iter().enumerate() {
                    match c {
                        Ok(sp) => {
                            for k in 0..s {
                                out[i * s + k] = sp.eval(t, k);
                            }
                        }
                        Err(r) => {
                            out[i * s] = *r;
                            out[i * s + 1..(i + 1) * s].fill(0.0);
                        }
                    }
                }
            }
        }
    }

    /// y_d(t) only, allocated (for recording, not for the right-hand side).
    pub fn values(&self, t: f64) -> Vec<f64> {
        let s = self.order + 1;
        let mut all = vec![0.0; self.outputs * s];
        self.eval(t, &mut all);
        all.iter().step_by(s).copied().collect()
    }
}

/// Reads a reference CSV: header `t,NAME,...`, numeric rows, strictly increasing t.
fn read_csv(
    path: &Path,
    output_names: &[&str],
    y_ref: &[f64],
) -> Result<Vec<Result<Spline, f64>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let at = |line: usize| format!("{}:{}", path.display(), line + 1);
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (hl, header) = lines
        .next()
        .ok_or(format!("{}: empty file", path.display()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first() != Some(&"t") {
        return Err(format!("{}: the first column must be `t`", at(hl)));
    }
    let mut which = Vec::new();
    for c in &cols[1..] {
        let i = output_names.iter().position(|n| n == c).ok_or(format!(
            "{}: `{c}` is not an output (outputs: {})",
            at(hl),
            output_names.join(", ")
        ))?;
        which.push(i);
    }
    let mut t = Vec::new();
    let mut data = vec![Vec::new(); which.len()];
    for (ln, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != cols.len() {
            return Err(format!(
                "{}: {} cells, expected {}",
                at(ln),
                cells.len(),
                cols.len()
            ));
        }
        let nums: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        let nums = nums
            .ok()
            .filter(|v| v.iter().all(|x| x.is_finite()))
            .ok_or(format!("{}: not a row of finite numbers", at(ln)))?;
        if t.last().is_some_and(|&last| nums[0] <= last) {
            return Err(format!("{}: times must increase", at(ln)));
        }
        t.push(nums[0]);
        for (k, d) in data.iter_mut().enumerate() {
            d.push(nums[k + 1]);
        }
    }
    if t.len() < SPLINE_DEGREE + 2 {
        return Err(format!(
            "{}: {} samples; the smoothing spline needs at least {}",
            path.display(),
            t.len(),
            SPLINE_DEGREE + 2
        ));
    }
    let mut out: Vec<Result<Spline, f64>> = y_ref.iter().map(|&r| Err(r)).collect();
    for (k, &i) in which.iter().enumerate() {
        out[i] = Ok(Spline::fit(&t, &data[k], CSV_SMOOTHING)?);
    }
    Ok(out)
}

/// A quintic B-spline on uniform knots, with the coefficients of each derivative precomputed.
#[derive(Clone, Debug)]
pub struct Spline {
    t0: f64,
    h: f64,
    segments: usize,
    /// `deriv[k]` = coefficients of the k-th derivative (the k-th differences divided by h^k), same indexing as the spline's.
    deriv: Vec<Vec<f64>>,
}

/// Values of the uniform cardinal B-spline M_q at u + m, m = 0..=q, for u in [0, 1).
fn cardinal(q: usize, u: f64) -> [f64; SPLINE_DEGREE + 1] {
    let mut n = [0.0; SPLINE_DEGREE + 1];
    n[0] = 1.0;
    for d in 1..=q {
        let prev = n;
        for m in 0..=d {
            let x = u + m as f64;
            let a = if m < d { x * prev[m] } else { 0.0 };
            let b = if m >= 1 {
                (d as f64 + 1.0 - x) * prev[m - 1]
            } else {
                0.0
            };
            n[m] = (a + b) / d as f64;
        }
    }
    n
}

impl Spline {
    /// Penalised least squares: min |y - B a|^2 + lambda n |D3 a|^2 with B the degree-5 basis at the samples.
    pub fn fit(t: &[f64], y: &[f64], lambda: f64) -> Result<Spline, String> {
        let p = SPLINE_DEGREE;
        let (t0, t1) = (t[0], t[t.len() - 1]);
        let segments = (t.len() - 1).clamp(1, 400);
        let h = (t1 - t0) / segments as f64;
        let nb = segments + p;
        let mut normal = DMatrix::<f64>::zeros(nb, nb);
        let mut rhs = DVector::<f64>::zeros(nb);
        for (&ti, &yi) in t.iter().zip(y) {
            let (i, u) = locate(t0, h, segments, ti);
            let basis = cardinal(p, u);
            for a in 0..=p {
                rhs[i + p - a] += basis[a] * yi;
                for b in 0..=p {
                    normal[(i + p - a, i + p - b)] += basis[a] * basis[b];
                }
            }
        }
        // Third differences: rows (-1, 3, -3, 1).
        let w = lambda * t.len() as f64;
        let d3 = [-1.0, 3.0, -3.0, 1.0];
        for r in 0..nb.saturating_sub(3) {
            for a in 0..4 {
                for b in 0..4 {
                    normal[(r + a, r + b)] += w * d3[a] * d3[b];
                }
            }
        }
        let coef = normal
            .cholesky()
            .ok_or("smoothing spline: normal equations are not positive definite")?
            .solve(&rhs);
        let mut deriv = vec![coef.as_slice().to_vec()];
        for k in 1..=p {
            let prev = &deriv[k - 1];
            let mut next = vec![0.0; nb];
            for j in k..nb {
                next[j] = (prev[j] - prev[j - 1]) / h;
            }
            deriv.push(next);
        }
        Ok(Spline {
            t0,
            h,
            segments,
            deriv,
        })
    }

    /// k-th derivative at t (zero beyond the fifth; the end values held outside the samples).
    pub fn eval(&self, t: f64, k: usize) -> f64 {
        let t1 = self.t0 + self.h * self.segments as f64;
        if k > SPLINE_DEGREE || (k > 0 && (t < self.t0 || t > t1)) {
            return 0.0;
        }
        let (i, u) = locate(self.t0, self.h, self.segments, t.clamp(self.t0, t1));
        let q = SPLINE_DEGREE - k;
        let basis = cardinal(q, u);
        let c = &self.deriv[k];
        (0..=q).map(|m| c[i + SPLINE_DEGREE - m] * basis[m]).sum()
    }
}

/// Interval index and local coordinate of t on the uniform grid.
fn locate(t0: f64, h: f64, segments: usize, t: f64) -> (usize, f64) {
    let x = (t - t0) / h;
    let i = (x.floor().max(0.0) as usize).min(segments - 1);
    (i, x - i as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blend_derivatives_match_finite_differences_and_rest_at_both_ends() {
        for k in 0..4 {
            let h = 1e-5;
            for t in [0.7, 2.5, 4.1] {
                let fd = (blend(t + h, 5.0, k) - blend(t - h, 5.0, k)) / (2.0 * h);
                assert!((fd - blend(t, 5.0, k + 1)).abs() < 1e-6, "k={k} t={t}");
            }
        }
        for k in 1..4 {
            assert!(blend(1e-9, 5.0, k).abs() < 1e-6 && blend(5.0 - 1e-9, 5.0, k).abs() < 1e-6);
        }
        assert!((blend(5.0 - 1e-12, 5.0, 0) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn circle_derivatives_are_consistent_and_reach_the_circle_after_the_blend() {
        let names = ["a", "out_x", "out_y"];
        let tr = Trajectory::build(
            &ReferenceKind::Circle,
            &Shape::default(),
            &names,
            &[0.0, 1.0, -1.0],
            &[0.0, 0.0, 0.0],
            4,
        )
        .unwrap();
        let mut a = vec![0.0; 15];
        let mut b = vec![0.0; 15];
        let mut c = vec![0.0; 15];
        let h = 1e-5;
        for t in [1.0, 3.0, 7.0] {
            tr.eval(t - h, &mut a);
            tr.eval(t + h, &mut b);
            tr.eval(t, &mut c);
            for i in 0..15 {
                if i % 5 < 4 {
                    let fd = (b[i] - a[i]) / (2.0 * h);
                    assert!((fd - c[i + 1]).abs() < 1e-5 * (1.0 + fd.abs()), "{t} {i}");
                }
            }
        }
        tr.eval(7.0, &mut c);
        // Radius: half the largest step (1), period 10 s.
        let r = (c[5].powi(2) + c[10].powi(2)).sqrt();
        assert!((r - 0.5).abs() < 1e-12, "radius {r}");
        assert_eq!(&c[..5], &[0.0; 5]);
        tr.eval(0.0, &mut c);
        assert_eq!((c[5], c[10]), (1.0, -1.0));
    }

    #[test]
    fn csv_spline_recovers_a_sampled_circle_and_its_derivatives() {
        let dir = std::env::temp_dir().join(format!("feedlin-ref-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("circle.csv");
        let mut s = String::from("t,out_y\n");
        for k in 0..=2000 {
            let t = k as f64 * 0.01;
            s.push_str(&format!("{t},{}\n", (0.5 * t).sin()));
        }
        std::fs::write(&path, s).unwrap();
        let tr = Trajectory::build(
            &ReferenceKind::Csv(path),
            &Shape::default(),
            &["out_x", "out_y"],
            &[0.0, 0.0],
            &[3.0, 0.0],
            3,
        )
        .unwrap();
        let mut o = vec![0.0; 8];
        for t in [2.0, 9.3, 15.0] {
            tr.eval(t, &mut o);
            assert_eq!(&o[..4], &[3.0, 0.0, 0.0, 0.0], "out_x keeps its step");
            let exact = [
                (0.5 * t).sin(),
                0.5 * (0.5 * t).cos(),
                -0.25 * (0.5 * t).sin(),
                -0.125 * (0.5 * t).cos(),
            ];
            for k in 0..4 {
                assert!(
                    (o[4 + k] - exact[k]).abs() < 2e-3,
                    "t={t} k={k}: {} vs {}",
                    o[4 + k],
                    exact[k]
                );
            }
        }
    }

    #[test]
    fn csv_errors_name_the_line() {
        let dir = std::env::temp_dir().join(format!("feedlin-ref-err-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.csv");
        std::fs::write(&path, "t,out_q\n0,1\n").unwrap();
        let e = Trajectory::build(
            &ReferenceKind::Csv(path.clone()),
            &Shape::default(),
            &["out_x"],
            &[0.0],
            &[0.0],
            3,
        )
        .unwrap_err();
        assert!(e.contains("bad.csv:1") && e.contains("out_q"), "{e}");
        std::fs::write(&path, "t,out_x\n0,1\n0,2\n").unwrap();
        let e = Trajectory::build(
            &ReferenceKind::Csv(path),
            &Shape::default(),
            &["out_x"],
            &[0.0],
            &[0.0],
            3,
        )
        .unwrap_err();
        assert!(e.contains("bad.csv:3") && e.contains("increase"), "{e}");
    }
}
