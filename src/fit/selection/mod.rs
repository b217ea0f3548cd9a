//! Single fits ([`single`]) and the structure selection among the effects
//! (docs/effects.md) that runs them ([`select`]).

pub mod diagnose;
pub mod entry;
pub mod select;
pub mod single;
