//! # pneuhyd
//!
//! Simulation, identification and throttle-law design for a pneumo-hydraulic positioning
//! actuator: a pneumatic cylinder drives the load; a double-rod hydraulic cylinder whose
//! chambers are joined through a proportional throttle sets its speed and locks it.
//!
//! The model is the physically consistent form of the seed paper's equations (the
//! corrections are listed in the README): [`model`] holds the equations, [`law`] the
//! throttle laws, [`integrator`] the Rosenbrock solver with exact events, and [`simulate`]
//! the driver that couples them. [`synth`] emulates a measuring rig on top of them (noise,
//! quantisation, spool lag, entrained air, sensor delay) for the synthetic datasets of
//! `datasets/`. [`fit`] identifies a rig from traces, [`design`] designs throttle laws,
//! [`calibrate`] fits whole batches. The command-line tool `pneuhyd` is a thin layer over
//! these; `docs/` in the repository describes the files and commands.
//!
//! ## Simulate a positioning run
//!
//! The paper's law on the reference rig: it opens to 0.75, creeps at 0.1 and closes in
//! 30 ms when the sensor reads 0.13 m, and overshoots a ±50 µm band by about 0.09 mm.
//!
//! ```
//! use pneuhyd::model::Y;
//! use pneuhyd::params::Rig;
//! use pneuhyd::scenarios::s2_law;
//! use pneuhyd::simulate::{sample_times, simulate, SimOptions, Start};
//!
//! let times = sample_times(3.0, 1000.0);
//! let run = simulate(&Rig::reference(), &s2_law(), Start::new(0.02, 1), &times,
//!                    &SimOptions::default())?;
//! let stop = run.t_stop.expect("the sensor stop fires");
//! assert!((stop - 2.419694442).abs() < 1e-6);
//! assert!((run.final_state[Y] - 0.130137321).abs() < 1e-6);
//! # Ok::<(), pneuhyd::error::SimError>(())
//! ```
//!
//! ## Read a trace and fit a parameter
//!
//! ```
//! use pneuhyd::fit::{fit, FitSettings};
//! use pneuhyd::params::Rig;
//! use pneuhyd::trace::{read_trace, ReadOptions};
//! use std::path::Path;
//!
//! let rig = Rig::from_toml_file(Path::new("datasets/rigs/A.toml"))?;
//! let trace = read_trace(Path::new("datasets/A/speed_u060.csv"), &ReadOptions::for_rig(&rig))?;
//! let mut start = rig;
//! start.c_eta = 200.0; // a wrong guess of the damping
//! let settings = FitSettings { free: vec!["c_eta".into()], ..FitSettings::default() };
//! let out = fit(&start, &[trace], &settings, None)?;
//! let c_eta = &out.params["c_eta"];
//! // The fit finds the rig's damping again, within its 95 % interval.
//! assert!(out.converged && c_eta.ci95[0] <= rig.c_eta && rig.c_eta <= c_eta.ci95[1]);
//! # Ok::<(), pneuhyd::error::Error>(())
//! ```
//!
//! ## Design a throttle law that stops within the band
//!
//! ```
//! use pneuhyd::design::{design, DesignRequest, Target, Uncertainty};
//! use pneuhyd::params::Rig;
//! use pneuhyd::simulate::Chambers;
//!
//! let target = Target { y0: 0.02, y_op: 0.13, tol: 5e-5, t_c: 0.03, horizon: 3.0, valve: 1,
//!                       chambers: Chambers::Settled };
//! let d = design(&Rig::reference(), &Uncertainty::None, &DesignRequest::new(target))?;
//! assert!(d.outcomes.iter().all(|o| o.passes()));
//! assert!(d.outcomes[0].metrics.final_error.abs() <= 5e-5);
//! # Ok::<(), pneuhyd::error::Error>(())
//! ```

// Shapes that repeat on purpose (a duplicate finder lists them as boilerplate; there is
// no logic in them to share): record structs that declare their fields one per line for
// serde and clap (FIT.json, job files, the flags), tables of constants, of parameters and
// of named values, `fn from_file`-style signatures, the `#[cfg(test)] mod tests`
// openings and the tests that state one case per block, and the `Stepper` signatures
// every stepper of `integrator` implements.

pub mod calibrate;
pub mod conic;
pub mod design;
pub mod error;
pub mod experiment;
pub mod export;
pub mod fit;
pub mod hash;
pub mod input_file;
pub mod integrator;
pub mod law;
pub mod limits;
pub mod model;
pub mod numfmt;
pub mod params;
pub mod plan;
pub mod plant;
pub mod plot;
pub mod population;
pub mod random;
pub mod record;
pub mod rig_file;
pub mod scenarios;
pub mod sensitivity;
pub mod simulate;
pub mod spool;
pub mod stats;
pub mod synth;
pub mod thermal;
pub mod trace;
