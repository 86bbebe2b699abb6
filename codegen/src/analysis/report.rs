//! Human- and machine-readable summary of a derivation: relative degrees, zero dynamics, factored determinants, singular sets and operation counts.

use crate::analysis::determinant::{
    det_text, det_text_full, singular_set, singular_set_full, undefined_where, undefined_where_full,
};
use crate::analysis::zero_dynamics::{Analysis, ZeroDynamics};
use crate::front::model::Model;
use crate::symbolic::derive::{Derivation, Fl};
use crate::symbolic::extend::Extension;
use crate::symbolic::mechanics::Plant;
use serde_json::{json, Value};

/// The facts of one linearisation.
pub struct SystemReport {
    pub relative_degrees: Vec<usize>,
    pub zero_dynamics_dim: usize,
    pub det_factored: String,
    pub singular_set: String,
    /// Where det beta is undefined (a denominator factor vanishes); empty when nowhere.
    pub undefined_where: String,
    pub factors: Vec<(String, i64, bool)>,
    /// The three texts above with every factor whole: JSON is never shortened (the text report may be).
    pub det_factored_full: String,
    pub singular_set_full: String,
    pub undefined_where_full: String,
    /// The zero dynamics at the reference (plant and full system; the actuator subsystem has none analysed).
    pub zero_dynamics: Option<ZeroDynamics>,
}

/// The report of one model.
pub struct Report {
    pub name: String,
    pub plant: SystemReport,
    pub actuators: Option<SystemReport>,
    pub full: Option<SystemReport>,
    pub c1c2: bool,
    pub ops: Vec<(String, usize, usize)>,
    /// The dynamic extension, when the model was extended (the systems above are then the extended system's).
    pub extension: Option<crate::symbolic::extend::Extension>,
    /// The equations of motion of a mechanics spec.
    pub mechanics: Option<MechanicsReport>,
    /// Sensors, process noise and local observability, for models with `[measurements]`.
    pub estimation: Option<crate::analysis::observability::Observability>,
}

/// M(q) q'' + h(q, q') = Q(q, q', u) as derived from a `[lagrangian]` spec, printed.
pub struct MechanicsReport {
    pub coordinates: Vec<String>,
    pub velocities: Vec<String>,
    pub mass_matrix: Vec<Vec<String>>,
    pub h: Vec<String>,
    pub forces: Vec<String>,
    pub det: String,
    /// Rank of dQ/du and the number of coordinates: fully actuated when equal.
    pub actuated: usize,
    pub inverse: String,
}

/// Largest estimated expansion (terms) of an M entry or det M that the report prints in the trigonometric normal form.
const NORMAL_FORM_MAX_TERMS: f64 = 20_000.0;

impl MechanicsReport {
    fn new(plant: &Plant) -> Option<MechanicsReport> {
        let m = &plant.model;
        let mech = m.mechanics.as_ref()?;
        let eq = plant.equations.as_ref()?;
        // Canonical order first: symbolica prints terms in symbol-creation order, which differs between one spec alone and a build of many.
        let p = |e: &crate::expr::Expr| {
            crate::expr::pretty::pretty(&crate::expr::pretty::canonical(e, &m.syms), &m.syms, 400)
        };
        // M and det M as sums of sines and cosines of angle combinations (the trigonometric normal form), as a textbook prints them:
        // det M's cofactor products otherwise show cos(q2)^2 where the form has cos(2 q2). Only where the expansion stays small enough to read.
        let normal = |e: &crate::expr::Expr| {
            let e = (e.expanded_terms() <= NORMAL_FORM_MAX_TERMS)
                .then(|| crate::expr::trig::rewrite(e))
                .flatten()
                .unwrap_or_else(|| e.clone());
            p(&e)
        };
        let names =
            |v: &[crate::expr::SymId]| v.iter().map(|&k| m.sym_name(k).to_string()).collect();
        Some(MechanicsReport {
            coordinates: names(&mech.coordinates),
            velocities: names(&mech.velocities),
            mass_matrix: eq
                .mass
                .iter()
                .map(|r| r.iter().map(normal).collect())
                .collect(),
            h: eq.h.iter().map(p).collect(),
            forces: eq.forces.iter().map(p).collect(),
            det: if plant.inverse_mass.is_some() {
                "product of the L D L^T pivots, evaluated (positive: M is positive definite)"
                    .to_string()
            } else {
                normal(&eq.det)
            },
            actuated: eq.actuated,
            inverse: eq.inverse.to_string(),
        })
    }

    fn structure(&self) -> String {
        let n = self.coordinates.len();
        if self.actuated == n {
            format!("{n} coordinates, fully actuated (dQ/du has rank {n})")
        } else {
            format!(
                "{n} coordinates, underactuated (dQ/du has rank {} < {n})",
                self.actuated
            )
        }
    }

    fn text(&self) -> String {
        let mut s = format!(
            "
equations of motion (Euler-Lagrange): M(q) q'' + h(q, q') = Q(q, q', u)
  q = ({}), q' = ({})
  structure: {}
",
            self.coordinates.join(", "),
            self.velocities.join(", "),
            self.structure()
        );
        for (i, row) in self.mass_matrix.iter().enumerate() {
            for (j, e) in row.iter().enumerate().skip(i) {
                s.push_str(&format!(
                    "  M[{}][{}] = {e}
",
                    i + 1,
                    j + 1
                ));
            }
        }
        for (i, e) in self.h.iter().enumerate() {
            s.push_str(&format!(
                "  h[{}] = {e}
",
                i + 1
            ));
        }
        for (i, e) in self.forces.iter().enumerate() {
            s.push_str(&format!(
                "  Q[{}] = {e}
",
                i + 1
            ));
        }
        s.push_str(&format!(
            "  det M = {}
  q'' = M^-1 (Q - h): {}
",
            self.det, self.inverse
        ));
        s
    }

    fn json(&self) -> Value {
        json!({
            "coordinates": self.coordinates,
            "velocities": self.velocities,
            "mass_matrix": self.mass_matrix,
            "h": self.h,
            "forces": self.forces,
            "det_mass_matrix": self.det,
            "actuated_rank": self.actuated,
            "structure": self.structure(),
            "inverse": self.inverse,
        })
    }
}

fn system(fl: &Fl, m: &Model, zd: Option<&ZeroDynamics>) -> SystemReport {
    SystemReport {
        zero_dynamics: zd.cloned(),
        undefined_where: undefined_where(&fl.det, &m.syms),
        relative_degrees: fl.r.clone(),
        zero_dynamics_dim: fl.zero_dynamics_dim(),
        det_factored: det_text(&fl.det, &m.syms),
        singular_set: singular_set(&fl.det, &m.syms),
        det_factored_full: det_text_full(&fl.det, &m.syms),
        singular_set_full: singular_set_full(&fl.det, &m.syms),
        undefined_where_full: undefined_where_full(&fl.det, &m.syms),
        factors: fl
            .det
            .factors
            .iter()
            .map(|f| {
                (
                    crate::expr::pretty::full(&f.expr, &m.syms),
                    f.exponent,
                    f.depends_on_state,
                )
            })
            .collect(),
    }
}

impl Report {
    /// Summarises a derivation, its zero-dynamics analysis, the extension the plant needed (if any) and the lowered functions'
    /// operation counts (name, before, after sharing).
    pub fn new(
        p: &Plant,
        d: &Derivation,
        zd: &Analysis,
        extension: Option<Extension>,
        ops: Vec<(String, usize, usize)>,
    ) -> Report {
        let m = &p.model;
        Report {
            name: m.name.clone(),
            plant: system(&d.plant, m, Some(&zd.plant)),
            actuators: d.act.as_ref().map(|a| system(&a.act, m, None)),
            full: d.act.as_ref().map(|a| system(&a.full, m, zd.full.as_ref())),
            c1c2: d.act.as_ref().is_some_and(|a| a.c1c2.is_some()),
            ops,
            extension,
            mechanics: MechanicsReport::new(p),
            estimation: crate::analysis::observability::Observability::of(p, d, zd),
        }
    }

    /// Text for people.
    pub fn text(&self) -> String {
        let mut s = format!("model {}\n", self.name);
        if let Some(x) = &self.extension {
            s.push_str(&extension_text(x));
        }
        if let Some(mr) = &self.mechanics {
            s.push_str(&mr.text());
        }
        let sys = |s: &mut String, title: &str, r: &SystemReport| {
            s.push_str(&format!(
                "\n{title}\n  relative degrees: {:?}\n  zero dynamics dimension: {}\n",
                r.relative_degrees, r.zero_dynamics_dim
            ));
            if let Some(z) = &r.zero_dynamics {
                s.push_str(&format!("  zero dynamics: {}\n", z.verdict()));
                if z.dimension > 0 && !z.equilibria.is_empty() {
                    s.push_str(&format!(
                        "  equilibria found for the reference ({} starts; * = the verdict's):\n{}",
                        z.starts,
                        z.equilibria_text()
                    ));
                }
            }
            s.push_str(&format!(
                "  det beta = {}\n  singular set: {}\n",
                r.det_factored, r.singular_set
            ));
            if !r.undefined_where.is_empty() {
                s.push_str(&format!("  undefined where: {} (a factor of det beta's denominator: beta is not finite there)\n", r.undefined_where));
            }
        };
        sys(
            &mut s,
            "plant (two-stage outer loop and Case 1)",
            &self.plant,
        );
        if let Some(a) = &self.actuators {
            sys(&mut s, "actuator subsystem (two-stage inner loop)", a);
        }
        if let Some(f) = &self.full {
            sys(
                &mut s,
                "full system, plant plus actuators (classical one-step FL, Case 4)",
                f,
            );
            s.push_str(&format!(
                "  C1, C2, N form: {}\n",
                if self.c1c2 {
                    "yes (every full degree is the plant degree plus one)"
                } else {
                    "no"
                }
            ));
        }
        if let Some(e) = &self.estimation {
            s.push_str(&e.text());
        }
        s.push_str("\noperation counts (naive tree -> optimized DAG)\n");
        for (n, b, a) in &self.ops {
            s.push_str(&format!("  {n:<22} {b:>8} -> {a:>6}\n"));
        }
        s
    }

    /// JSON for tools.
    pub fn json(&self) -> Value {
        let sys = |r: &SystemReport| {
            json!({
                "relative_degrees": r.relative_degrees,
                "zero_dynamics_dim": r.zero_dynamics_dim,
                "det_beta_factored": r.det_factored_full,
                "singular_set": r.singular_set_full,
                "undefined_where": r.undefined_where_full,
                "factors": r.factors.iter().map(|(e, p, s)| json!({"factor": e, "exponent": p, "depends_on_state": s})).collect::<Vec<_>>(),
                "zero_dynamics": r.zero_dynamics.as_ref().map(ZeroDynamics::json),
                "equilibria": r.zero_dynamics.as_ref().map(ZeroDynamics::equilibria_json),
            })
        };
        let mut v = json!({
            "model": self.name,
            "plant": sys(&self.plant),
            "actuators": self.actuators.as_ref().map(sys),
            "full": self.full.as_ref().map(sys),
            "c1c2": self.c1c2,
            "operation_counts": self.ops.iter().map(|(n, b, a)| json!({"function": n, "before": b, "after": a})).collect::<Vec<_>>(),
        });
        // Only extended models carry the key, so the other models' reports are unchanged.
        if let Some(x) = &self.extension {
            v["extension"] = extension_json(x);
        }
        if let Some(mr) = &self.mechanics {
            v["mechanics"] = mr.json();
        }
        if let Some(e) = &self.estimation {
            v["estimation"] = e.json();
        }
        v
    }
}

/// The extension in words and numbers.
fn extension_text(x: &crate::symbolic::extend::Extension) -> String {
    let mut s = format!(
        "\ndynamic extension (Descusse-Moog, Isidori section 5.4): {}\n  plant: relative degrees {:?}, beta has rank {} < {} at every state\n",
        x.summary(),
        x.plant_relative_degrees,
        x.plant_rank,
        x.integrators.len()
    );
    for (i, st) in x.steps.iter().enumerate() {
        s.push_str(&format!(
            "  step {}: relative degrees {:?}, rank {}; rows of {} depend on {}; prolong {}\n",
            i + 1,
            st.relative_degrees,
            st.rank,
            st.dependent.join(", "),
            st.independent.join(", "),
            st.prolonged.join(", ")
        ));
    }
    let comp: Vec<&str> = x.compensator.iter().map(|(_, n)| n.as_str()).collect();
    s.push_str(&format!(
        "  compensator states: {} (x_e = (x, zeta), {} + {} = {} states)\n  new inputs (the extended system's): {}\n  {}\n  the systems below are the extended system's\n",
        comp.join(", "),
        x.plant_nx,
        comp.len(),
        x.plant_nx + comp.len(),
        x.new_inputs.join(", "),
        if x.stated {
            "stated in [extension]"
        } else {
            "found automatically"
        }
    ));
    s
}

fn extension_json(x: &crate::symbolic::extend::Extension) -> Value {
    json!({
        "summary": x.summary(),
        "integrators": x.integrators.iter().map(|(n, k)| json!({"input": n, "integrators": k})).collect::<Vec<_>>(),
        "plant_relative_degrees": x.plant_relative_degrees,
        "plant_rank": x.plant_rank,
        "plant_states": x.plant_nx,
        "compensator_states": x.compensator.iter().map(|(_, n)| n).collect::<Vec<_>>(),
        "extended_states": x.plant_nx + x.compensator.len(),
        "new_inputs": x.new_inputs,
        "stated": x.stated,
        "steps": x.steps.iter().map(|st| json!({
            "relative_degrees": st.relative_degrees,
            "rank": st.rank,
            "independent_outputs": st.independent,
            "dependent_outputs": st.dependent,
            "prolonged_inputs": st.prolonged,
        })).collect::<Vec<_>>(),
    })
}
