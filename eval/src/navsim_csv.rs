//! `--format navsim-csv`: the columns and average row of navsim's result CSV (`run_pdm_score*.py`), so the two
//! tools' outputs can be diffed.
//!
//! Columns `token, valid, no_at_fault_collisions, drivable_area_compliance, ego_progress,
//! time_to_collision_within_bound, comfort, driving_direction_compliance, score`; one row per token, then
//! `average`: each metric's mean over the valid rows (pandas' `mean(skipna=True)`, invalid rows being empty) and
//! `valid` = all rows valid. Numbers are written as Python's `repr` writes floats (`1.0`, `0.25`, `1e-05`), booleans
//! as `True`/`False`. navsim's leading pandas index column is left out.

use crate::evaluate::Row;
use crate::report::Summary;

/// navsim's result columns.
pub const NAVSIM_COLUMNS: [&str; 9] = [
    "token",
    "valid",
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "ego_progress",
    "time_to_collision_within_bound",
    "comfort",
    "driving_direction_compliance",
    "score",
];

/// A float as Python's `repr` writes it (shortest round trip; exponent form below 1e-4 and from 1e16).
pub fn python_float(x: f64) -> String {
    if x.is_nan() {
        return "nan".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf".into() } else { "-inf".into() };
    }
    if x == 0.0 {
        return if x.is_sign_negative() { "-0.0".into() } else { "0.0".into() };
    }
    // Shortest round-trip digits and the decimal exponent, from Rust's `{:e}` (e.g. "1.2345e-7").
    let sci = format!("{:e}", x);
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let neg = mantissa.starts_with('-');
    let digits: String = mantissa.chars().filter(|c| c.is_ascii_digit()).collect();
    let sign = if neg { "-" } else { "" };
    if (-4..16).contains(&exp) {
        let point = exp + 1; // digits before the decimal point
        let s = if point <= 0 {
            format!("0.{}{}", "0".repeat((-point) as usize), digits)
        } else if point as usize >= digits.len() {
            format!("{}{}.0", digits, "0".repeat(point as usize - digits.len()))
        } else {
            format!("{}.{}", &digits[..point as usize], &digits[point as usize..])
        };
        format!("{sign}{s}")
    } else {
        let m = if digits.len() > 1 { format!("{}.{}", &digits[..1], &digits[1..]) } else { digits.clone() };
        let e = if exp < 0 { format!("-{:02}", -exp) } else { format!("+{exp:02}") };
        format!("{sign}{m}e{e}")
    }
}

/// The CSV text.
pub fn render_navsim_csv(rows: &[Row]) -> String {
    let mut out = NAVSIM_COLUMNS.join(",");
    out.push('\n');
    let num = |v: Option<f64>| v.map(python_float).unwrap_or_default();
    for r in rows {
        let s = r.result.as_ref().ok();
        let fields = [
            crate::report::csv_field(&r.token),
            if s.is_some() { "True".into() } else { "False".into() },
            num(s.map(|s| s.nc)),
            num(s.map(|s| s.dac)),
            num(s.map(|s| s.ep)),
            num(s.map(|s| s.ttc)),
            num(s.map(|s| s.comfort)),
            num(s.map(|s| s.ddc)),
            num(s.map(|s| s.pdms)),
        ];
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    let m = Summary::of(rows);
    let fields = [
        "average".to_string(),
        if m.invalid == 0 { "True".into() } else { "False".into() },
        num(m.no_at_fault_collisions),
        num(m.drivable_area_compliance),
        num(m.ego_progress),
        num(m.time_to_collision),
        num(m.comfort),
        num(m.driving_direction_compliance),
        num(m.score),
    ];
    out.push_str(&fields.join(","));
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_are_written_as_python_repr() {
        for (x, py) in [
            (1.0, "1.0"),
            (0.25, "0.25"),
            (1e-5, "1e-05"),
            (0.0001, "0.0001"),
            (123456.789, "123456.789"),
            (1e16, "1e+16"),
            (0.8128015837782941, "0.8128015837782941"),
            (-2.5e-7, "-2.5e-07"),
            (0.0, "0.0"),
            (1234567890123456.0, "1234567890123456.0"),
        ] {
            assert_eq!(python_float(x), py, "{x}");
        }
    }

    #[test]
    fn average_row_means_the_valid_rows_and_valid_is_all() {
        let ok = |pdms: f64| scorer::PdmScore { nc: 1.0, dac: 1.0, ddc: 1.0, ep: 0.5, ttc: 1.0, comfort: 1.0, pdms };
        let rows = vec![
            Row { token: "a".into(), candidate: "p".into(), result: Ok(ok(1.0)) },
            Row { token: "b".into(), candidate: "p".into(), result: Ok(ok(0.5)) },
            Row::invalid("c", "p", crate::EvalError::scene("broken")),
        ];
        let csv = render_navsim_csv(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], NAVSIM_COLUMNS.join(","));
        assert_eq!(lines[1], "a,True,1.0,1.0,0.5,1.0,1.0,1.0,1.0");
        assert_eq!(lines[3], "c,False,,,,,,,");
        assert_eq!(lines[4], "average,False,1.0,1.0,0.5,1.0,1.0,1.0,0.75");
    }
}
