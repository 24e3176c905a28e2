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

/// What the region's tail diagnosis flags, naming the terms: "the camera term is
/// heavy-tailed" only for a term diagnosed heavy, "the light term is not yet diagnosable" for
/// one with too few draws, "not estimable" for one without a value; None when every term
/// passed.
pub fn flag_words(stats: &crate::noise::RegionStats) -> Option<String> {
    const NAMES: [&str; 3] = ["interaction", "camera", "light"];
    let terms = stats.terms();
    let pick = |f: &dyn Fn(&crate::noise::Est) -> bool| -> Vec<&str> {
        (0..3).filter(|&k| f(terms[k])).map(|k| NAMES[k]).collect()
    };
    let heavy = pick(&|e| !e.reliable && e.value.is_some() && e.khat.is_some());
    let early = pick(&|e| !e.reliable && e.value.is_some() && e.khat.is_none());
    let none = pick(&|e| e.value.is_none());
    let group = |names: &[&str], one: &str, many: &str| -> Option<String> {
        match names {
            [] => None,
            [a] => Some(format!("the {a} term {one}")),
            _ => Some(format!("the {} terms {many}", names.join(" and "))),
        }
    };
    let parts: Vec<String> = [
        group(&heavy, "is heavy-tailed", "are heavy-tailed"),
        group(&early, "is not yet diagnosable", "are not yet diagnosable"),
        group(&none, "is not estimable", "are not estimable"),
    ]
    .into_iter()
    .flatten()
    .collect();
    (!parts.is_empty()).then(|| parts.join("; "))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::{Est, RegionStats};

    fn est(value: Option<f64>, khat: Option<f64>, reliable: bool) -> Est {
        Est {
            value,
            se: value.map(|_| 0.1),
            khat,
            reliable,
        }
    }

    /// "heavy-tailed" only for a term diagnosed so, named; "not yet diagnosable" and "not
    /// estimable" where those are the truth; nothing when every term passed.
    #[test]
    fn flags_name_what_is_true() {
        let ok = est(Some(1.0), Some(0.2), true);
        let mut r = RegionStats {
            term_interaction: ok,
            term_camera: ok,
            term_light: ok,
            ..Default::default()
        };
        assert_eq!(flag_words(&r), None);
        r.term_camera = est(Some(1.0), Some(1.5), false);
        assert_eq!(
            flag_words(&r).as_deref(),
            Some("the camera term is heavy-tailed")
        );
        r.term_camera = est(Some(1.0), None, false);
        r.term_light = est(Some(1.0), None, false);
        assert_eq!(
            flag_words(&r).as_deref(),
            Some("the camera and light terms are not yet diagnosable")
        );
        // An all-black render: nothing estimable, nothing called heavy.
        let none = est(None, None, false);
        let black = RegionStats {
            term_interaction: none,
            term_camera: none,
            term_light: none,
            ..Default::default()
        };
        let w = flag_words(&black).unwrap();
        assert!(!w.contains("heavy"), "{w}");
        assert!(w.contains("not estimable"), "{w}");
    }
}
