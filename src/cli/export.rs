//! `pneuhyd export`: the rig and the designed laws for other tools (docs/export.md).
//!
//! * `export fmu` — an FMI 2.0 co-simulation FMU of a rig (file or FIT.json);
//! * `export st` / `export c` — a designed `sequence` law as an IEC 61131-3 function block
//!   or a header-only C file, both rendered from [`crate::export::machine`];
//! * `export rig` — the fitted rig of a FIT.json as a rig TOML.
//!
//! Every output is checked against the inputs before any work (an output never replaces
//! an input, through a link or another name: [`super::outputs::check_files`]), then
//! rendered in memory and written through a temporary file and a rename.

use super::outputs;
use super::{CmdResult, RigArgs};
use crate::error::InputError;
use crate::experiment::Experiment;
use crate::export::fmu::fmu_archive;
use crate::export::library::read_fmu_binary;
use crate::export::machine::Machine;
use crate::export::Language;
use crate::model::Chambers;
use crate::params::Rig;
use crate::simulate::Start;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

/// Export a rig or a designed law for other tools (docs/export.md).
#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(subcommand)]
    what: ExportCommand,
}

#[derive(Debug, Subcommand)]
enum ExportCommand {
    /// An FMI 2.0 co-simulation FMU of a rig (inputs u, valve; outputs y, v, p_h1,
    /// p_h2, p_p1, p_p2; every rig parameter, y0 and chambers as parameters).
    Fmu(FmuArgs),
    /// A designed `sequence` law as an IEC 61131-3 Structured Text function block
    /// (inputs t, y, enable; output u_cmd; docs/export.md).
    St(LawArgs),
    /// The same state machine as a header-only C file (`<prefix>_cycle(state, t, y,
    /// enable)` returns the command; docs/export.md).
    C(LawArgs),
    /// A fitted rig as a rig TOML file (every parameter; for `--rig` anywhere, a
    /// simulator, a colleague; docs/export.md).
    Rig(RigExportArgs),
}

#[derive(Debug, Args)]
struct RigExportArgs {
    /// The fit: a FIT.json of `pneuhyd fit` or `pneuhyd calibrate`.
    #[arg(long, value_name = "FIT.json")]
    fit: PathBuf,
    /// Output rig file (TOML, every rig parameter of docs/model.md); written atomically.
    #[arg(long, value_name = "RIG.toml")]
    out: PathBuf,
}

#[derive(Debug, Args)]
#[command(
    long_about = "Write a designed `sequence` law (DESIGN.toml of `pneuhyd design`, or \
any experiment file with a sequence law) as controller code: `export st` an IEC 61131-3 \
Structured Text function block, `export c` a header-only C99 file. Both are printed from \
one description of the law's state machine, so they run the same algorithm.\n\n\
Call the block once per controller cycle with t (seconds since the motion started), y \
(position reading, m) and enable; it returns the throttle command u_cmd (relative opening \
0-1). Each step fires when its trigger is due (at_t <= t, or the position past at_y in the \
direction of the run's valve) and ramps from the opening of that instant to its u over its \
ramp; several due steps fire in one cycle, in order. enable = FALSE closes the throttle and \
re-arms the first step. The steps, triggers, ramps and t_c are constants of the code. See \
docs/export.md."
)]
struct LawArgs {
    /// The law: an experiment file whose [law] is a sequence (DESIGN.toml).
    #[arg(value_name = "DESIGN.toml")]
    design: PathBuf,
    /// Output file (LAW.st or law.h); written atomically.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Name of the function block (ST) or prefix of every C identifier (C); default
    /// FB_PneuhydLaw (ST), pneuhyd_law (C).
    #[arg(long, value_name = "IDENT")]
    name: Option<String>,
}

#[derive(Debug, Args)]
#[command(
    long_about = "Write an FMI 2.0 co-simulation FMU of a rig, for Simulink, \
OpenModelica, Dymola, FMPy and any other FMI importer (Linux x86-64 binary).\n\n\
Inputs: u (relative throttle opening 0-1; an importer that gives input derivatives gets \
it interpolated linearly within each step, otherwise held) and valve (1 or -1). Outputs: \
y, v, p_h1, p_h2, p_p1, p_p2 (SI, pressures absolute). Parameters: every rig parameter with \
its unit (defaults: the rig given here), and the start y0 and chambers, named as in an \
experiment file. Each communication step is integrated by pneuhyd's Rodas4 with the end \
stops as events.\n\n\
The binary inside is the workspace's pneuhyd-fmu library: build it with \
`cargo build --release -p pneuhyd-fmu` (it lands next to the pneuhyd executable, where \
this command looks for it) or give --library. See docs/export.md."
)]
struct FmuArgs {
    /// The rig: a FIT.json of `pneuhyd fit` or `pneuhyd calibrate` (its fitted rig; the
    /// rig options below then apply on top of it).
    #[arg(long, value_name = "FIT.json")]
    fit: Option<PathBuf>,
    /// Output FMU file.
    #[arg(long, value_name = "RIG.fmu")]
    out: PathBuf,
    /// Default initial position of the FMU's parameter y0: m, or with a unit (`20mm`).
    #[arg(long, default_value_t = 0.02, value_parser = super::units::length)]
    y0: f64,
    /// Default directional valve, 1 (extend) or -1 (retract).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    valve: i8,
    /// Default start of the chambers: settled, reversed or exhausted.
    #[arg(long, default_value = "settled")]
    chambers: String,
    /// The compiled FMU library (libpneuhyd_fmu.so); default: next to this executable.
    #[arg(long, value_name = "FILE.so")]
    library: Option<PathBuf>,
    #[command(flatten)]
    rig: RigArgs,
}

pub fn run(a: ExportArgs) -> CmdResult {
    match a.what {
        ExportCommand::Fmu(f) => run_fmu(f),
        ExportCommand::St(l) => run_law(l, Language::St),
        ExportCommand::C(l) => run_law(l, Language::C),
        ExportCommand::Rig(r) => run_rig(r),
    }
}

/// `export rig`: the fitted rig of a FIT.json as TOML, headed by where it came from and
/// the fit's status (a comment, so the file reads back as the same rig).
fn run_rig(a: RigExportArgs) -> CmdResult {
    outputs::check_out(&[&a.fit], &a.out)?;
    let fit = crate::fit::read_fit_json(&a.fit)?;
    let (text, n) = crate::export::fitted_rig_toml(&a.fit.display().to_string(), &fit)
        .map_err(|e| e.in_file(&a.fit))?;
    crate::calibrate::io::write_atomic(&a.out, text.as_bytes())?;
    say!(
        "wrote {} (the fitted rig of {}, {n} parameters)",
        a.out.display(),
        a.fit.display(),
    );
    Ok(0)
}

fn run_law(a: LawArgs, lang: Language) -> CmdResult {
    outputs::check_out(&[&a.design], &a.out)?;
    let exp = Experiment::from_file(&a.design)?;
    let source = a.design.display().to_string();
    let machine = Machine::from_experiment(&exp, &source).map_err(|e| e.in_file(&a.design))?;
    let name = a
        .name
        .clone()
        .unwrap_or_else(|| lang.default_name().to_string());
    if let Some(why) = lang.name_problem(&name, &machine) {
        return Err(InputError::new(format!("--name '{name}': {why}")).into());
    }
    let text = lang.render(&machine, &name);
    crate::calibrate::io::write_atomic(&a.out, text.as_bytes())?;
    say!(
        "wrote {} ({} steps, from {source})",
        a.out.display(),
        match &exp.law {
            crate::law::Law::Sequence { steps, .. } => steps.len(),
            _ => 0,
        }
    );
    Ok(0)
}

/// The rig of `--fit` (then `--rig`/`--set` on top) or of the rig options alone.
fn load_rig(fit: Option<&Path>, rig: &RigArgs) -> Result<(Rig, String), InputError> {
    let Some(path) = fit else {
        let source = rig
            .rig
            .as_ref()
            .map_or("the reference rig".to_string(), |p| p.display().to_string());
        return Ok((rig.load()?, source));
    };
    let out = crate::fit::read_fit_json(path)?;
    let base = match &rig.rig {
        Some(p) => crate::rig_file::load(p)?,
        None => Rig::reference(),
    };
    let mut r = crate::rig_file::fitted_on(base, &out).map_err(|e| e.in_file(path))?;
    r.apply_overrides(&rig.set)?;
    Ok((r, path.display().to_string()))
}

fn library_path(given: Option<&Path>) -> Result<PathBuf, InputError> {
    if let Some(p) = given {
        return Ok(p.to_path_buf());
    }
    let exe = std::env::current_exe()
        .map_err(|e| InputError::new(format!("--library: cannot locate this executable: {e}")))?;
    let p = exe.with_file_name("libpneuhyd_fmu.so");
    if p.is_file() {
        Ok(p)
    } else {
        Err(InputError::new(format!(
            "--library: {} not found: build the FMU library with `cargo build --release -p pneuhyd-fmu` or give --library FILE.so",
            p.display()
        )))
    }
}

fn run_fmu(a: FmuArgs) -> CmdResult {
    let lib_path = library_path(a.library.as_deref())?;
    let mut inputs: Vec<&Path> = a.fit.iter().map(PathBuf::as_path).collect();
    inputs.extend(a.rig.rig.as_deref());
    inputs.push(&lib_path);
    outputs::check_out(&inputs, &a.out)?;
    let (rig, source) = load_rig(a.fit.as_deref(), &a.rig)?;
    rig.validate()?;
    if a.valve != 1 && a.valve != -1 {
        return Err(InputError::new(format!("--valve {}: must be 1 or -1", a.valve)).into());
    }
    if !(a.y0 >= 0.0 && a.y0 <= rig.stroke) {
        return Err(InputError::new(format!(
            "--y0 {}: lies outside the stroke [0, {}]{}",
            a.y0,
            rig.stroke,
            super::units::millimetres_hint(a.y0, rig.stroke)
        ))
        .into());
    }
    let chambers = Chambers::from_name(&a.chambers).ok_or_else(|| {
        InputError::new(format!(
            "--chambers '{}': not a start of the chambers ({})",
            a.chambers,
            Chambers::ALL.map(Chambers::name).join(", ")
        ))
    })?;
    let library = read_fmu_binary(&lib_path, "--library")?;
    let start = Start::new(a.y0, a.valve).with_chambers(chambers);
    let bytes = fmu_archive(&rig, start, &source, &library)?;
    crate::calibrate::io::write_atomic(&a.out, &bytes)?;
    say!(
        "wrote {} (FMI 2.0 co-simulation, rig from {source}, {} bytes)",
        a.out.display(),
        bytes.len()
    );
    Ok(0)
}
