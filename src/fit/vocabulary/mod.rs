//! The fit's vocabulary, below every stage: the settings (what to fit, checked once), the
//! effects structure selection may add, the records each stage fills (and how their NaNs
//! read from JSON), and
//! the verdicts (warning kinds, gates, hints) that every stage speaks.

pub mod effects;
pub mod nullable;
pub mod records;
pub mod settings;
pub mod verdict;
