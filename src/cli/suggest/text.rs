//! `bdpm suggest`'s report: the timing model, the rounds, the suggestion and its decision, the
//! radius decision's table, the render after the pilot and the validation, as text.

use super::SuggestSummary;
use crate::analysis::plan::TRUST;

pub fn report(s: &SuggestSummary) -> String {
    let g = &s.suggestion;
    let m = &s.timing_model;
    let mut t = format!(
        "timing model ({} fit): T = {:.3e} + {:.3e} NF + sum_p NB_p ({:.3e} + {:.3e} NF) s\n",
        s.timing_fit, m.t0, m.t_light, m.t_camera, m.t_merge
    );
    if s.rounds.len() > 1 {
        for (k, rd) in s.rounds.iter().enumerate() {
            t += &format!(
                "round {}: NF {} NB {} -> NF {} NB {}, predicted {:.2}x, {}: {}\n",
                k + 1,
                rd.nf,
                rd.nb,
                rd.suggested_nf,
                rd.suggested_nb,
                rd.predicted_speedup,
                if rd.recommended {
                    "recommended"
                } else {
                    "kept"
                },
                rd.decided_by
            );
        }
    }
    let last = s.rounds.last();
    t += &format!(
        "current   NF = {:>9}  NB = {:>5}   seconds to rms target: {:.3e}{}\n",
        last.map_or(s.nf, |r| r.nf),
        last.map_or(s.nb, |r| r.nb),
        g.seconds_to_target_current,
        if s.rounds.len() > 1 {
            "   (the last round's counts)"
        } else {
            ""
        }
    );
    t += &format!(
        "suggested NF = {:>9}  NB = {:>5}   seconds to rms target: {:.3e}   predicted speed-up {:.2}x\n",
        g.nf, g.nb, g.seconds_to_target_suggested, g.predicted_speedup
    );
    if let Some(r) = g.predicted_speedup_range {
        t += &format!(
            "  speed-up range (+- 2 jackknife se over the iteration blocks): [{:.2}, {:.2}]\n",
            r[0], r[1]
        );
    }
    t += &format!("  {}\n", g.recommendation());
    if g.at_trust_edge && g.recommended {
        t += &format!("  (at the edge of the range the timing model is trusted in, {TRUST}x around the current counts, after {} rounds: more --rounds, or apply it and run suggest again)\n", s.rounds.len());
    }
    t += &format!(
        "  within 10% of the best: NF in [{}, {}], NB in [{}, {}]\n",
        g.nf_range[0], g.nf_range[1], g.nb_range[0], g.nb_range[1]
    );
    if let Some(d) = &s.radius_decision {
        t += &radius_table(d);
    }
    let moved = s.radius_decision.as_ref().is_some_and(|d| d.recommended);
    if s.rounds.len() > 1 || (s.final_nf, s.final_nb) != (s.nf, s.nb) || moved {
        t += &format!(
            "render at NF {} NB {}{} (started from NF {} NB {})\n",
            s.final_nf,
            s.final_nb,
            if moved {
                format!(" radius {:.4e}", s.final_radius)
            } else {
                String::new()
            },
            s.nf,
            s.nb
        );
    }
    if let Some(p) = &g.per_pixel {
        t += &format!(
            "per-pixel NF = {:>9}  mean NB = {:.1}   predicted speed-up {:.2}x\n",
            p.nf, p.nb_mean, p.predicted_speedup
        );
        t += &if p.recommended {
            format!(
                "  the map is recommended: at least {:.2}x over the uniform suggestion\n",
                p.guaranteed_over_uniform
            )
        } else {
            format!(
                "  uniform counts suffice here: the map gains at least {:.2}x over them, below {}x\n",
                p.guaranteed_over_uniform,
                crate::analysis::plan::MIN_GAIN
            )
        };
    }
    if let Some(e) = &s.reference {
        t += &format!("pilot's {}", crate::cli::reference_line(e));
        if let (Some(v), Some(b)) = (e.variance.value, e.bias2.value) {
            t += &format!(
                "  the counts change the variance part ({:.0}% of the error); bias^2 ({:.0}%) needs a smaller radius\n",
                100.0 * v / (v + b.max(0.0)).max(f64::MIN_POSITIVE),
                100.0 * b.max(0.0) / (v + b.max(0.0)).max(f64::MIN_POSITIVE)
            );
        } else {
            t += "  the pilot's variance is not measured (its counts change every iteration), so neither is its bias^2: render at fixed counts with --reference for the split\n";
        }
        if let Some(v) = e.verdict() {
            t += &format!("  {v}\n");
        }
    }
    if let Some(tr) = &s.then_render {
        let m = &tr.mixture;
        t += &format!(
            "rendered {:.1} s at NF {} NB {}: {} iterations after the pilot's {} kept, weighted {:.2} (law-predicted relative variance of the image {:.2e}: {:.2e} without the pilot)\n",
            tr.seconds, tr.nf, tr.nb, m.final_iterations, m.pilot_iterations, m.pilot_weight, m.variance_mixture, m.variance_final
        );
    }
    if let Some(v) = &s.validation {
        t += &format!(
            "measured over {:.0} s each: current {} it, suggested {} it: measured speed-up {:.2}x (predicted {:.2}x)\n",
            v.seconds, v.current.iterations, v.suggested.iterations, v.measured_speedup, s.predicted_overall()
        );
        if let (Some(m), Some(p)) = (v.measured_speedup_per_pixel, &g.per_pixel) {
            t += &format!(
                "  per-pixel NB: measured speed-up {:.2}x (predicted {:.2}x)\n",
                m, p.predicted_speedup
            );
        }
    }
    t
}

/// The radius decision as a table: every radius's counts, cost and predicted error after the
/// budget, the choice and how the measured quantities go with r.
fn radius_table(d: &crate::analysis::radius::RadiusDecision) -> String {
    let mut t = format!(
        "radius for a budget of {:.3} s (a pilot at each radius, the counts best for each):\n\
         \x20 radius        NF     NB     s/it   variance     bias^2 (+- 2 se)          total\n",
        d.budget_seconds
    );
    for (k, p) in d.points.iter().enumerate() {
        let b = p.bias2.value.unwrap_or(f64::NAN);
        let se = p
            .bias2
            .se
            .map_or("?".to_string(), |s| format!("{:.1e}", 2.0 * s));
        t += &format!(
            "  x{:<5.2} {:>9} {:>6} {:>8.3e} {:>10.3e} {:>10.3e} +- {:<8}{:<6} {:>10.3e}{}\n",
            p.factor,
            p.nf,
            p.nb,
            p.seconds_per_iteration,
            p.variance_at_budget,
            b,
            se,
            if p.bias_reliable { "" } else { " (>=)" },
            p.error_at_budget,
            if k == d.chosen { "  <- chosen" } else { "" }
        );
    }
    t += &format!(
        "  {}: {}\n",
        if d.recommended { "recommended" } else { "kept" },
        d.decided_by
    );
    if let Some(l) = &d.ladder {
        let (p, se) = (l.p.value.unwrap_or(f64::NAN), l.p.se.unwrap_or(f64::NAN));
        t += &format!(
            "  bias^2 across the radii (the steps between their pilots): p {p:.2} +- {se:.2}, {}\n",
            if l.reliable {
                "reliable: the table's bias^2"
            } else {
                "not reliable: each pilot's own nested estimate instead"
            }
        );
    }
    let e = &d.exponents;
    let x = |v: Option<f64>| v.map_or("?".to_string(), |v| format!("{v:.2}"));
    t += &format!(
        "  across the radii: interaction ~ r^{}, camera ~ r^{}, light ~ r^{}, seconds per iteration ~ r^{}, bias^2 ~ r^{}\n",
        x(e.interaction),
        x(e.camera),
        x(e.light),
        x(e.seconds),
        x(e.bias2)
    );
    t
}
