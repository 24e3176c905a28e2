//! The analysis as text: the lines the command line prints and the viewer shows.

/// The tail diagnosis of an estimate, as the region table and the viewer show it.
pub fn tail_note(e: &crate::noise::Est) -> String {
    match (e.khat, e.reliable) {
        (Some(k), true) => format!("khat {k:.2}"),
        (Some(k), false) => {
            format!("khat {k:.2}  UNRELIABLE: heavy tail, the error bar understates")
        }
        (None, true) => String::new(),
        (None, false) => "tail not yet diagnosable (too few draws)".into(),
    }
}

/// A term whose coefficient vanishes at these counts (camera at NF = 1, light at NB = 1):
/// what to show instead of "0 ± 0", which would read as measured. Terms: 0 interaction,
/// 1 camera, 2 light.
pub fn vanished_term(k: usize, nf: u64, nb: f64) -> Option<String> {
    match k {
        1 if nf <= 1 => Some("0 at NF = 1 (B is not estimable from one light path)".into()),
        2 if nb <= 1.0 => Some("0 at NB = 1 (F is not estimable from one camera path)".into()),
        _ => None,
    }
}

/// The error against the reference, as the render prints it.
pub fn reference_line(e: &crate::analysis::reference::ReferenceError) -> String {
    use crate::analysis::reference::Relation;
    let f = |v: &crate::analysis::reference::ValueSe| match (v.value, v.se) {
        (Some(x), Some(s)) => format!("{x:.3e} ± {s:.1e}"),
        (Some(x), None) => format!("{x:.3e}"),
        _ => "not measured".into(),
    };
    let rv = e
        .reference_variance
        .map_or(String::new(), |v| format!("{v:.3e}"));
    let parts = match e.relation {
        Relation::Clean => format!(
            "variance {} + bias^2 {} ({})",
            f(&e.variance),
            f(&e.bias2),
            match e.reference_variance_unknown {
                Some(why) =>
                    format!("the reference's own variance unknown, {why}; taken as noise-free"),
                None => "assuming a noise-free reference".into(),
            }
        ),
        Relation::Independent => format!(
            "variance {} + the reference's variance {rv} + bias^2 {}",
            f(&e.variance),
            f(&e.bias2)
        ),
        Relation::Nested => format!(
            "variance {} + the reference's part {rv} + bias^2 relative to A {} (A is an earlier \
             state of this run: B - A is noise only, and nothing here measures B's bias against \
             the truth)",
            f(&e.variance),
            f(&e.bias2)
        ),
    };
    format!(
        "error against the reference over {} pixels: relative MSE {} = {parts}\n",
        e.pixels,
        f(&e.rel_mse),
    )
}
