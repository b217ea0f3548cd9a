//! Structure selection among the effects (docs/effects.md), on top of single fits.

pub mod select;
