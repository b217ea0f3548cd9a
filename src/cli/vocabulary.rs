//! Tests of the command line's one vocabulary: `fit` and `calibrate` take the same fit
//! flags with the same defaults, every hint the tool prints parses on the command that
//! prints it, every settings field maps to a flag of both, and every `--help` points to
//! the project's docs (never to a contract outside the repo).

#[cfg(test)]
mod tests {
    use crate::cli::fit_flags::{flag_of, flag_table, hint_args, keyword_of, spell};
    use crate::fit::{FitSettings, Hint};
    use clap::CommandFactory;
    use std::collections::BTreeSet;

    fn command(name: &str) -> clap::Command {
        let mut cli = crate::cli::Cli::command();
        cli.build();
        cli.find_subcommand(name).expect(name).clone()
    }

    /// Long flags of a command, its aliases (visible or not) included.
    fn flags(cmd: &clap::Command) -> BTreeSet<String> {
        let mut out = BTreeSet::new();
        for a in cmd.get_arguments() {
            if let Some(l) = a.get_long() {
                out.insert(format!("--{l}"));
            }
            for al in a.get_all_aliases().unwrap_or_default() {
                out.insert(format!("--{al}"));
            }
        }
        out.insert("--help".into());
        out
    }

    /// Arguments that make each command parse, before the ones under test.
    fn base(cmd: &str) -> Vec<&'static str> {
        match cmd {
            "fit" => vec![
                "pneuhyd", "fit", "a.csv", "--free", "c_eta", "--out", "o.json",
            ],
            _ => vec!["pneuhyd", "calibrate", "dir", "--out", "out"],
        }
    }

    fn parses(cmd: &str, extra: &[String]) -> Result<(), String> {
        let mut args: Vec<String> = base(cmd).into_iter().map(String::from).collect();
        args.extend(extra.iter().cloned());
        crate::cli::Cli::command()
            .try_get_matches_from(&args)
            .map(|_| ())
            .map_err(|e| format!("{args:?}: {e}"))
    }

    #[test]
    fn fit_and_calibrate_share_the_fit_flags_and_their_help() {
        let (fit, cal) = (command("fit"), command("calibrate"));
        let shared = [
            "free",
            "bounds",
            "method",
            "multistart",
            "seed",
            "absolute-pressures",
            "profile",
            "noise",
            "rtol",
            "max-iters",
            "select",
            "select-mode",
            "fail-on",
            "map",
            "set",
            "rig",
            "job",
        ];
        for name in shared {
            let of = |c: &clap::Command| {
                c.get_arguments()
                    .find(|a| a.get_long() == Some(name))
                    .map(|a| {
                        (
                            a.get_value_delimiter(),
                            a.get_value_names().map(|v| v.to_vec()),
                            a.get_possible_values()
                                .iter()
                                .map(|p| p.get_name().to_string())
                                .collect::<Vec<_>>(),
                        )
                    })
            };
            let (f, c) = (of(&fit), of(&cal));
            assert!(
                f.is_some() && c.is_some(),
                "--{name}: fit {f:?}, calibrate {c:?}"
            );
            assert_eq!(f, c, "--{name} takes different values on fit and calibrate");
        }
        // The older spellings still parse (hidden aliases).
        for cmd in ["fit", "calibrate"] {
            parses(cmd, &["--bound".into(), "c_eta=1:2".into()]).unwrap();
            parses(cmd, &["--method".into(), "levenberg-marquardt".into()]).unwrap();
            parses(cmd, &["--profile".into(), "c_eta,e_oil".into()]).unwrap();
            parses(
                cmd,
                &[
                    "--profile".into(),
                    "c_eta".into(),
                    "--profile".into(),
                    "e_oil".into(),
                ],
            )
            .unwrap();
        }
    }

    #[test]
    fn every_command_that_takes_a_rig_takes_it_with_the_same_flags_and_help() {
        // `design` (and the other commands with a plant) share the rig flags with `fit`:
        // the same names, the same help, so `--rig`/`--set` mean one thing everywhere.
        let help = |cmd: &clap::Command, long: &str| {
            cmd.get_arguments()
                .find(|a| a.get_long() == Some(long))
                .and_then(|a| a.get_help())
                .map(|h| h.to_string())
                .unwrap_or_else(|| panic!("{}: no --{long}", cmd.get_name()))
        };
        let fit = command("fit");
        for name in ["design", "simulate", "synth", "plan", "calibrate"] {
            let cmd = command(name);
            for long in ["rig", "set"] {
                assert_eq!(help(&cmd, long), help(&fit, long), "{name} --{long}");
            }
        }
        // The directional valve takes the same values on design as in a trace's metadata.
        let design = command("design");
        let args = |v: &'static str| {
            vec![
                "pneuhyd",
                "design",
                "--y0",
                "0.02",
                "--y-op",
                "0.2",
                "--tol",
                "5e-5",
                "--t-c",
                "0.03",
                "--horizon",
                "3",
                "--out",
                "d.toml",
                "--valve",
                v,
            ]
        };
        for v in ["1", "-1"] {
            assert!(
                crate::cli::Cli::command()
                    .try_get_matches_from(args(v))
                    .is_ok(),
                "{v}"
            );
        }
        assert!(design
            .get_arguments()
            .any(|a| a.get_long() == Some("chambers")));
    }

    #[test]
    fn help_states_the_real_defaults_on_both() {
        let d = FitSettings::default();
        for cmd in ["fit", "calibrate"] {
            let help = command(cmd).render_long_help().to_string();
            let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
            for want in [
                format!("[default: {}]", d.method.name()),
                format!("[default: {}]", d.multistart),
                format!("[default: {:e}]", d.rtol),
                format!("[default: {}]", d.max_iters),
                format!("[default: {}]", d.seed),
                format!(
                    "[default: {}]",
                    crate::fit::Gate::DEFAULT
                        .map(crate::fit::Gate::name)
                        .join(",")
                ),
            ] {
                assert!(help.contains(&want), "{cmd} --help lacks {want}");
            }
        }
        let help = command("calibrate").render_long_help().to_string();
        let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(help.contains(&format!("[default: {}]", crate::calibrate::DEFAULT_FREE)));
        assert!(help.contains(&format!(
            "[default: {}]",
            crate::calibrate::input::default_patterns().join(" ")
        )));
    }

    #[test]
    fn every_hint_parses_on_the_commands_that_print_it() {
        for make in Hint::EXAMPLES {
            let hint = make();
            // The library names the setting; the command line says its flag.
            let text = spell(&hint.to_string(), &[]);
            let args = hint_args(&hint);
            assert!(
                text.contains(&args[0]),
                "hint '{text}' does not name {}",
                args[0]
            );
            assert!(!hint.to_string().contains("--"), "{hint}");
            for cmd in ["fit", "calibrate"] {
                parses(cmd, &args).unwrap_or_else(|e| panic!("hint '{text}': {e}"));
            }
        }
    }

    #[test]
    fn every_settings_field_is_a_flag_of_both() {
        let (fit, cal) = (flags(&command("fit")), flags(&command("calibrate")));
        for (field, flag) in flag_table() {
            assert!(fit.contains(&flag), "setting {field}: fit has no {flag}");
            if field != "rig_name" {
                assert!(
                    cal.contains(&flag),
                    "setting {field}: calibrate has no {flag}"
                );
            }
        }
    }

    #[test]
    fn a_setting_the_library_names_is_said_as_the_flag_of_the_running_command() {
        // The library names settings in backquotes; the command line says flags, the
        // fit settings' from their table and the running command's from its clap ids.
        assert_eq!(keyword_of("sensor_offsets"), "absolute_pressures");
        assert_eq!(keyword_of("max_iters"), "max_iters");
        let args: Vec<std::ffi::OsString> = ["pneuhyd", "design", "--tol", "0"]
            .iter()
            .map(Into::into)
            .collect();
        assert_eq!(
            crate::cli::spell_for("widen `tol` or `p_min`; add it to `free`", &args),
            "widen --tol or --p-min; add it to --free"
        );
        // A backquoted word that names no setting stays as it is.
        assert_eq!(
            crate::cli::spell_for("run `pneuhyd calibrate` again", &args),
            "run `pneuhyd calibrate` again"
        );
    }

    /// A patch with every field given (no `..`: a new setting must be added here, and
    /// then the test below checks it everywhere).
    fn full_patch() -> crate::fit::FitSettingsPatch {
        crate::fit::FitSettingsPatch {
            free: Some(vec!["c_eta".into(), "e_oil".into()]),
            bounds: Some(vec![("e_oil".into(), 1e8, 5e9)]),
            method: Some(crate::fit::Method::NelderMead),
            multistart: Some(3),
            seed: Some(7),
            absolute_pressures: Some(true),
            noise: Some(vec![("position".into(), 2e-6)]),
            select: Some(vec!["air".into(), "leak".into()]),
            select_mode: Some(crate::fit::SelectMode::Full),
            fail_on: Some(vec!["bound".into()]),
            rtol: Some(1e-6),
            max_iters: Some(50),
            profile: Some(vec!["c_eta".into()]),
            exclude_trace: Some(vec!["valve_*.csv".into()]),
            weight: Some(vec![("retract_*.csv".into(), 0.25)]),
            per_trace: Some(vec!["e_oil".into()]),
        }
    }

    /// The one-place property: every field of the settings patch is a flag of `fit` and
    /// `calibrate` (and the flags parse back to the patch), a key of a job file (read
    /// back to the same patch), a key of FIT.json's settings record and a flag of the
    /// report's reproduce command, without a list kept by hand anywhere.
    #[test]
    fn every_setting_is_a_flag_a_job_key_a_record_key_and_in_the_reproduce_command() {
        use crate::fit::{FitSettings, FitSettingsPatch, SettingsRecord};
        use clap::Parser;
        let full = full_patch();
        let keys = FitSettingsPatch::keys();
        let fields = serde_json::to_value(&full).unwrap();
        assert_eq!(
            fields.as_object().unwrap().len(),
            keys.len(),
            "every field given"
        );
        // Flags: on both commands, and the command line of the patch parses back to it.
        let (fit, cal) = (flags(&command("fit")), flags(&command("calibrate")));
        #[derive(Parser)]
        struct Cmd {
            #[command(flatten)]
            fit: FitSettingsPatch,
        }
        let line = full.command_line();
        let back = Cmd::try_parse_from(std::iter::once("x".to_string()).chain(line.clone()))
            .unwrap_or_else(|e| panic!("{line:?}: {e}"));
        assert_eq!(back.fit, full, "{line:?}");
        // A job file: every key written, read back to the same patch.
        let text = toml::to_string(&full).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("job.toml");
        std::fs::write(&p, &text).unwrap();
        let job: crate::cli::job::CalibrateJob = crate::cli::job::load(&p).unwrap();
        assert_eq!(job.fit, full, "{text}");
        // FIT.json's record and the batch's reproduce command, from the built settings.
        let base = FitSettings::default();
        let built = FitSettings::build(&base, &FitSettingsPatch::default(), &full).unwrap();
        let record = serde_json::to_value(SettingsRecord::of(&built)).unwrap();
        let reproduce = FitSettingsPatch::record(&built).command_line();
        // Recorded elsewhere in FIT.json (the `selection` table) or not a setting of the
        // fit's numbers (the exit status).
        let not_in_record = ["select", "select_mode", "fail_on"];
        for key in &keys {
            let flag = flag_of(key);
            assert!(
                fit.contains(&flag) && cal.contains(&flag),
                "{key}: {flag} missing"
            );
            assert!(line.contains(&flag), "{key}: {flag} not in {line:?}");
            assert!(
                text.lines()
                    .any(|l| l.starts_with(&format!("{key} ")) || l == format!("[{key}]")),
                "{key} not in the job file:\n{text}"
            );
            let in_record = match key.as_str() {
                "absolute_pressures" => record.get("sensor_offsets"),
                k => record.get(k),
            };
            assert_eq!(
                in_record.is_some(),
                !not_in_record.contains(&key.as_str()),
                "{key} in FIT.json's settings: {record}"
            );
            if key != "fail_on" {
                assert!(
                    reproduce.contains(&flag),
                    "{key}: {flag} not in the reproduce command {reproduce:?}"
                );
            }
        }
    }

    /// Every `--flag` a message of the library spells: fit's messages reach the user of
    /// `fit` and of `calibrate`, the batch's those of `calibrate` and `report`.
    #[test]
    fn flags_named_in_library_messages_exist_on_their_commands() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let (fit, cal, rep) = (
            flags(&command("fit")),
            flags(&command("calibrate")),
            flags(&command("report")),
        );
        let re = regex_lite_flags;
        // The files of a folder and of its sub-folders (the fit's stages).
        fn files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
            for entry in std::fs::read_dir(dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    files(&path, out);
                } else {
                    out.push(path);
                }
            }
        }
        for (dir, must) in [("fit", vec![&fit, &cal]), ("calibrate", vec![&cal])] {
            let mut paths = vec![];
            files(&root.join(dir), &mut paths);
            for path in paths {
                let text = std::fs::read_to_string(&path).unwrap();
                // Only the code, not the tests at the end of a file.
                let code = text.split("#[cfg(test)]").next().unwrap_or("");
                for flag in re(code) {
                    let ok = must.iter().all(|f| f.contains(&flag))
                        || (dir == "calibrate" && rep.contains(&flag));
                    assert!(
                        ok,
                        "{}: names {flag}, which a command printing it lacks",
                        path.display()
                    );
                }
            }
        }
    }

    /// The library's messages about traces, a fit's hints, scores, diagnosis and
    /// selection notes, and a design's drift and scenario messages name settings in
    /// backquotes, never as flags: the front end spells them (every line the CLI prints
    /// goes through `spell`), and the words name a setting the table knows.
    #[test]
    fn these_library_messages_name_settings_not_flags() {
        let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut paths: Vec<std::path::PathBuf> = [
            "fit/vocabulary/verdict.rs",
            "fit/vocabulary/diagnosis.rs",
            "fit/intervals/score.rs",
            "fit/selection/select.rs",
            "design/drift.rs",
            "design/admit.rs",
            "design/uncertainty.rs",
            "synth/mod.rs",
            "synth/fleet.rs",
            "plan/mod.rs",
            "plan/robust.rs",
        ]
        .iter()
        .map(|p| src.join(p))
        .collect();
        let mut stack = vec![src.join("trace")];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else if path.file_name().is_some_and(|n| n != "tests.rs") {
                    paths.push(path);
                }
            }
        }
        for path in paths {
            let text = std::fs::read_to_string(&path).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            // Doc comments may name the flags for the reader of the code.
            let code: String = code
                .lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n");
            let flags = regex_lite_flags(&code);
            assert!(flags.is_empty(), "{}: names {flags:?}", path.display());
        }
        // The settings these messages name are in the table, so the CLI says a flag.
        let table: BTreeSet<String> = flag_table().into_iter().map(|(s, _)| s).collect();
        for s in [
            "delimiter",
            "decimal_comma",
            "comment",
            "columns",
            "format",
            "map",
            "no_checks",
            "set",
            "valve",
            "select",
            "bounds",
            "free",
        ] {
            assert!(table.contains(s), "{s}");
            assert_eq!(
                spell(&format!("give `{s}`"), &[]),
                format!("give {}", flag_of(s))
            );
        }
        // The design's (`spread`, `no_drift`) are flags of the running command.
        let args: Vec<std::ffi::OsString> = ["pneuhyd", "design"].iter().map(Into::into).collect();
        assert_eq!(
            crate::cli::spell_for(
                "`spread` NAME=REL overrides one, `no_drift` turns it off",
                &args
            ),
            "--spread NAME=REL overrides one, --no-drift turns it off"
        );
    }

    /// `--name` tokens inside string literals (a light scan: between double quotes).
    fn regex_lite_flags(code: &str) -> BTreeSet<String> {
        let mut out = BTreeSet::new();
        for lit in code.split('"').skip(1).step_by(2) {
            let b = lit.as_bytes();
            let mut i = 0;
            while i + 2 < b.len() {
                if b[i] == b'-'
                    && b[i + 1] == b'-'
                    && b[i + 2].is_ascii_lowercase()
                    && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'-'))
                {
                    let mut j = i + 2;
                    while j < b.len()
                        && (b[j].is_ascii_lowercase() || b[j].is_ascii_digit() || b[j] == b'-')
                    {
                        j += 1;
                    }
                    out.insert(lit[i..j].trim_end_matches('-').to_string());
                    i = j;
                } else {
                    i += 1;
                }
            }
        }
        out
    }

    #[test]
    fn every_help_points_to_docs_and_never_to_spec() {
        let mut cli = crate::cli::Cli::command();
        cli.build();
        let mut stack: Vec<(String, clap::Command)> = vec![("pneuhyd".into(), cli)];
        let mut bad = vec![];
        while let Some((name, mut cmd)) = stack.pop() {
            let help = cmd.render_long_help().to_string();
            if help.contains(concat!("SP", "EC"))
                || help.contains("../shared")
                || !help.contains("docs/")
            {
                bad.push(name.clone());
            }
            for sub in cmd.get_subcommands() {
                if sub.get_name() != "help" {
                    stack.push((format!("{name} {}", sub.get_name()), sub.clone()));
                }
            }
        }
        assert!(
            bad.is_empty(),
            "--help names the outside contract or ../shared, or points to no docs/ page: {bad:?}"
        );
    }
}
