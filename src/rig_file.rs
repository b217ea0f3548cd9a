//! A rig read from the file a user names with `--rig`: a rig TOML (docs/model.md), or a
//! FIT.json of `fit` or `calibrate`, whose fitted rig it then is.
//!
//! A fitted rig is a rig: the values FIT.json's `rig` lists (every parameter of the
//! table, the fitted effects among them) on the reference rig. What a fit estimates per
//! trace (the start `y0`, sensor offsets, the command phase) belongs to its traces, not
//! to the rig, and is not taken. The two formats are told apart by their text, not by the
//! file's name: a JSON object starts with `{`, which no TOML document can.

use crate::error::InputError;
use crate::fit::FitOutcome;
use crate::params::Rig;
use std::path::Path;

/// Whether `text` is JSON (a FIT.json) rather than TOML.
fn is_json(text: &str) -> bool {
    text.trim_start().starts_with('{')
}

/// `base` with the values of a fit's `rig` table set on it (every parameter the fit
/// lists, its effects among them): the one place a fitted rig is laid over another
/// (`export fmu --fit`, `design --robust`, [`rig_of_fit`]). Not validated: callers set
/// their own overrides first.
pub fn fitted_on(base: Rig, fit: &FitOutcome) -> Result<Rig, InputError> {
    fit.laid_over(base)
}

/// The rig of a fit: the reference rig with the fitted rig's values (its `rig` table; a
/// hand-written file with only `params` gives their values), validated.
pub fn rig_of_fit(fit: &FitOutcome) -> Result<Rig, InputError> {
    let rig = if fit.rig.is_empty() {
        let mut rig = Rig::reference();
        for (name, p) in &fit.params {
            rig.set(name, p.value).map_err(|e| e.context("params"))?;
        }
        rig
    } else {
        fitted_on(Rig::reference(), fit).map_err(|e| e.context("rig"))?
    };
    rig.validate()?;
    Ok(rig)
}

/// The rig of a FIT.json's text ([`rig_of_fit`]).
pub fn rig_of_fit_text(text: &str) -> Result<Rig, InputError> {
    rig_of_fit(&crate::fit::json::parse_fit_json(text)?)
}

/// The rig of `path`: a rig TOML or a FIT.json (see the module docs).
pub fn load(path: &Path) -> Result<Rig, InputError> {
    let text = crate::input_file::read_input(path, "rig file")?;
    if is_json(&text) {
        rig_of_fit_text(&text).map_err(|e| e.in_file(path))
    } else {
        Rig::from_toml_str(&text).map_err(|e| e.in_file(path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fit_json_is_its_fitted_rig_and_a_toml_is_a_rig() {
        let dir = tempfile::tempdir().unwrap();
        let fit = dir.path().join("FIT.json");
        std::fs::write(
            &fit,
            r#"{"params": {"c_eta": {"value": 261.5, "stderr": 0.1}}, "rig": {"c_eta": 261.5, "spool_tau": 0.004}}"#,
        )
        .unwrap();
        let r = load(&fit).unwrap();
        assert_eq!((r.c_eta, r.spool_tau), (261.5, 0.004));
        assert_eq!(r.v_h0, Rig::reference().v_h0);
        let toml = dir.path().join("rig.txt");
        std::fs::write(&toml, r.to_toml()).unwrap();
        assert_eq!(load(&toml).unwrap(), r);
        std::fs::write(&fit, r#"{"params": {"c_eta": {"value": -1}}}"#).unwrap();
        let e = load(&fit).unwrap_err().to_string();
        assert!(
            e.starts_with(&fit.display().to_string()) && e.contains("c_eta"),
            "{e}"
        );
    }
}
