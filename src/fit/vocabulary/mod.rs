//! The fit's vocabulary, below every stage: the settings (what to fit, checked once) and
//! the verdicts (warning kinds, gates, hints) that every stage speaks.

pub mod settings;
pub mod verdict;
