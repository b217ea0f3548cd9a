//! `pneuhyd design`: the command-line face of [`crate::design`].
//!
//! This file belongs to the binary (it names the library as `crate::`), so the CLI
//! wiring only has to add `Design(cli_design::DesignArgs)` to its subcommands and call
//! [`run`]; integration tests include it with `#[path]` and call [`run`] directly.
//! Outputs are rendered completely in memory first and written through a temporary
//! file and a rename, so a failed run leaves no partial output file.

use crate::design::lead_table::{lead_table, to_csv, LeadTableRequest};
use crate::design::problem::{DEFAULT_P_MAX, DEFAULT_P_MIN};
use crate::design::uncertainty::parse_spread;
use crate::design::{
    design_watched, plot, report, trust, DesignRequest, FitCovariance, Target, Uncertainty, Watch,
};
use crate::error::{Error, InputError};
use crate::simulate::Chambers;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

use super::outputs::{self, Output};
pub use super::RigArgs;

/// Design a throttle law that brings the load from --y0 to --y-op and leaves it locked
/// within ±--tol before --horizon, robust to the rig's uncertain parameters.
#[derive(Args, Debug, Clone, PartialEq)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    long_about = "Design a throttle law (docs/design.md): a position-triggered `sequence` law \
(open fast; ramp down to a creep opening at a position; close at a lead before the \
target) sized by a sequence of clarabel QPs on the full nonlinear simulation, so that \
the load settles within ±tol of y_op and is locked before the horizon on the nominal rig \
and on every scenario of --spread or --robust, with the hydraulic pressures within \
[--p-min, --p-max] and every ramp no faster than the valve (|du| over at least |du| t_c). \
The objective is the nominal settle time.\n\n\
Writes DESIGN.toml (--out; an experiment file that `pneuhyd simulate --experiment` runs), \
and optionally DESIGN.json (--report) and an SVG plot (--plot). All units SI (m, s, Pa \
absolute).\n\n\
The closing-lead table for a controller is the sub-subcommand \
`pneuhyd design lead-table` (see `pneuhyd design lead-table --help`).\n\n\
An impossible request (target outside the stroke, horizon too short, tolerance below \
what the limits allow) exits with status 2 and a message naming the constraint."
)]
pub struct DesignArgs {
    /// `lead-table`: the closing-lead table instead of a design.
    #[command(subcommand)]
    pub command: Option<DesignCommand>,
    #[command(flatten)]
    /// Rig file and overrides.
    pub rig: RigArgs,
    /// Initial position of the load: m, or with a unit (`20mm`).
    #[arg(long, required = true, allow_negative_numbers = true, value_parser = super::units::length)]
    pub y0: Option<f64>,
    /// Target position: m, or with a unit (`130mm`).
    #[arg(long = "y-op", required = true, allow_negative_numbers = true, value_parser = super::units::length)]
    pub y_op: Option<f64>,
    /// Half width of the band the load must settle in: m, or with a unit (`5e-5`,
    /// `50um`).
    #[arg(long, required = true, value_parser = super::units::length)]
    pub tol: Option<f64>,
    /// Full-stroke time of the throttle: s, or with a unit (`30ms`); an opening change du
    /// takes at least |du| t_c.
    #[arg(long = "t-c", required = true, value_parser = super::units::seconds)]
    pub t_c: Option<f64>,
    /// Horizon: s, or with a unit; the load must be settled and locked before it;
    /// DESIGN.toml runs to it (at most 600 s, and scenarios x horizon at most 20000 s:
    /// docs/limits.md).
    #[arg(long, required = true, value_parser = super::units::seconds)]
    pub horizon: Option<f64>,
    /// Output experiment file (DESIGN.toml).
    #[arg(long, required = true, value_name = "DESIGN.toml")]
    pub out: Option<PathBuf>,
    /// Also write the report: settle times, final errors per scenario and worst case,
    /// pressure extremes, QP iterations and clarabel solve times, the baseline.
    #[arg(long, value_name = "DESIGN.json")]
    pub report: Option<PathBuf>,
    /// Also write an SVG plot of opening, position and speed for every scenario (curves
    /// thinned to what 1000 pixel columns show: docs/limits.md).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Robust to relative spreads of rig parameters, NAME=REL,... (for example
    /// c_eta=0.15,s_nh=0.05, or effects: spool_wn=0.2,sensor_delay=0.25,air_fraction=1):
    /// the corners of the box value·(1 ± REL). With --robust, around the fitted values.
    #[arg(long, value_name = "NAME=REL,...")]
    pub spread: Option<String>,
    /// Robust to a fit's uncertainty: FIT.json of `pneuhyd fit` (its fitted rig, effects
    /// included, is the plant; --set applies on top; sigma points ±2σ of the covariance of
    /// every fitted parameter; a parameter the fit does not determine is taken over its
    /// interval). A fit flagged as not explaining its traces is refused (docs/design.md).
    #[arg(long, value_name = "FIT.json")]
    pub robust: Option<PathBuf>,
    /// Design from a --robust fit whose status is mismatch, not-converged or failed (a
    /// fitted-with-warnings fit needs no force: the design notes it and takes the warned
    /// parameters over their intervals); every report then says FORCED in its first line.
    /// See docs/design.md.
    #[arg(long = "accept-fit-warnings", requires = "robust")]
    pub accept_fit_warnings: bool,
    /// With --robust: design for the fit's intervals only, without the default drift
    /// allowance of the effects that are on in the fitted rig (spool_tau and spool_wn
    /// ±20 %, sensor_delay ±25 %, air_fraction ±100 %, g_leak ±25 % around the fitted
    /// values; a --spread of the same name overrides its entry). See docs/design.md,
    /// "Drift after the fit".
    #[arg(long = "no-drift", requires = "robust")]
    pub no_drift: bool,
    /// One law for a fleet: population.json of `calibrate --population` (its centre rig
    /// is the plant, --set on top; sigma points ±2 population spreads; with
    /// --monte-carlo N, the fraction of N rigs drawn from the population inside ±tol,
    /// beside the law designed for the centre rig alone on the same rigs). See
    /// docs/fleet.md.
    #[arg(long, value_name = "population.json", conflicts_with_all = ["robust", "spread"])]
    pub fleet: Option<PathBuf>,
    /// With --fleet: also run the fleet law, and the law designed for the centre rig
    /// alone, on the rigs of a `synth --fleet` truth file (DIR/truth.json or the file;
    /// rigs with a planted defect left out): rigs of the true population rather than of
    /// the fitted one. Reports per law the share within ±tol, the stop error and the
    /// settle time. See docs/fleet.md.
    #[arg(long = "check-rigs", value_name = "DIR", requires = "fleet")]
    pub check_rigs: Option<PathBuf>,
    /// Also grid-search the paper's positioning law for the fastest one that meets the
    /// tolerance on the nominal rig, and report how it fares on the scenarios.
    #[arg(long)]
    pub baseline: bool,
    /// Lowest admissible hydraulic pressure, Pa absolute (default: 0.3 bar, no
    /// cavitation).
    #[arg(long = "p-min", default_value_t = DEFAULT_P_MIN, value_name = "PA")]
    pub p_min: f64,
    /// Highest admissible hydraulic pressure, Pa absolute (default: 100 bar, the
    /// cylinder's rating).
    #[arg(long = "p-max", default_value_t = DEFAULT_P_MAX, value_name = "PA")]
    pub p_max: f64,
    /// Directional valve, 1 (extend) or -1 (retract); default: towards the target.
    #[arg(long, allow_negative_numbers = true)]
    pub valve: Option<i8>,
    /// How the pneumatic chambers stand when the law starts: settled (the default, the
    /// valve switched long before) or reversed (the cycle begins at the valve switch, so
    /// the driving chamber is still filling); written to DESIGN.toml's [run].
    #[arg(long, default_value = "settled", value_parser = parse_chambers, value_name = "START")]
    pub chambers: Chambers,
    /// Hold the band after the lock: s, or with a unit (`1`, `500ms`). With a leak
    /// (g_leak > 0) the locked load creeps; the design keeps it within ±tol from the
    /// lock until this long after it (pre-biasing the stop against the creep), reports
    /// the creep rate and the hold per scenario, and exits 2 saying how long the best
    /// stop holds when none can hold this long (docs/design.md, "Holding a leaky lock").
    /// DESIGN.toml's run then lasts horizon + hold.
    #[arg(long, value_parser = super::units::seconds, value_name = "T")]
    pub hold: Option<f64>,
    /// Design for the rig at this oil temperature, °C (in [-40, 150]). With --robust, a
    /// fit with the thermal law (`--select thermal`) gives c_eta (and e_oil where it
    /// follows too) at T by its coefficients, with its uncertainty at T, instead of the
    /// runs' mean with their half range as a drift allowance; with a rig file, its
    /// thermal_k_eta/thermal_k_oil move c_eta/e_oil to T. A fit or rig without a thermal
    /// law is refused. DESIGN.json records it as `oil_temp_c` (docs/design.md, "A fit
    /// with per-trace parameters").
    #[arg(long, value_name = "CELSIUS", allow_negative_numbers = true)]
    pub oil_temp: Option<f64>,
    /// Check the design on N rigs drawn from the uncertainty (Monte Carlo) and report
    /// the fraction that ends locked within tol (at most 100000, and draws x horizon at
    /// most 300000 s: docs/limits.md; an estimate first when it takes longer than 10 s).
    #[arg(long = "monte-carlo", default_value_t = 0, value_name = "N")]
    pub monte_carlo: usize,
    /// Seed of the Monte-Carlo draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Sub-subcommands of `design`.
#[derive(Subcommand, Debug, Clone, PartialEq)]
pub enum DesignCommand {
    /// The closing lead that stops the load at the target, for a grid of creep
    /// openings and target positions: a CSV for a controller.
    LeadTable(LeadTableArgs),
}

/// `pneuhyd design lead-table`.
#[derive(Args, Debug, Clone, PartialEq)]
#[command(
    long_about = "For each creep opening u and target position y_op, the closing lead L \
such that starting the close at y_op - L (moving up; y_op + L moving down) while creeping \
steadily at u stops the load at y_op, found on the full nonlinear model (the lead is the \
coast during the close plus the oil compression). Writes CSV columns \
u_creep,target_m,lead_m,creep_speed_m_s,close_ramp_s,final_error_m,start_m."
)]
pub struct LeadTableArgs {
    #[command(flatten)]
    /// Rig file and overrides.
    pub rig: RigArgs,
    /// Full-stroke time of the throttle, s.
    #[arg(long = "t-c")]
    pub t_c: f64,
    /// Output CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,
    /// Creep openings, comma-separated (default 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.6,0.8,1).
    #[arg(long, value_delimiter = ',', value_name = "U,...")]
    pub creeps: Vec<f64>,
    /// Target positions in m, comma-separated (default: 10 % to 90 % of the stroke).
    #[arg(long, value_delimiter = ',', value_name = "Y,...")]
    pub targets: Vec<f64>,
    /// Closing time, s (default: the fastest the valve allows, u t_c).
    #[arg(long = "close-ramp", value_name = "S")]
    pub close_ramp: Option<f64>,
    /// Directional valve, 1 (extend) or -1 (retract).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub valve: i8,
}

/// Refuses, naming the flag, a position outside the stroke and a full-stroke time no
/// shorter than the horizon, with the unit a person most likely meant (a bare `--y0 20`
/// is 20 m; `--t-c 30` is 30 s, which the design would only blame on the horizon).
fn check_target_units(
    rig: &crate::params::Rig,
    y0: f64,
    y_op: f64,
    t_c: Option<f64>,
    horizon: Option<f64>,
) -> Result<(), InputError> {
    for (flag, v) in [("--y0", y0), ("--y-op", y_op)] {
        if !(0.0..=rig.stroke).contains(&v) {
            return Err(InputError::new(format!(
                "{flag} {v}: {v} m lies outside the stroke [0, {}] m{}",
                rig.stroke,
                super::units::millimetres_hint(v, rig.stroke)
            )));
        }
    }
    if let (Some(tc), Some(h)) = (t_c, horizon) {
        if tc >= h {
            return Err(InputError::new(format!(
                "--t-c {tc}: a full-stroke time of {tc} s is not shorter than the horizon {h} s{}",
                super::units::milliseconds_hint(tc)
            )));
        }
    }
    Ok(())
}

fn required<T: Copy>(v: Option<T>, flag: &str) -> Result<T, InputError> {
    v.ok_or_else(|| InputError::new(format!("design: {flag} is required")))
}

/// Writes `data` to `path` through a temporary file and a rename (the trace writer's
/// atomic write, shared by every command).
fn write_atomic(path: &Path, data: &[u8]) -> Result<(), Error> {
    Ok(crate::trace::write_atomic(path, data)?)
}

/// Runs `pneuhyd design` (or `design lead-table`); returns the exit status. Bad input
/// is an [`Error::Input`] (exit 2), with one message naming what and where.
pub fn run(args: DesignArgs) -> Result<i32, Error> {
    if let Some(DesignCommand::LeadTable(a)) = args.command {
        return run_lead_table(a);
    }
    check_files(&args)?;
    if let Some(t) = args.oil_temp {
        crate::thermal::check_oil_temp(t)
            .map_err(|why| InputError::new(format!("--oil-temp {t}: {why}")))?;
        if args.fleet.is_some() {
            return Err(InputError::new(format!(
                "--oil-temp {t}: a fleet's population has no thermal law; give --robust FIT.json \
                 of a fit with --select thermal"
            ))
            .into());
        }
    }
    crate::limits::count(
        "--monte-carlo",
        args.monte_carlo,
        crate::limits::MAX_MONTE_CARLO,
    )?;
    let mut fit_line: Option<(String, bool)> = None;
    let mut drift: Vec<(String, f64)> = vec![];
    let (rig, uncertainty) = match (&args.spread, &args.robust) {
        _ if args.fleet.is_some() => {
            let p = args
                .fleet
                .as_deref()
                .unwrap_or_else(|| std::path::Path::new(""));
            let pop = crate::population::json::read(p).map_err(|e| e.context("--fleet"))?;
            let (mut rig, u) =
                crate::design::fleet::uncertainty(&pop, &format!("--fleet {}", p.display()))?;
            rig.apply_overrides(&args.rig.set)?;
            rig.validate()?;
            (rig, u)
        }
        (s, Some(p)) => {
            let fit =
                crate::design::uncertainty::read_fit_file(p).map_err(|e| e.context("--robust"))?;
            // Per-trace and thermal fits: the rig at the traces' mean, or a thermal one at
            // the temperature asked for (docs/design.md).
            let fit = match args.oil_temp {
                Some(t) => {
                    crate::fit::output::design_view::at_oil_temp(&fit, t).map_err(|why| {
                        InputError::new(format!("--oil-temp {t}: {}: {why}", p.display()))
                    })?
                }
                None => crate::fit::output::design_view::design_view(&fit),
            };
            let basis = trust::fitted_basis(
                &p.display().to_string(),
                &fit,
                args.rig.base()?,
                args.accept_fit_warnings,
                trust::FORCE_FLAG,
            )?;
            let mut rig = basis.rig;
            fit_line = basis.first_line.map(|l| (l, basis.forced));
            // The plant: the rig file (or the reference), the fitted rig of FIT.json on
            // top (every parameter it lists, effects included), then `--set` as the last
            // word.
            rig.apply_overrides(&args.rig.set)?;
            rig.validate()?;
            let cov =
                FitCovariance::from_fit(&fit).map_err(|e| e.in_file(p).context("--robust"))?;
            let mut spread = s
                .as_deref()
                .map(parse_spread)
                .transpose()?
                .unwrap_or_default();
            if !args.no_drift {
                drift = crate::design::drift::allowances(&rig, &spread);
                drift.extend(crate::fit::output::design_view::allowances(&fit, &spread));
                spread.extend(drift.iter().cloned());
            }
            let u = if spread.is_empty() {
                Uncertainty::Fit(cov)
            } else {
                Uncertainty::FitSpread(cov, spread)
            };
            (rig, u)
        }
        (Some(s), None) => (
            rig_at_oil_temp(args.rig.load()?, args.oil_temp)?,
            Uncertainty::Spread(parse_spread(s)?),
        ),
        (None, None) => (
            rig_at_oil_temp(args.rig.load()?, args.oil_temp)?,
            Uncertainty::None,
        ),
    };
    if let Some((line, _)) = &fit_line {
        say!("design: {line}");
    }
    // the rigs of --check-rigs, read before the design runs
    let checked = match &args.check_rigs {
        Some(p) => Some((p.clone(), crate::design::fleet::truth_rigs(p)?)),
        None => None,
    };
    let y0 = required(args.y0, "--y0")?;
    let y_op = required(args.y_op, "--y-op")?;
    check_target_units(&rig, y0, y_op, args.t_c, args.horizon)?;
    let out = args
        .out
        .clone()
        .ok_or_else(|| InputError::new("design: --out is required"))?;
    let target = Target {
        y0,
        y_op,
        tol: required(args.tol, "--tol")?,
        t_c: required(args.t_c, "--t-c")?,
        horizon: required(args.horizon, "--horizon")?,
        valve: args.valve.unwrap_or(if y_op >= y0 { 1 } else { -1 }),
        chambers: args.chambers,
    };
    let mut req = DesignRequest::new(target);
    req.limits.p_min = args.p_min;
    req.limits.p_max = args.p_max;
    req.baseline = args.baseline;
    req.monte_carlo = args.monte_carlo;
    req.seed = args.seed;
    req.hold = args.hold;
    // A progress bar on a terminal (indicatif draws nothing when stderr is not one), and
    // the estimates before long work on stderr either way.
    let bar =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} design: {msg}: {pos} simulations, {elapsed}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let say = |line: &str| super::warn(line);
    let watch = Watch {
        bar: Some(&bar),
        say: Some(&say),
    };
    let result = super::on_pool(|| design_watched(&rig, &uncertainty, &req, watch));
    let mut d = match result {
        Ok(d) => d,
        Err(e) => {
            bar.finish_and_clear();
            return Err(e);
        }
    };
    if !drift.is_empty() {
        d.notes.insert(0, crate::design::drift::note(&drift));
        d.drift = drift;
    }
    if let Some(t) = args.oil_temp {
        d.oil_temp_c = Some(t);
        d.notes.insert(0, crate::thermal::design_note(t, &rig));
    }
    match fit_line {
        Some((line, true)) => d.forced = Some(line),
        Some((line, false)) => d.notes.insert(0, line),
        None => {}
    }
    // Render everything before writing anything.
    let toml = report::design_toml(&d);
    let json = args
        .report
        .as_ref()
        .map(|_| serde_json::to_string_pretty(&report::report_json(&d)))
        .transpose()
        .map_err(|e| Error::Render(format!("report: {e}")))?;
    bar.set_message("plot");
    let svg = match &args.plot {
        Some(_) => Some(plot::design_svg(&d, true).inspect_err(|_| bar.finish_and_clear())?),
        None => None,
    };
    // The centre rig's own law, for the comparisons of --fleet --monte-carlo and of
    // --check-rigs: designed (and its fates computed) before anything is written, so that
    // a failure there leaves no output behind.
    let needs_centre = checked.is_some() || (args.fleet.is_some() && d.monte_carlo.is_some());
    let centre_law = if needs_centre {
        bar.set_message("the centre rig's own law");
        Some(crate::design::fleet::centre_law(&rig, &req).inspect_err(|_| bar.finish_and_clear())?)
    } else {
        None
    };
    let centre_fate = match (&centre_law, &d.monte_carlo, args.fleet.is_some()) {
        (Some(law), Some(_), true) => Some(
            crate::design::fleet::nominal_fate(&rig, &uncertainty, &req, law)
                .inspect_err(|_| bar.finish_and_clear())?,
        ),
        _ => None,
    };
    let checked_fates = match (&checked, &centre_law) {
        (Some((truth, t)), Some(law)) => {
            let rigs: Vec<crate::params::Rig> = t.rigs.iter().map(|r| r.1).collect();
            let fleet = crate::design::fleet::law_on_rigs(&rigs, &d.law, &req);
            let alone = crate::design::fleet::law_on_rigs(&rigs, law, &req);
            Some((truth, rigs.len(), t.defective.len(), fleet, alone))
        }
        _ => None,
    };
    bar.finish_and_clear();
    write_atomic(&out, toml.as_bytes())?;
    if let (Some(p), Some(j)) = (&args.report, &json) {
        write_atomic(p, j.as_bytes())?;
    }
    if let (Some(p), Some(s)) = (&args.plot, &svg) {
        write_atomic(p, s.as_bytes())?;
    }
    let n = d.nominal();
    say!(
        "design: {} scenarios ({}), nominal settle time {:.4} s, worst final error {:+.4} mm, {} QPs ({:.1} ms in clarabel), {:.2} s",
        d.outcomes.len(),
        d.uncertainty_kind,
        n.settle_time.unwrap_or(f64::NAN),
        d.worst_final_error() * 1e3,
        d.sqp.qp_solves,
        d.sqp.total_qp_time() * 1e3,
        d.timing.design_s
    );
    if let (Some(t), Some((w, name))) = (d.request.hold, d.worst_hold()) {
        let rates: Vec<f64> = d.outcomes.iter().filter_map(|o| o.creep_rate).collect();
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &r| {
                (a.0.min(r), a.1.max(r))
            });
        let n = d.nominal();
        say!(
            "hold: ±tol held {} s after the lock in every scenario (asked {t} s; shortest '{name}'); creep {} … {} µm/s; nominal stop {:+.1} µm at the lock, {:+.1} µm {t} s later",
            crate::numfmt::sig(w, 3),
            crate::numfmt::sig(lo * 1e6, 3),
            crate::numfmt::sig(hi * 1e6, 3),
            n.hold.map_or(f64::NAN, |h| h.lock_error * 1e6),
            n.hold.map_or(f64::NAN, |h| h.end_error * 1e6),
        );
    }
    if let Some(b) = &d.baseline {
        match b.scenarios.first() {
            Some(bn) => say!(
                "baseline (paper law): nominal settle time {:.4} s; fails {} of {} scenarios",
                bn.metrics.settle_time.unwrap_or(f64::NAN),
                b.failing().len(),
                b.scenarios.len()
            ),
            None => say!("baseline (paper law): no grid point meets the tolerance"),
        }
    }
    for note in &d.notes {
        say!("note: {note}");
    }
    if args.fleet.is_some() && d.monte_carlo.is_none() {
        let pass = d.outcomes.iter().filter(|o| o.passes()).count();
        say!(
            "fleet: the law meets the target on {pass} of {} population sigma points (±2 spreads: about 95 % of a Gaussian population inside them); --monte-carlo N checks it on N drawn rigs",
            d.outcomes.len()
        );
    }
    if let Some(mc) = &d.monte_carlo {
        let failed = match mc.failed_simulations {
            0 => String::new(),
            n => format!("; {n} draws could not be simulated and count as outside"),
        };
        say!(
            "monte carlo: {} of {} rigs within tol (worst final error {:+.4} mm){failed}",
            mc.within_tol,
            mc.draws,
            mc.worst_final_error * 1e3
        );
        if let Some(n) = &centre_fate {
            say!(
                "fleet: this law stops {} of {} drawn rigs within ±tol ({:.1} %); the law designed for the centre rig alone, on the same rigs: {} ({:.1} %, worst final error {:+.4} mm)",
                mc.within_tol,
                mc.draws,
                100.0 * mc.fraction,
                n.within_tol,
                100.0 * n.fraction,
                n.worst_final_error * 1e3
            );
        }
    }
    if let Some((truth, n_rigs, n_defective, fleet, alone)) = &checked_fates {
        say!(
            "fleet check on the {} rigs of {}{}:",
            n_rigs,
            truth.display(),
            match n_defective {
                0 => String::new(),
                k => format!(" ({k} with a planted defect left out)"),
            }
        );
        say!("  this law stops {}", crate::design::fleet::describe(fleet));
        say!(
            "  the law designed for the centre rig alone stops {}",
            crate::design::fleet::describe(alone)
        );
    }
    Ok(0)
}

/// A rig file's rig at the oil temperature `--oil-temp` asks for (unchanged without one);
/// an error where the rig has no thermal law to move it there.
fn rig_at_oil_temp(
    rig: crate::params::Rig,
    t: Option<f64>,
) -> Result<crate::params::Rig, InputError> {
    let Some(t) = t else { return Ok(rig) };
    let mut r = crate::thermal::rig_at_requested(&rig, t).map_err(|why| {
        InputError::new(format!(
            "--oil-temp {t}: {why}; give --robust FIT.json of a fit with --select thermal, \
             or set the coefficients"
        ))
    })?;
    // The design runs at that one temperature.
    (r.thermal_k_eta, r.thermal_k_oil) = (0.0, 0.0);
    Ok(r)
}

/// Refuses, before the design runs, outputs that would overwrite an input (the rig file,
/// the --robust FIT.json) or each other.
fn check_files(args: &DesignArgs) -> Result<(), InputError> {
    let mut inputs: Vec<&Path> = args.rig.rig.iter().map(PathBuf::as_path).collect();
    inputs.extend(args.robust.as_deref());
    inputs.extend(args.fleet.as_deref());
    inputs.extend(args.check_rigs.as_deref());
    let flags = [
        ("--out", &args.out),
        ("--report", &args.report),
        ("--plot", &args.plot),
    ];
    let outputs: Vec<Output> = flags
        .iter()
        .filter_map(|(flag, p)| p.as_deref().map(|path| Output { flag, path }))
        .collect();
    outputs::check_files(&inputs, &outputs)
}

fn run_lead_table(a: LeadTableArgs) -> Result<i32, Error> {
    let inputs: Vec<&Path> = a.rig.rig.iter().map(PathBuf::as_path).collect();
    outputs::check_out(&inputs, &a.out)?;
    let rig = a.rig.load()?;
    let mut req = LeadTableRequest::defaults(&rig, a.t_c, a.valve);
    if !a.creeps.is_empty() {
        req.creeps = a.creeps.clone();
    }
    if !a.targets.is_empty() {
        req.targets = a.targets.clone();
    }
    req.close_ramp = a.close_ramp;
    let rows = lead_table(&rig, &req)?;
    write_atomic(&a.out, to_csv(&rows, &req).as_bytes())?;
    say!(
        "lead table: {} entries ({} creeps x {} targets) -> {}",
        rows.len(),
        req.creeps.len(),
        req.targets.len(),
        a.out.display()
    );
    Ok(0)
}

/// `--chambers` value: a start of [`Chambers`] by its file name.
fn parse_chambers(s: &str) -> Result<Chambers, String> {
    Chambers::from_name(s).ok_or_else(|| {
        format!(
            "'{s}' is not a start of the chambers ({})",
            Chambers::ALL.map(Chambers::name).join(", ")
        )
    })
}
