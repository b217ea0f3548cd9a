//! # pneuhyd
//!
//! Simulation, identification and throttle-law design for a pneumo-hydraulic positioning
//! actuator: a pneumatic cylinder drives the load; a double-rod hydraulic cylinder whose
//! chambers are joined through a proportional throttle sets its speed and locks it.
//!
//! The model is the physically consistent form of the seed paper's equations, fixed in
//! `SPEC.md` §1: [`model`] holds the equations, [`law`] the throttle laws, [`integrator`]
//! the Rosenbrock solver with exact events, and [`simulate`] the driver that couples them.
//! [`synth`] emulates a measuring rig on top of them (noise, quantisation, spool lag,
//! entrained air, sensor delay) for the synthetic datasets of `datasets/`.

pub mod calibrate;
pub mod cli;
pub mod design;
pub mod error;
pub mod experiment;
pub mod fit;
pub mod integrator;
pub mod law;
pub mod model;
pub mod params;
pub mod plot;
pub mod random;
pub mod record;
pub mod scenarios;
pub mod simulate;
pub mod spool;
pub mod synth;
pub mod trace;
