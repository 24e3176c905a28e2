//! The values of the command line's flags: their parsers, whose messages say what is
//! expected, and numbers as messages print them.

use crate::noise::Estimator;

pub(super) fn parse_estimator(s: &str) -> Result<Estimator, String> {
    match s {
        "u" => Ok(Estimator::U),
        "split" => Ok(Estimator::Split),
        _ => Err("expected u or split".into()),
    }
}

/// A whole-number flag's value from LO to HI, with a message that says so (Rust's own says
/// "invalid digit found in string", and clap's tip for a negative one would make it the
/// scene). A value that parses is taken whatever its range: the checks after name the flag's
/// limits where they depend on more than the flag (HI at the type's largest: no limit said).
pub fn whole<T: TryFrom<u64>, const LO: u64, const HI: u64>(s: &str) -> Result<T, String> {
    let t = s.trim();
    let range = match (LO, HI) {
        (0, u64::MAX) => "a whole number, 0 or more,".to_string(),
        (lo, u64::MAX) => format!("a whole number, {lo} or more,"),
        (lo, hi) => format!("a whole number from {lo} to {hi}"),
    };
    match t.parse::<u64>() {
        Ok(v) => T::try_from(v).map_err(|_| format!("{range} is expected ({t} is larger)")),
        Err(_) => Err(match t.parse::<f64>() {
            Ok(x) if x < 0.0 => format!("{range} is expected ({t} is negative)"),
            Ok(x) if x.is_finite() && x.fract() == 0.0 && x <= HI as f64 => {
                format!("write {t} as a whole number, without a point or an exponent")
            }
            Ok(x) if x.is_finite() && x.fract() == 0.0 => {
                format!("{range} is expected ({t} is larger)")
            }
            _ => format!("{range} is expected ({t} is not one)"),
        }),
    }
}

pub(super) fn parse_roi(s: &str) -> Result<[u32; 4], String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|x| x.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            format!(
                "expected X0,Y0,X1,Y1: four pixel coordinates, whole numbers 0 or more (got {s})"
            )
        })?;
    if v.len() != 4 {
        return Err("expected four numbers X0,Y0,X1,Y1".into());
    }
    if v[2] <= v[0] || v[3] <= v[1] {
        return Err("the region is empty: need X1 > X0 and Y1 > Y0".into());
    }
    Ok([v[0], v[1], v[2], v[3]])
}

/// A derived value (a scene's size, a ratio) to 4 significant digits.
pub(super) fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    if x.abs() < 1e-3 || x.abs() >= 1e6 {
        return format!("{x:.3e}");
    }
    let decimals = (3 - x.abs().log10().floor() as i32).max(0) as usize;
    let t = format!("{x:.decimals$}");
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

/// A number as a person wrote it: plain, or in exponent form when very small or large.
pub(super) fn num(x: f64) -> String {
    if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e6) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}
