//! FIT.json: writing it atomically and deterministically, and reading back numbers that
//! JSON cannot hold.
//!
//! JSON has no infinity or NaN; `serde_json` writes them as `null` (an unidentifiable
//! parameter has an infinite standard error, a fit without residual degrees of freedom no
//! interval). The `nullable` deserializers read `null` back as NaN, so that a FIT.json
//! always round-trips into [`super::outcome::FitOutcome`].
//!
//! Reading checks what the numbers must be, not only their types (`plan` and `design`
//! build a covariance from them): the correlation matrix square over its names,
//! symmetric, within [−1, 1] with a unit diagonal and positive semidefinite (up to
//! rounding); the residual variance and every standard error not negative. A `null`
//! (NaN) entry is allowed: that is how an unidentifiable parameter is written.
//!
//! Determinism: every map is a `BTreeMap` (sorted keys), `serde_json::Value` objects are
//! sorted too, floats are written by the shortest round-trip algorithm, and nothing
//! time- or thread-dependent is recorded. The same inputs give the same bytes.

use super::outcome::FitOutcome;
use crate::error::InputError;
use std::path::Path;

/// Writes FIT.json (pretty-printed, trailing newline) atomically: temporary file in the
/// same directory, then rename, so no partial file is ever visible.
pub fn write_fit_json(path: &Path, out: &FitOutcome) -> Result<(), InputError> {
    let mut text = to_json_string(out)?;
    text.push('\n');
    crate::trace::write_atomic(path, text.as_bytes())
}

/// The pretty JSON text of a fit outcome (what [`write_fit_json`] writes, without the
/// final newline).
pub fn to_json_string(out: &FitOutcome) -> Result<String, InputError> {
    serde_json::to_string_pretty(out)
        .map_err(|e| InputError::new(format!("cannot serialise the fit result: {e}")))
}

/// Reads a FIT.json (the one typed reader of the format: `fit`, `design --robust` and
/// the batch all go through it). Missing fields take their defaults (see
/// [`super::outcome`]); a malformed file is an error naming the file.
pub fn read_fit_json(path: &Path) -> Result<FitOutcome, InputError> {
    let text = crate::input_file::read_text(path).map_err(|e| {
        InputError::for_file(path.display().to_string(), format!("cannot read: {e}"))
    })?;
    parse_fit_json(&text).map_err(|e| e.in_file(path))
}

/// Parses FIT.json text; see [`read_fit_json`].
pub fn parse_fit_json(text: &str) -> Result<FitOutcome, InputError> {
    let fit: FitOutcome = serde_json::from_str(text).map_err(|e| {
        InputError::new(format!(
            "not a FIT.json (malformed JSON or a field of the wrong type): {}",
            crate::params::one_line(&e.to_string())
        ))
    })?;
    check_numbers(&fit)?;
    Ok(fit)
}

/// Slack for rounding in the checks of [`check_numbers`]: a correlation written from a
/// computed covariance is symmetric and within [−1, 1] to about 1e-15.
const ROUNDING: f64 = 1e-9;

/// The checks of the module docs; an error names the field.
fn check_numbers(fit: &FitOutcome) -> Result<(), InputError> {
    let bad = |key: &str, why: String| {
        Err(InputError::new(format!("FIT.json: '{key}' {why}")).with_key(key))
    };
    if fit.residual_variance.is_finite() && fit.residual_variance <= 0.0 {
        return bad(
            "residual_variance",
            format!(
                "= {} must be > 0 (a weighted mean square)",
                fit.residual_variance
            ),
        );
    }
    for (name, p) in &fit.params {
        if p.stderr.is_finite() && p.stderr < 0.0 {
            return bad("stderr", format!("of '{name}' = {} must be >= 0", p.stderr));
        }
    }
    let c = &fit.correlation;
    let n = c.names.len();
    if c.matrix.len() != n || c.matrix.iter().any(|r| r.len() != n) {
        return bad(
            "correlation",
            format!("must be a {n} x {n} matrix over its {n} names"),
        );
    }
    let m = &c.matrix;
    for (i, row) in m.iter().enumerate() {
        for (j, &a) in row.iter().enumerate() {
            if a.is_nan() {
                continue;
            }
            let b = m[j][i];
            let at = || format!("[{}][{}]", c.names[i], c.names[j]);
            if a.abs() > 1.0 + ROUNDING {
                return bad(
                    "correlation",
                    format!("{} = {a} lies outside [-1, 1]", at()),
                );
            }
            if i == j && (a - 1.0).abs() > ROUNDING {
                return bad(
                    "correlation",
                    format!("{} = {a}: a diagonal entry must be 1", at()),
                );
            }
            if b.is_nan() || (a - b).abs() > ROUNDING {
                return bad(
                    "correlation",
                    format!(
                        "{} = {a} but its mirror is {b}: the matrix is not symmetric",
                        at()
                    ),
                );
            }
        }
    }
    // Positive semidefinite over the parameters whose row has no null entry.
    let keep: Vec<usize> = (0..n)
        .filter(|&i| m[i].iter().all(|x| !x.is_nan()))
        .collect();
    if !keep.is_empty() {
        let sub = nalgebra::DMatrix::from_fn(keep.len(), keep.len(), |a, b| m[keep[a]][keep[b]]);
        let low = sub.symmetric_eigenvalues().min();
        if low < -1e-6 {
            return bad(
                "correlation",
                format!(
                    "is not positive semidefinite (an eigenvalue of {low:.3e}): no covariance \
                     has these correlations"
                ),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_hand_written_fit_reads_with_defaults() {
        let f = parse_fit_json(
            r#"{"params": {"c_eta": {"value": 250.0, "ci95": [200, 300]}}, "correlation": null}"#,
        )
        .unwrap();
        let p = &f.params["c_eta"];
        assert_eq!(p.value, 250.0);
        assert!(p.stderr.is_nan() && p.start.is_nan());
        assert_eq!(p.ci95, [200.0, 300.0]);
        assert!(f.correlation.names.is_empty());
        assert!(f.residual_variance.is_nan() && !f.converged);
    }

    #[test]
    fn a_written_fit_reads_back_equal() {
        let mut f = FitOutcome::default();
        f.params.insert(
            "e_oil".into(),
            crate::fit::ParamEstimate {
                value: 7e8,
                stderr: f64::INFINITY,
                ..Default::default()
            },
        );
        f.cost = 12.5;
        let back = parse_fit_json(&to_json_string(&f).unwrap()).unwrap();
        assert_eq!(back.cost, 12.5);
        assert_eq!(back.params["e_oil"].value, 7e8);
        // JSON has no infinity: it is written as null and read back as NaN.
        assert!(back.params["e_oil"].stderr.is_nan());
    }

    #[test]
    fn impossible_numbers_are_an_error_naming_the_field() {
        let with = |corr: &str, extra: &str| {
            parse_fit_json(&format!(
                r#"{{"params": {{"a": {{"value": 1}}, "b": {{"value": 2}}}}, "correlation": {{"names": ["a", "b"], "matrix": {corr}}}{extra}}}"#
            ))
        };
        assert!(with("[[1, 0.5], [0.5, 1]]", r#", "residual_variance": 1.2"#).is_ok());
        assert!(
            with("[[1, null], [null, null]]", "").is_ok(),
            "nulls are allowed"
        );
        for (corr, extra, why) in [
            ("[[1, 1.5], [1.5, 1]]", "", "outside [-1, 1]"),
            ("[[1, 0.5], [-0.5, 1]]", "", "symmetric"),
            ("[[2, 0], [0, 1]]", "", "outside [-1, 1]"),
            ("[[0.5, 0], [0, 1]]", "", "diagonal"),
            ("[[1, 0.5]]", "", "2 x 2"),
            (
                "[[1, 0.5], [0.5, 1]]",
                r#", "residual_variance": -1"#,
                "must be > 0",
            ),
        ] {
            let e = with(corr, extra).unwrap_err();
            assert!(e.to_string().contains(why), "{corr} {extra}: {e}");
        }
        // Three parameters pairwise correlated -0.9: each entry possible, together not.
        let e = parse_fit_json(
            r#"{"correlation": {"names": ["a", "b", "c"], "matrix": [[1, -0.9, -0.9], [-0.9, 1, -0.9], [-0.9, -0.9, 1]]}}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("positive semidefinite"), "{e}");
        let e = parse_fit_json(r#"{"params": {"a": {"value": 1, "stderr": -2}}}"#).unwrap_err();
        assert_eq!(e.key(), Some("stderr"), "{e}");
    }

    #[test]
    fn wrong_types_are_an_error() {
        let e = parse_fit_json(r#"{"params": {"c_eta": {"value": "abc"}}}"#).unwrap_err();
        assert!(e.to_string().starts_with("not a FIT.json"), "{e}");
    }
}
