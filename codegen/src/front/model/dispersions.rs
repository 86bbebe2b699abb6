//! The spec's `[uncertainty]`: each dispersion validated, and refused where a draw would leave an expression's domain (a negative length under a square root).

use super::*;

/// `[uncertainty]`: every name resolved (a parameter, or after `initial.` a plant state), numbers finite, sd >= 0, lo <= hi.
pub(super) fn dispersions(
    src: &SourceMap,
    errs: &mut Vec<Diagnostic>,
    raw: &[crate::front::spec::UncertaintyEntry],
    syms: &[Symbol],
    params: &[SymId],
    states: &[SymId],
) -> Vec<Dispersion> {
    let mut out: Vec<Dispersion> = Vec::new();
    for e in raw {
        let (list, what) = if e.initial {
            (states, "state")
        } else {
            (params, "parameter")
        };
        let Some(index) = list.iter().position(|&k| syms[k].name == e.name) else {
            let names: Vec<&str> = list.iter().map(|&k| syms[k].name.as_str()).collect();
            errs.push(
                src.error(
                    e.key_offset,
                    Problem::UncertaintyForUnknown {
                        name: e.name.clone(),
                        what,
                    },
                )
                .with_note(format!(
                    "{what}s: {}{}",
                    names.join(", "),
                    if e.initial {
                        ""
                    } else {
                        " (a state's initial value is `\"initial.STATE\"`)"
                    }
                )),
            );
            continue;
        };
        let invalid = |detail: String| {
            src.error(
                e.key_offset,
                Problem::UncertaintyInvalid {
                    name: e.name.clone(),
                    detail,
                },
            )
        };
        let nominal = syms[list[index]].default;
        if !(e.a.is_finite() && e.b.is_finite()) {
            errs.push(invalid(format!("[{}, {}] must be finite", e.a, e.b)));
        } else if let Some(detail) = out_of_domain(e, nominal) {
            errs.push(invalid(detail));
        } else if e.normal && e.b < 0.0 {
            errs.push(invalid(format!("standard deviation {} is negative", e.b)));
        } else if !e.normal && e.a > e.b {
            errs.push(invalid(format!(
                "lower bound {} is above upper bound {}",
                e.a, e.b
            )));
        } else if e.known && e.initial {
            errs.push(invalid(
                "`known` applies to parameters only (the controller measures the state)"
                    .to_string(),
            ));
        } else if out
            .iter()
            .any(|d| d.initial == e.initial && d.index == index)
        {
            errs.push(src.error(
                e.key_offset,
                Problem::DuplicateUncertainty {
                    name: e.name.clone(),
                },
            ));
        } else {
            out.push(Dispersion {
                initial: e.initial,
                index,
                normal: e.normal,
                a: e.a,
                b: e.b,
                known: e.known,
            });
        }
    }
    out
}

/// Largest factor of a parameter's nominal value a dispersion may reach, and the absolute state limit of a simulation (an initial value
/// beyond it diverges at t = 0).
pub(super) const FACTOR_MAX: f64 = 1e6;
pub(super) const INITIAL_MAX: f64 = 1e4;

/// Why a dispersion's draws can leave the quantity's domain, if they can. A parameter keeps its sign: its factor must stay positive
/// (a mass or a time constant through zero is another plant), so a uniform factor needs lo > 0 and a normal one a mean of at least
/// three standard deviations (the campaign redraws a non-positive factor; at 3 sd that is 0.13 % of the draws, so what runs is the
/// normal the spec wrote). A factor of a zero nominal value disperses nothing. Initial values stay within the simulation's state limit.
pub(super) fn out_of_domain(
    e: &crate::front::spec::UncertaintyEntry,
    nominal: f64,
) -> Option<String> {
    let (lo, hi) = if e.normal {
        (e.a - 6.0 * e.b.abs(), e.a + 6.0 * e.b.abs())
    } else {
        (e.a, e.b)
    };
    let spread = if e.normal {
        "mean +- 6 sd"
    } else {
        "the range"
    };
    if e.initial {
        return (lo.abs().max(hi.abs()) > INITIAL_MAX).then(|| {
            format!(
                "{spread} reaches {:e}, beyond the simulation's state limit {INITIAL_MAX:e}",
                if lo.abs() > hi.abs() { lo } else { hi }
            )
        });
    }
    let keep_sign =
        "a dispersion is a factor of the nominal value and must keep the parameter's sign";
    if nominal == 0.0 {
        Some("the nominal value is 0, and a factor of 0 is 0: give the parameter a nonzero default, or no dispersion".into())
    } else if !e.normal && e.a <= 0.0 {
        Some(format!(
            "factor lower bound {} is not positive: {keep_sign} (use lo > 0)",
            e.a
        ))
    } else if e.normal && e.a <= 0.0 {
        Some(format!("mean factor {} is not positive: {keep_sign}", e.a))
    } else if e.normal && e.a < 3.0 * e.b {
        Some(format!(
            "standard deviation {} is more than a third of the mean {}: the mean is {:.2} standard deviations from zero, so more than 0.13 % of the draws would make the factor non-positive ({keep_sign}); use a smaller sd or a uniform factor",
            e.b,
            e.a,
            e.a / e.b
        ))
    } else if hi > FACTOR_MAX {
        Some(format!(
            "{spread} reaches a factor of {hi:e}, beyond {FACTOR_MAX:e} x nominal"
        ))
    } else {
        None
    }
}
