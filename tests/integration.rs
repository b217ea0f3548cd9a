//! The integration tests, one binary.
//!
//! Every `tests/*.rs` file is a module of this one test crate (Cargo.toml sets
//! `autotests = false`), so the README's test command compiles and links one test
//! executable instead of thirty, and its tests share the two cores instead of running
//! binary after binary. Run one file's tests with its module path as the filter:
//! `cargo test --release --test integration fit::` (the trailing `::` keeps `fit` from
//! matching `fit_*` names elsewhere).

// Shared helpers.
#[path = "support/cli.rs"]
mod cli;
mod common;
mod robust;

mod between_trace;
mod calibrate;
mod calibrate_datasets;
mod calibrate_foreign;
mod chain;
mod cli_export;
mod cli_simulate;
mod command_timing;
mod datasets;
mod defects;
mod design;
mod design_hold;
mod design_rig;
mod design_scenarios;
mod diagnose;
mod docs_sync;
mod effects;
mod export_plc;
mod fit;
mod fit_settings;
mod fitted_rig;
mod fleet;
mod fuzz;
mod house;
mod input_checks;
mod legends;
mod lm_solver;
mod nearly_right;
mod physics;
mod plan;
mod plan_robust;
mod plant;
mod plausible;
mod reader_guards;
mod score;
mod select;
mod sensitivity;
mod sensor_offsets;
mod supply_channel;
mod trace_foreign;
mod trace_formats;
mod trace_overrides;
mod trace_props;
mod verdicts;
mod worn_rig;
