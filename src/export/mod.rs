//! Exports for the tools engineers use beside pneuhyd (docs/export.md):
//!
//! * [`fmu`] — an FMI 2.0 co-simulation FMU of a rig: the variable table shared with the
//!   FMU library (`fmu/`), `modelDescription.xml` generated from the parameter table, and
//!   the archive;
//! * [`library`] — the check that the binary packed into an FMU can be loaded;
//! * [`names`] — the rules a user-given name of an exported law must follow;
//! * [`machine`] — the `sequence` law's state machine as one description (constants and
//!   the cycle algorithm) that [`st`] (IEC 61131-3 Structured Text) and [`c`] (a
//!   header-only C file) render through one printer, [`syntax`].

pub mod c;
pub mod fmu;
pub mod library;
pub mod machine;
pub mod names;
pub mod st;
pub mod syntax;

use crate::error::InputError;
use crate::fit::FitOutcome;

/// The controller languages a `sequence` law is exported to (`export st`, `export c`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Language {
    /// IEC 61131-3 Structured Text, a function block ([`st`]).
    St,
    /// A header-only C99 file ([`c`]).
    C,
}

impl Language {
    /// The name of the block (ST) or the prefix of the identifiers (C) when none is given.
    pub fn default_name(self) -> &'static str {
        match self {
            Language::St => "FB_PneuhydLaw",
            Language::C => "pneuhyd_law",
        }
    }

    /// Why `name` cannot name the exported code of `machine` in this language (a reserved
    /// word, a clash with a constant, not an identifier), or `None` when it can.
    pub fn name_problem(self, name: &str, machine: &machine::Machine) -> Option<String> {
        match self {
            Language::St => names::st_name_problem(name, &machine.names()),
            Language::C => names::c_prefix_problem(name),
        }
    }

    /// The code of `machine` under `name` (checked with [`Language::name_problem`]).
    pub fn render(self, machine: &machine::Machine, name: &str) -> String {
        match self {
            Language::St => st::structured_text(machine, name),
            Language::C => c::header(machine, name),
        }
    }
}

/// The fitted rig of `fit` (read from `source`) as a rig TOML, with a header naming the
/// fit and its status: what `export rig` writes. Per-trace estimates (y0, sensor
/// offsets) belong to the traces and are left out.
pub fn fitted_rig_toml(source: &str, fit: &FitOutcome) -> Result<(String, usize), InputError> {
    let rig = crate::rig_file::rig_of_fit(fit)?;
    let text = format!(
        "# The fitted rig of {source} (status {}), written by pneuhyd {} export rig.\n# Per-trace estimates (y0, sensor offsets) belong to the traces and are not here.\n{}",
        crate::design::trust::verdict(fit),
        env!("CARGO_PKG_VERSION"),
        rig.to_toml()
    );
    Ok((text, rig.listed().len()))
}
