//! The binary of pneuhyd's rig FMU (FMI 2.0 co-simulation): every FMI 2.0 common and
//! co-simulation function as a `#[no_mangle] extern "C"` symbol, so that a loader that
//! resolves all of them (FMPy does) can load it. The simulation is the library's
//! [`Plant`]: each `fmi2DoStep` is one Rodas4 piece with the end stops as events, the
//! opening linear over the step when the master gives input derivatives
//! (`canInterpolateInputs`) and held otherwise.
//!
//! Variables and value references are those of [`pneuhyd::export::fmu`], which also
//! writes `modelDescription.xml`; the rig and start come from `resources/model.toml`.
//! FMU states can be got, set and freed (a copy of the instance); serialising them and
//! directional derivatives are not supported: those calls return `fmi2Error` and say so
//! through the logger.

mod c_api;
mod instance;

pub use c_api::*;
