//! What the C output has beside the function table, as the Rust output has it: the plant's zero dynamics (`NAME_zero_dynamics`, the
//! Rust `zero_dynamics`: the coordinate rows of x' = f + G alpha(x)) with its coordinates, and the embedded report (`NAME_report_text()`,
//! the text the Rust module embeds as `REPORT_TEXT`).

use crate::backend::c::{CFiles, Cx};
use crate::lower::plan::{Arg, Item};
use crate::lower::LoweredPlan;
use std::fmt::Write as _;

/// The header declarations and the source of `NAME_zero_dynamics` (nothing where the Rust output has no `zero_dynamics`: dimension 0, or
/// no coordinates found).
pub(crate) fn zero_dynamics(
    cx: &Cx,
    lowered: &LoweredPlan,
    zd: &crate::analysis::zero_dynamics::ZeroDynamics,
) -> (String, String) {
    let (m, pre, ft) = (cx.m, cx.pre.as_str(), cx.ft);
    if zd.dimension == 0 || zd.coordinates.is_empty() {
        return (String::new(), String::new());
    }
    let idx: Vec<usize> = zd
        .coordinates
        .iter()
        .filter_map(|c| m.states.iter().position(|&k| m.sym_name(k) == c))
        .collect();
    // x' = xdot(x, u, p) with its arguments in the plan's order.
    let xdot_args = lowered.items.iter().find_map(|(i, _)| match i {
        Item::Matrix(f) if f.id.name() == "xdot" => Some(f.args.clone()),
        _ => None,
    });
    let has_alpha = lowered
        .items
        .iter()
        .any(|(i, _)| matches!(i, Item::Alpha(feedlin_model::System::Plant)));
    let (Some(args), true) = (xdot_args, has_alpha) else {
        return (String::new(), String::new());
    };
    let call: Vec<&str> = args.iter().map(|a| a.name()).collect();
    let k = idx.len();
    let names: Vec<String> = zd.coordinates.iter().map(|c| format!("\"{c}\"")).collect();
    let reference: Vec<String> = zd
        .reference
        .iter()
        .map(|(n, v)| format!("{n} = {v}"))
        .collect();
    let mut h = String::new();
    let _ = writeln!(
        h,
        "/* The states completing the normal-form coordinates T(x) to a local diffeomorphism at the zero dynamics' equilibrium: eta = ({}). */\n#define {pre}NZ {k}\nextern const char *const {pre}zero_dynamics_coordinates[{pre}NZ];",
        zd.coordinates.join(", ")
    );
    let doc = format!(
        "Zero dynamics of the plant: eta' (NAME_NZ entries) for eta = ({}), under the law at v = 0 (u = alpha(x), so y^(r) = 0), i.e. the selected rows of f(x) + G(x) alpha(x).\nOn the manifold T(x) = T_ref (outputs held at a constant reference) this is eta' = q(T_ref, eta), the internal dynamics the law leaves free.\nAt the reference {}: {}.\nReturns 0, or alpha's code where alpha refuses (the singular set); eta_dot is left unspecified then.",
        zd.coordinates.join(", "),
        reference.join(", "),
        zd.verdict()
    )
    .replace("NAME_", pre);
    let proto =
        format!("int {pre}zero_dynamics(const {ft} *x, const {pre}params *p, {ft} *eta_dot)");
    let _ = writeln!(h, "{}{proto};\n", crate::backend::c::comment(&doc));
    let mut c = format!(
        "const char *const {pre}zero_dynamics_coordinates[{pre}NZ] = {{{}}};\n\n{proto} {{\n    {ft} u[{pre}NU], xd[{pre}NX];\n    const int rc = {pre}alpha(x, p, u, 0);\n    if (rc != {pre}OK) return rc;\n    {pre}xdot({}, xd);\n",
        names.join(", "),
        call.join(", ")
    );
    for (o, i) in idx.iter().enumerate() {
        let _ = writeln!(c, "    eta_dot[{o}] = xd[{i}];");
    }
    c.push_str("    return 0;\n}\n\n");
    (h, c)
}

/// Adds `const char *NAME_report_text(void)`: the report text, as a byte array (a string literal that long is beyond what C99 asks compilers to take).
pub(crate) fn add_report(files: &mut CFiles, name: &str, text: &str) {
    let pre = format!("{name}_");
    let decl = format!("/* What `feedlin-codegen report` prints for this spec (relative degrees, zero dynamics, factored determinants, singular sets,\n * operation counts): the text the Rust module embeds as REPORT_TEXT. NUL-terminated, static. */\nconst char *{pre}report_text(void);\n\n");
    before_endif(&mut files.header, &decl);
    let mut s = format!(
        "static const unsigned char {pre}report_text_[{}] = {{",
        text.len() + 1
    );
    for (i, b) in text.bytes().chain([0]).enumerate() {
        if i % 24 == 0 {
            s.push_str("\n   ");
        }
        let _ = write!(s, " {b},");
    }
    let _ = write!(s, "\n}};\n\nconst char *{pre}report_text(void) {{\n    return (const char *){pre}report_text_;\n}}\n");
    files.source.push('\n');
    files.source.push_str(&s);
}

/// Inserts declarations before the header's closing `#endif`.
pub(crate) fn before_endif(header: &mut String, decls: &str) {
    let at = header.rfind("#endif").unwrap_or(header.len());
    header.insert_str(at, decls);
}

/// One of the two-stage law's fused functions the Rust output has beside the table (`b_beta_rates`, `b_beta_u_dot`,
/// `reference_with_jacobian`, `b_beta_left`, `b_left_w_dot`), as a C function writing its matrices (row-major) into the
/// output arrays: its doc, prototype and body, and its name. None for items that are not such functions.
pub(crate) fn fused(
    cx: &Cx,
    item: &Item,
    l: &crate::lower::Lowered,
) -> Option<(String, String, String, String)> {
    use Arg::{Xa, Xdot, P, U, X};
    let (nu, ma) = (cx.m.inputs.len(), cx.m.act_inputs.len());
    let (name, args, outs, doc): (&str, Vec<Arg>, Vec<(&str, usize)>, &str) = match item {
        Item::BBetaRates => ("b_beta_rates", vec![X, Xa, P], vec![("b", nu), ("beta", nu * nu), ("b_dot", nu), ("beta_dot", nu * nu)],
            "The plant's b and beta with their time derivatives b' and beta' along the plant velocity x' = f(x) + G(x) d(x_a) that the actuator state x_a drives, in one function (shared subexpressions): the same numbers as b_beta, b_dot and beta_dot along xdot(x, drive(xa))."),
        Item::BBetaUDot => ("b_beta_u_dot", vec![X, Xdot, U, P], vec![("out", nu)],
            "(b + beta u)' along a state velocity for a fixed plant input u: b_dot(x, xdot) + beta_dot(x, xdot) u in one forward-mode pass, without forming beta_dot."),
        Item::ReferenceWithJacobian => ("reference_with_jacobian", vec![U, P], vec![("yd", ma), ("jac", ma * nu)],
            "The reference map y_a,d = reference(u) and its Jacobian d reference / d u together (shared subexpressions): the same numbers as reference and reference_jacobian."),
        Item::BBetaLeft => ("b_beta_left", vec![X, P], vec![("b", nu), ("left", nu * nu)],
            "b and the left factor L of the plant's beta = L K, evaluated together (K = G[input rows, :], parameters only)."),
        Item::BLeftWDot => ("b_left_w_dot", vec![X, Xdot, U, P], vec![("out", nu)],
            "(b + L w)' along a state velocity for a fixed w = K u (beta = L K, see b_beta_left): b_dot + beta_dot u from a smaller forward-mode pass."),
        _ => return None,
    };
    let mut targets = vec![];
    for (o, n) in &outs {
        targets.extend((0..*n).map(|k| format!("{o}[{k}]")));
    }
    let body = crate::backend::c::lanes::lower_into(cx, &l.dag, &l.roots, &targets);
    let mut params = cx.params(&args);
    params.extend(outs.iter().map(|(o, _)| format!("{} *{o}", cx.ft)));
    let sizes: Vec<String> = outs.iter().map(|(o, n)| format!("{o} ({n})")).collect();
    Some((
        format!(
            "{doc}\nOutputs, row-major: {}. Returns 0.",
            sizes.join(", ")
        ),
        format!("int {}{name}({})", cx.pre, params.join(", ")),
        format!("{body}    return 0;\n"),
        name.to_string(),
    ))
}
