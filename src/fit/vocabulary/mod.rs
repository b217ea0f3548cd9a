//! The fit's vocabulary, below every stage: the settings (what to fit, checked once), the
//! verdicts (warning kinds, gates, hints) every stage speaks, the effects structure
//! selection may add, and the records each stage fills (with how their NaNs read back
//! from JSON).

pub mod diagnosis;
pub mod effects;
pub mod nullable;
pub mod records;
pub mod settings;
pub mod verdict;
