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
