//! Exports for the tools engineers use beside pneuhyd (issue 14):
//!
//! * [`fmu`] — an FMI 2.0 co-simulation FMU of a rig: the variable table shared with the
//!   FMU library (`fmu/`), `modelDescription.xml` generated from the parameter table, and
//!   the archive;
//! * [`machine`] — the `sequence` law's state machine as one description (constants and
//!   the cycle algorithm) that [`st`] (IEC 61131-3 Structured Text) and [`c`] (a
//!   header-only C file) render through one printer, [`syntax`].

pub mod c;
pub mod fmu;
pub mod machine;
pub mod st;
pub mod syntax;
