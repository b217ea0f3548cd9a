//! The fit settings on the command line: `fit` and `calibrate` flatten the library's
//! [`FitSettingsPatch`] (its fields are their fit flags), and this module holds the one
//! table from a settings name (the library's [`SettingsError::field`]) to its flag.

use crate::error::InputError;
use crate::fit::{FitSettings, FitSettingsPatch, SettingsError};
use clap::Args;

/// Settings whose flag is not the patch field of the same name: the setting
/// `sensor_offsets` is the switch `--absolute-pressures` (its negation), the metadata
/// overrides and the start rig, which live outside the fit settings, and the options of
/// the trace readers (`delimiter`, ..., which the trace module's messages name) and the
/// switch past the checks before a fit. Every one is a flag of both `fit` and `calibrate`.
const OTHER_FLAGS: [(&str, &str); 14] = [
    ("sensor_offsets", "--absolute-pressures"),
    ("set", "--set"),
    ("valve", "--valve"),
    ("chambers", "--chambers"),
    ("rig_name", "--rig-name"),
    ("meta", "--meta"),
    ("map", "--map"),
    ("format", "--format"),
    ("delimiter", "--delimiter"),
    ("decimal_comma", "--decimal-comma"),
    ("skip_lines", "--skip-lines"),
    ("comment", "--comment"),
    ("columns", "--columns"),
    ("no_checks", "--no-checks"),
];

/// Every setting name with its flag: the fields of [`FitSettingsPatch`] (read from its
/// `clap::Args` derive) and [`OTHER_FLAGS`].
pub fn flag_table() -> Vec<(String, String)> {
    let cmd = FitSettingsPatch::augment_args(clap::Command::new("fit"));
    let mut t: Vec<(String, String)> = cmd
        .get_arguments()
        .filter_map(|a| Some((a.get_id().to_string(), format!("--{}", a.get_long()?))))
        .collect();
    t.extend(OTHER_FLAGS.map(|(s, f)| (s.to_string(), f.to_string())));
    t
}

/// The flag of a setting (`max_iters` → `--max-iters`, `sensor_offsets` →
/// `--absolute-pressures`); a name outside the table as `--name`.
pub fn flag_of(field: &str) -> String {
    flag_table()
        .into_iter()
        .find(|(s, _)| s == field)
        .map(|(_, f)| f)
        .unwrap_or_else(|| format!("--{}", field.replace('_', "-")))
}

/// The job-file key of a setting, which is also its Python keyword (`max_iters`,
/// `sensor_offsets` → `absolute_pressures`): its flag without the dashes. The binary
/// only tests it; the Python package, which compiles this file in, spells by it.
#[cfg_attr(not(test), allow(dead_code))]
pub fn keyword_of(field: &str) -> String {
    flag_of(field).trim_start_matches("--").replace('-', "_")
}

/// A library message with every setting it names in backquotes (`` `free` ``, the
/// library's way of naming a setting) spelled as this front end spells it
/// ([`super::spell_setting`]: the command line as its flag, Python as its keyword).
/// `other` are names to look for besides the fit settings ([`flag_table`]), each with
/// its spelling.
pub fn spell(text: &str, other: &[(String, String)]) -> String {
    // The table's spellings, made once: every line a front end prints comes through here.
    static FIT: std::sync::OnceLock<Vec<(String, String)>> = std::sync::OnceLock::new();
    let fit = FIT.get_or_init(|| {
        flag_table()
            .into_iter()
            .map(|(field, _)| (field.clone(), super::spell_setting(&field)))
            .collect()
    });
    let mut out = text.to_string();
    for (field, spelled) in fit.iter().chain(other) {
        let quoted = format!("`{field}`");
        if out.contains(&quoted) {
            out = out.replace(&quoted, spelled);
        }
    }
    out
}

/// The command-line arguments that carry out a hint of a fit's warning (placeholder
/// bounds for a widening): a command line is the CLI's, so this is here, built from the
/// hint's setting and the one table, not in the library.
#[cfg_attr(not(test), allow(dead_code))]
pub fn hint_args(hint: &crate::fit::Hint) -> Vec<String> {
    let flag = flag_of(hint.setting());
    let p = hint.parameter();
    match hint {
        crate::fit::Hint::WidenBounds { .. } => vec![flag, format!("{p}=1:2")],
        crate::fit::Hint::Free { .. } => vec![flag, p.to_string()],
    }
}

/// A settings error as this front end says it: the field and any other setting the
/// explanation names in backquotes (`` `free` ``) spelled by [`spell`].
pub fn settings_error(e: SettingsError) -> InputError {
    InputError::new(format!(
        "{}{}: {}",
        super::spell_setting(e.field),
        e.value.map(|v| format!(" {v}")).unwrap_or_default(),
        spell(&e.why, &[])
    ))
}

/// [`FitSettings::build`] with its error said as the command line says it.
pub fn build(
    base: &FitSettings,
    job: &FitSettingsPatch,
    flags: &FitSettingsPatch,
) -> Result<FitSettings, InputError> {
    FitSettings::build(base, job, flags).map_err(settings_error)
}

/// The `--fail-on` gates of the flags over the job's.
pub fn gates(
    job: &FitSettingsPatch,
    flags: &FitSettingsPatch,
) -> Result<Vec<crate::fit::Gate>, InputError> {
    flags.over(job).gates().map_err(settings_error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::SelectMode;
    use clap::Parser;

    #[derive(Parser)]
    struct Cmd {
        #[command(flatten)]
        fit: FitSettingsPatch,
    }

    fn settings(args: &[&str], job: &FitSettingsPatch) -> Result<FitSettings, InputError> {
        let cmd = Cmd::try_parse_from(std::iter::once("x").chain(args.iter().copied())).unwrap();
        let base = FitSettings {
            free: vec!["c_eta".into()],
            ..FitSettings::default()
        };
        build(&base, job, &cmd.fit)
    }

    #[test]
    fn select_mode_comes_from_the_flag_then_the_job_then_the_default() {
        let none = FitSettingsPatch::default();
        assert_eq!(
            settings(&[], &none).unwrap().select_mode,
            SelectMode::Screen
        );
        let job = FitSettingsPatch {
            select_mode: Some(SelectMode::Full),
            ..FitSettingsPatch::default()
        };
        assert_eq!(settings(&[], &job).unwrap().select_mode, SelectMode::Full);
        assert_eq!(
            settings(&["--select-mode", "screen"], &job)
                .unwrap()
                .select_mode,
            SelectMode::Screen
        );
        assert!(Cmd::try_parse_from(["x", "--select-mode", "sideways"]).is_err());
        let e = toml::from_str::<FitSettingsPatch>("select_mode = \"sideways\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sideways") && e.contains("screen"), "{e}");
    }

    #[test]
    fn errors_name_the_flag_and_switches_come_from_either_side() {
        let none = FitSettingsPatch::default();
        let e = settings(&["--multistart", "5000"], &none).unwrap_err();
        // Spelled by the front end this file is compiled into (a flag here, a keyword in
        // the Python crate).
        let says = |e: InputError, name: &str, rest: &str| {
            let head = format!("{}{rest}", super::super::spell_setting(name));
            assert!(e.to_string().starts_with(&head), "{e} (expected {head})");
        };
        says(e, "multistart", " 5000: at most 1000");
        let e = settings(&["--weight", "a.csv=0"], &none).unwrap_err();
        says(e, "weight", " a.csv=0:");
        let e = settings(&["--exclude-trace", "[a"], &none).unwrap_err();
        says(e, "exclude_trace", " [a:");
        let e = settings(&["--fail-on", "sideways"], &none).unwrap_err();
        says(e, "fail_on", ": unknown 'sideways'");
        assert!(!settings(&[], &none).unwrap().sensor_offsets.eq(&false));
        assert!(
            !settings(&["--absolute-pressures"], &none)
                .unwrap()
                .sensor_offsets
        );
        let job = FitSettingsPatch {
            absolute_pressures: Some(true),
            ..FitSettingsPatch::default()
        };
        assert!(!settings(&[], &job).unwrap().sensor_offsets);
    }
}
