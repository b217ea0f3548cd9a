//! The library's tables the Python package builds its enums from (`pneuhyd.Status`,
//! `pneuhyd.WarningKind`, in `pneuhyd/__init__.py`), so that a status or a warning kind
//! added to the library is one in Python without a second list.

use pneuhyd::fit::{Verdict, WarningKind};
use pyo3::prelude::*;

/// The statuses of a fit, best first (`Verdict::ALL`), as FIT.json writes them.
#[pyfunction]
pub fn statuses() -> Vec<&'static str> {
    Verdict::ALL.iter().map(|v| v.word()).collect()
}

/// The kinds of a fit's warnings with the status each implies on its own
/// (`WarningKind::verdict`): list of (kind, status).
#[pyfunction]
pub fn warning_kinds() -> Vec<(&'static str, &'static str)> {
    WarningKind::ALL
        .iter()
        .map(|k| (k.word(), k.verdict().word()))
        .collect()
}

/// The word of a kind.
pub fn kind_word(k: WarningKind) -> &'static str {
    k.word()
}

/// The status a kind (by its word) implies; an unknown word is `other`'s.
pub fn kind_verdict(word: &str) -> Verdict {
    WarningKind::ALL
        .iter()
        .find(|k| k.word() == word)
        .copied()
        .unwrap_or(WarningKind::Other)
        .verdict()
}
