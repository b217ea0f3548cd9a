//! Throttle-law design (docs/design.md): a position-triggered `sequence` law that brings the
//! load from `y0` to `y_op` and locks it within `±tol` before a horizon, for the nominal
//! rig and for every scenario of what the fit left unknown, as fast as possible.
//!
//! Why this shape: the paper's law slows down and closes on a clock, so a rig a few per
//! cent faster or slower reaches the sensor at another speed and stops elsewhere. Here
//! the ramp down and the close are triggered by the position sensor, and the close
//! starts a *lead* before the target that compensates the coast during closing and the
//! oil compression; what remains uncertain is only the coast at the creep speed, which
//! the creep opening trades against time. The design loop ([`sqp`]) sizes the openings,
//! trigger positions and ramps with a sequence of clarabel QPs on the full nonlinear
//! simulation of every scenario.
//!
//! Modules, one job each: [`problem`] (target, design vector, metrics), [`uncertainty`]
//! (scenarios and Monte-Carlo draws), [`admit`] (scenarios the model can simulate, pulled
//! toward the nominal rig where it cannot), [`sqp`] (the QP loop), [`baseline`] (grid search
//! of the paper's law), [`lead_table`] (closing leads for a controller), [`report`]
//! (DESIGN.toml / DESIGN.json), [`plot`] (SVG), [`trust`] (the gates on a fit),
//! [`creep`] (the creep of a leaky lock, for `--hold`), [`drift`] (the default drift
//! allowance of a fit's effects).

pub mod admit;
pub mod baseline;
pub mod check;
pub mod creep;
pub mod drift;
pub mod fleet;
pub mod lead_table;
pub mod metrics;
pub mod plot;
pub mod problem;
pub mod report;
pub mod sqp;
pub mod target;
pub mod trust;
pub mod uncertainty;

pub use metrics::Metrics;
pub use problem::{DesignVector, Limits, Margins, Problem};
pub use target::Target;
pub use uncertainty::{FitCovariance, RigScenario, Uncertainty};

use crate::error::{Error, InputError, SimError};
use crate::experiment::{Experiment, Run};
use crate::law::Law;
use crate::model::{Model, PH1, PH2, Y};
use crate::params::Rig;
use crate::simulate::SimOptions;
use metrics::{evaluate, evaluate_held};
use problem::{violations_held, Violation};
use rayon::prelude::*;
use sqp::{SqpSettings, SqpStats};
use std::time::Instant;
use target::LOCK_MARGIN;

/// Relative tolerance of the simulations that verify a design (and report it).
pub const VERIFY_RTOL: f64 = 1e-6;

/// Smallest tolerance the designer accepts, as a fraction of the stroke: ten times the
/// position tolerance of the verifying simulation (`VERIFY_RTOL × stroke`). Below it, a
/// law that meets the band could not be told from one that misses it.
pub const TOL_FLOOR_PER_STROKE: f64 = 10.0 * VERIFY_RTOL;

/// Everything a design run needs besides the rig and the uncertainty.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DesignRequest {
    /// Target, tolerance, valve speed, horizon, direction.
    pub target: Target,
    /// Pressure limits.
    pub limits: Limits,
    /// Margins the optimiser keeps inside the limits.
    pub margins: Margins,
    /// Settings of the QP loop.
    pub sqp: SqpSettings,
    /// Also grid-search the paper's law and report it.
    pub baseline: bool,
    /// Monte-Carlo draws from the uncertainty to check the design on (0: none).
    pub monte_carlo: usize,
    /// Seed of the Monte-Carlo draws.
    pub seed: u64,
    /// How long the load must hold `±tol` after it locks, s (`design --hold`; `None`:
    /// only at the horizon). See [`creep`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold: Option<f64>,
}

impl DesignRequest {
    /// A request with the default limits, margins and settings.
    pub fn new(target: Target) -> DesignRequest {
        DesignRequest {
            target,
            limits: Limits::default(),
            margins: Margins::default(),
            sqp: SqpSettings::default(),
            baseline: false,
            monte_carlo: 0,
            seed: 1,
            hold: None,
        }
    }
}

/// A law's outcome on one scenario (verifying simulation).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScenarioOutcome {
    /// Scenario name.
    pub name: String,
    /// Values of the uncertain parameters.
    pub params: Vec<(String, f64)>,
    /// Metrics.
    pub metrics: Metrics,
    /// Hard constraints it fails (empty: passes).
    pub violations: Vec<Violation>,
    /// With `--hold`: the derived steady creep speed of the locked load, m/s
    /// ([`creep::creep_rate`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub creep_rate: Option<f64>,
}

impl ScenarioOutcome {
    /// Whether every hard constraint holds.
    pub fn passes(&self) -> bool {
        self.violations.is_empty()
    }
}

/// The baseline beside the design.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BaselineOutcome {
    /// The fastest paper law found (`None`: no grid point met the tolerance).
    pub law: Option<Law>,
    /// Search statistics.
    pub search: Option<baseline::BaselineSearch>,
    /// Its outcome per scenario (verifying simulation).
    pub scenarios: Vec<ScenarioOutcome>,
}

impl BaselineOutcome {
    /// Names of the scenarios it fails.
    pub fn failing(&self) -> Vec<String> {
        self.scenarios
            .iter()
            .filter(|s| !s.passes())
            .map(|s| s.name.clone())
            .collect()
    }
}

/// Monte-Carlo check of the design on rigs drawn from the uncertainty.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MonteCarlo {
    /// Draws.
    pub draws: usize,
    /// Draws that end locked within `±tol`.
    pub within_tol: usize,
    /// Draws whose simulation failed (counted as outside `±tol`): a rig the model cannot
    /// follow under the law is not one the law is known to stop.
    pub failed_simulations: usize,
    /// Fraction of the draws within tol.
    pub fraction: f64,
    /// Final error of largest magnitude, m.
    pub worst_final_error: f64,
    /// Seed.
    pub seed: u64,
}

/// Wall times, s.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Timing {
    /// Checks, QP loop and verification.
    pub design_s: f64,
    /// Baseline search and its scenario runs.
    pub baseline_s: f64,
    /// Monte-Carlo check.
    pub monte_carlo_s: f64,
}

/// A finished design.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The request.
    pub request: DesignRequest,
    /// The nominal rig.
    pub nominal_rig: Rig,
    /// The scenarios designed for (nominal first).
    pub scenarios: Vec<RigScenario>,
    /// Where they came from (`"none"`, `"spread"`, `"fit"`, `"fit+spread"`).
    pub uncertainty_kind: &'static str,
    /// What the designer made of the uncertainty (undetermined parameters taken over
    /// their intervals, ...), one line each.
    pub notes: Vec<String>,
    /// The scenarios that did not simulate and were pulled toward the nominal rig
    /// ([`admit`]); each also has a line in `notes`.
    pub pulled: Vec<admit::Pull>,
    /// The drift allowance the scenarios include beyond a fit's intervals
    /// ([`drift`]): (parameter, relative half-width); empty without one.
    pub drift: Vec<(String, f64)>,
    /// The oil temperature the design was made for, °C (`design --oil-temp`); `None`:
    /// the rig as given (a thermal fit: at its runs' mean).
    pub oil_temp_c: Option<f64>,
    /// Set when the design was made from a fit flagged as untrustworthy
    /// (`--accept-fit-warnings`): the flags, for the first line of every report.
    pub forced: Option<String>,
    /// The design vector.
    pub vector: DesignVector,
    /// Its law.
    pub law: Law,
    /// Outcome per scenario.
    pub outcomes: Vec<ScenarioOutcome>,
    /// The QP loop's work.
    pub sqp: SqpStats,
    /// The scenarios the QP loop designed for (see [`screen`]); the law is verified on
    /// every scenario.
    pub designed_for: Vec<String>,
    /// The baseline, when asked for.
    pub baseline: Option<BaselineOutcome>,
    /// The Monte-Carlo check, when asked for.
    pub monte_carlo: Option<MonteCarlo>,
    /// Wall times.
    pub timing: Timing,
}

impl Design {
    /// Metrics on the nominal rig.
    pub fn nominal(&self) -> &Metrics {
        &self.outcomes[0].metrics
    }

    /// The final error of largest magnitude over the scenarios, m.
    pub fn worst_final_error(&self) -> f64 {
        worst_error(self.outcomes.iter().map(|o| o.metrics.final_error))
    }

    /// With `--hold`: the shortest hold over the scenarios, s, and its scenario.
    pub fn worst_hold(&self) -> Option<(f64, &str)> {
        self.request.hold?;
        self.outcomes
            .iter()
            .filter_map(|o| o.metrics.hold.map(|h| (h.held, o.name.as_str())))
            .fold(None, |a, b| match a {
                Some(a) if a.0 <= b.0 => Some(a),
                _ => Some(b),
            })
    }

    /// The latest settle time over the scenarios, s.
    pub fn worst_settle_time(&self) -> Option<f64> {
        self.outcomes
            .iter()
            .map(|o| o.metrics.settle_time)
            .try_fold(0.0f64, |a, t| t.map(|t| a.max(t)))
    }

    /// The experiment `simulate` runs: the law and `[run]` with `t_end` = horizon (plus
    /// the hold, with `--hold`).
    pub fn experiment(&self) -> Experiment {
        let t = &self.request.target;
        Experiment {
            law: self.law.clone(),
            run: Run {
                y0: t.y0,
                valve: t.valve,
                // With a hold, the run covers the hold window whatever the lock instant
                // (the lock comes before the horizon), so a recording of it shows the hold.
                t_end: t.horizon + self.request.hold.unwrap_or(0.0),
                rate_hz: target::OUTPUT_RATE_HZ,
                chambers: t.chambers,
            },
            profile_path: None,
        }
    }
}

fn worst_error(it: impl Iterator<Item = f64>) -> f64 {
    it.fold(0.0, |a: f64, e| if e.abs() > a.abs() { e } else { a })
}

/// Checks a request before any optimisation, so an impossible one gets a message that
/// names the constraint that cannot be met (exit 2) instead of a failed search: the
/// checks without a simulation ([`check_target`]), then the horizon against each
/// scenario's full-opening run ([`check_reach`]).
pub fn check_request(scenarios: &[RigScenario], req: &DesignRequest) -> Result<(), Error> {
    check_target(scenarios, req)?;
    let opts = SimOptions::default();
    let runs: Vec<Result<Option<f64>, SimError>> = scenarios
        .par_iter()
        .map(|s| baseline::time_to_band(&s.rig, &req.target, req.target.horizon, &opts))
        .collect();
    let reach = admit::all_or_first_failure(runs, |k| k)
        .map_err(|f| admit::failure(&scenarios[f.index], "at full opening", &f.error))?;
    check_reach(scenarios, &reach, &req.target)
}

/// The checks of [`check_request`] that need no simulation: finite numbers, the target
/// inside the stroke, the tolerance above what the simulation can resolve, the
/// pressures at rest within the limits in every scenario.
pub fn check_target(scenarios: &[RigScenario], req: &DesignRequest) -> Result<(), Error> {
    let t = &req.target;
    let l = &req.limits;
    for (name, v) in [
        ("`y0`", t.y0),
        ("`y_op`", t.y_op),
        ("`tol`", t.tol),
        ("`t_c`", t.t_c),
        ("`horizon`", t.horizon),
        ("`p_min`", l.p_min),
        ("`p_max`", l.p_max),
    ] {
        if !v.is_finite() {
            return Err(InputError::new(format!("{name} = {v} must be a finite number")).into());
        }
    }
    if t.tol <= 0.0 {
        return Err(InputError::new(format!("`tol` = {} must be > 0", t.tol)).into());
    }
    if t.t_c < 0.0 {
        return Err(InputError::new(format!("`t_c` = {} must be >= 0", t.t_c)).into());
    }
    let max_h = crate::limits::MAX_DESIGN_HORIZON_S;
    if t.horizon <= 0.0 || t.horizon > max_h {
        return Err(InputError::new(format!(
            "`horizon` = {} s must lie in (0, {max_h}] (a limit of pneuhyd, see docs/limits.md)",
            t.horizon
        ))
        .into());
    }
    crate::limits::design_work(scenarios.len(), t.horizon, req.monte_carlo)?;
    if !(l.p_min >= 0.0 && l.p_min < l.p_max) {
        return Err(InputError::new(format!(
            "pressure limits: need 0 <= `p_min` < `p_max` (got {} Pa, {} Pa)",
            l.p_min, l.p_max
        ))
        .into());
    }
    if t.valve != 1 && t.valve != -1 {
        return Err(InputError::new(format!("`valve` = {} must be 1 or -1", t.valve)).into());
    }
    let stroke = scenarios
        .iter()
        .map(|s| s.rig.stroke)
        .fold(f64::INFINITY, f64::min);
    if !(t.y0 >= 0.0 && t.y0 <= stroke) {
        return Err(InputError::new(format!(
            "`y0` = {} m lies outside the stroke [0, {stroke}] m",
            t.y0
        ))
        .into());
    }
    if !(t.y_op - t.tol >= 0.0 && t.y_op + t.tol <= stroke) {
        return Err(InputError::new(format!(
            "target: y_op ± tol = {} ± {} m lies outside the stroke [0, {stroke}] m; the constraint 'final position within ±tol of y_op' cannot be met",
            t.y_op, t.tol
        ))
        .into());
    }
    if (t.y_op - t.y0).abs() <= t.tol {
        return Err(InputError::new(format!(
            "target: y0 = {} m is already within ±tol of y_op = {} m; there is no motion to design",
            t.y0, t.y_op
        ))
        .into());
    }
    if t.dir() * (t.y_op - t.y0) < 0.0 {
        return Err(InputError::new(format!(
            "`valve` = {}: the valve moves the load {} but y_op = {} m lies {} y0 = {} m",
            t.valve,
            if t.valve > 0 { "up" } else { "down" },
            t.y_op,
            if t.valve > 0 { "below" } else { "above" },
            t.y0
        ))
        .into());
    }
    let floor = TOL_FLOOR_PER_STROKE * stroke;
    if t.tol < floor {
        return Err(InputError::new(format!(
            "`tol` = {:e} m is below what the limits allow: the constraint 'final position within ±tol' cannot be verified under {floor:e} m (10 × the simulation's position tolerance {VERIFY_RTOL:e} × stroke)",
            t.tol
        ))
        .into());
    }
    // The starting state must itself respect the pressure limits.
    for s in scenarios {
        let x = Model::new(s.rig, t.valve).initial_state_with(t.y0, t.chambers);
        let (lo, hi) = (x[PH1].min(x[PH2]), x[PH1].max(x[PH2]));
        if lo < l.p_min || hi > l.p_max {
            return Err(InputError::new(format!(
                "pressure limits: at rest at y0 the hydraulic pressures are {:.3} and {:.3} bar in scenario '{}', outside [p_min, p_max] = [{:.3}, {:.3}] bar before the throttle even opens",
                lo / 1e5,
                hi / 1e5,
                s.name,
                l.p_min / 1e5,
                l.p_max / 1e5
            ))
            .into());
        }
    }
    Ok(())
}

/// Refuses a `--hold` no stop can meet (exit 2): in a scenario whose locked load creeps
/// at `v` ([`creep::creep_rate`]), even a stop at one edge of the band leaves it after
/// [`creep::best_hold`] `= 2 tol / |v|`; the message says how long that best stop holds
/// and what would make the hold possible.
pub fn check_hold(scenarios: &[RigScenario], t: &Target, hold: Option<f64>) -> Result<(), Error> {
    let Some(h) = hold else { return Ok(()) };
    if !(h.is_finite() && h > 0.0) {
        return Err(InputError::new(format!("`hold` = {h} s must be a finite number > 0")).into());
    }
    let worst = scenarios
        .iter()
        .map(|s| (s, creep::creep_rate(&s.rig, t.valve)))
        .fold(None, |a: Option<(&RigScenario, f64)>, b| match a {
            Some(a) if a.1.abs() >= b.1.abs() => Some(a),
            _ => Some(b),
        });
    let Some((s, v)) = worst else { return Ok(()) };
    let best = creep::best_hold(v, t.tol);
    if best < h {
        return Err(InputError::new(format!(
            "`hold` {h} s cannot be met: in scenario '{}' (g_leak = {} m^3/(s Pa)) the locked load creeps at {} µm/s, so even a stop at one edge of ±tol = ±{} µm leaves the band after {} s, the best any stop holds; ask for `hold` {} or less, widen `tol` to at least {} µm, or mend the leak (docs/design.md, \"Holding a leaky lock\")",
            s.name,
            crate::numfmt::sig(s.rig.g_leak, 3),
            crate::numfmt::sig(v * 1e6, 3),
            crate::numfmt::sig(t.tol * 1e6, 3),
            crate::numfmt::sig(best, 3),
            crate::numfmt::sig(best, 2),
            crate::numfmt::sig(0.5 * v.abs() * h * 1e6, 3)
        ))
        .into());
    }
    Ok(())
}

/// The horizon must leave time to get there at full opening and lock: `reach` is each
/// scenario's time to the band at full opening ([`baseline::time_to_band`]).
pub fn check_reach(
    scenarios: &[RigScenario],
    reach: &[Option<f64>],
    t: &Target,
) -> Result<(), Error> {
    for (s, r) in scenarios.iter().zip(reach) {
        let name = &s.name;
        match *r {
            None => {
                return Err(InputError::new(format!(
                    "`horizon` = {} s is too short: even at full opening the load does not reach y_op - tol before it in scenario '{name}'; the constraint 'locked within ±tol before the horizon' cannot be met",
                    t.horizon
                ))
                .into())
            }
            Some(tr) if tr + LOCK_MARGIN > t.horizon => {
                return Err(InputError::new(format!(
                    "`horizon` = {} s is too short: at full opening the load reaches the band only at {tr:.3} s in scenario '{name}', and the throttle must be closed {LOCK_MARGIN} s before the horizon for the lock to settle; the constraint 'locked within ±tol before the horizon' cannot be met (need more than {:.3} s)",
                    t.horizon,
                    tr + LOCK_MARGIN
                ))
                .into())
            }
            _ => {}
        }
    }
    Ok(())
}

/// A starting design: full opening at the valve's speed, creep 0.3, and a lead from one
/// nominal simulation (the coast of a close from the creep at the target itself).
///
/// The ramps start no faster than a 30 ms full stroke even if the valve is faster: an
/// instant close at full speed compresses the oil column so hard that the pressure on
/// the other side leaves the physical domain, and the loop must start from a law it
/// can simulate. It shortens the ramps itself where the valve and the pressures allow.
pub fn initial_guess(rig: &Rig, target: &Target, opts: &SimOptions) -> Result<DesignVector, Error> {
    initial_guess_held(rig, target, None, opts)
}

/// [`initial_guess`] for a hold of `hold` s after the lock: the lead is the coast to the
/// lock (not to the horizon, which a leak creeps past), plus half the creep over the hold,
/// so the starting law stops short by that much and creeps across the band's middle.
pub fn initial_guess_held(
    rig: &Rig,
    target: &Target,
    hold: Option<f64>,
    opts: &SimOptions,
) -> Result<DesignVector, Error> {
    let t_c = target.t_c.max(0.03);
    let travel = target.travel();
    let u_fast = 1.0;
    let u_creep = 0.3;
    let min_ramp = |du: f64| du * t_c;
    let mut d = DesignVector {
        u_fast,
        ramp_open: min_ramp(u_fast),
        d_slow: travel.min(0.006),
        u_creep,
        ramp_down: min_ramp(u_fast - u_creep),
        lead: 0.0,
        ramp_close: min_ramp(u_creep),
    };
    let (m, _) = evaluate_held(rig, &d.law(target), target, hold, opts)?;
    let coast = match (hold, m.hold) {
        (Some(t), Some(h)) => {
            target.dir() * (h.lock_error + 0.5 * t * creep::creep_rate(rig, target.valve))
        }
        _ => target.dir() * m.final_error,
    };
    d.lead = coast.clamp(0.0, 0.5 * travel);
    d.d_slow = (d.lead + 0.006).min(travel);
    Ok(d)
}

/// The law on every scenario. A scenario whose simulation fails aborts with its error,
/// or, where `tolerant`, counts as failing (with the reason): the baseline's, whose hard
/// stops can drive the oil out of the model's physical domain on some rigs — a failure
/// worth reporting.
fn outcomes(
    scenarios: &[RigScenario],
    law: &Law,
    target: &Target,
    limits: &Limits,
    hold: Option<f64>,
    opts: &SimOptions,
    tolerant: bool,
) -> Result<Vec<ScenarioOutcome>, Error> {
    let runs: Vec<Result<ScenarioOutcome, SimError>> = scenarios
        .par_iter()
        .map(|s| outcome(s, law, target, limits, hold, opts))
        .collect();
    if tolerant {
        let failed = |s: &RigScenario, e: SimError| ScenarioOutcome {
            name: s.name.clone(),
            params: s.params.clone(),
            violations: vec![Violation::SimulationFailed(e.to_string())],
            metrics: Metrics::failed(),
            creep_rate: hold.map(|_| creep::creep_rate(&s.rig, target.valve)),
        };
        return Ok(runs
            .into_iter()
            .zip(scenarios)
            .map(|(r, s)| r.unwrap_or_else(|e| failed(s, e)))
            .collect());
    }
    admit::all_or_first_failure(runs, |k| k).map_err(|f| {
        admit::failure(
            &scenarios[f.index],
            "under the law being verified",
            &f.error,
        )
    })
}

/// The law on one scenario: its metrics and the constraints it fails.
fn outcome(
    s: &RigScenario,
    law: &Law,
    target: &Target,
    limits: &Limits,
    hold: Option<f64>,
    opts: &SimOptions,
) -> Result<ScenarioOutcome, SimError> {
    evaluate_held(&s.rig, law, target, hold, opts).map(|(m, _)| ScenarioOutcome {
        name: s.name.clone(),
        params: s.params.clone(),
        violations: violations_held(&m, target, limits, hold),
        metrics: m,
        creep_rate: hold.map(|_| creep::creep_rate(&s.rig, target.valve)),
    })
}

/// The hint that goes with a failed constraint, naming the settings that would change
/// it (`` `tol` ``: the front end spells each as its flag or keyword).
fn hint(violation: &Violation) -> &'static str {
    match violation {
        Violation::FinalError { .. } => "the tolerance is below what the valve speed, the pressure limits and the parameter spread allow within the horizon: widen `tol`, narrow `spread`, or lengthen `horizon`",
        Violation::BelowPMin { .. } | Violation::AbovePMax { .. } => "the pressure limits cannot be held: widen `p_min` / `p_max` or slow the valve (`t_c`)",
        Violation::NotLocked { .. } | Violation::NotSettled => "the horizon is too short to settle and lock: lengthen `horizon`",
        _ => "relax the limits",
    }
}

/// Designs the law (see the module docs): checks the request, runs the QP loop from
/// [`initial_guess`], verifies the result on every scenario at [`VERIFY_RTOL`] (a few
/// more iterations at that tolerance if it falls short), and adds the baseline and the
/// Monte-Carlo check when asked. An infeasible request is an [`Error::Input`] naming the
/// constraint that cannot be met.
pub fn design(base: &Rig, uncertainty: &Uncertainty, req: &DesignRequest) -> Result<Design, Error> {
    design_watched(base, uncertainty, req, Watch::default())
}

/// What a long design tells its user while it runs: a progress bar counting the
/// simulations (the CLI's, drawn only on a terminal), and a line before work that will
/// take longer than [`LONG_WORK_S`], with how long and what would take a tenth of it.
#[derive(Clone, Copy, Default)]
pub struct Watch<'a> {
    /// The bar: its message names the phase, its position counts simulations.
    pub bar: Option<&'a indicatif::ProgressBar>,
    /// Where the estimates go (one line each).
    pub say: Option<&'a (dyn Fn(&str) + Sync)>,
}

impl Watch<'_> {
    fn phase(&self, what: &str) {
        if let Some(b) = self.bar {
            b.set_message(what.to_string());
        }
    }

    fn ran(&self, n: usize) {
        if let Some(b) = self.bar {
            b.inc(n as u64);
        }
    }

    fn say(&self, line: &str) {
        if let Some(f) = self.say {
            match self.bar {
                Some(b) => b.suspend(|| f(line)),
                None => f(line),
            }
        }
    }
}

/// Work that takes longer than this is announced with an estimate, s.
pub const LONG_WORK_S: f64 = 10.0;

/// Passes over the designed-for scenarios that a QP loop takes, fewest and most seen
/// (S2 with a spread: 53; a 17-corner fit: 258), for the estimate of its time.
const LOOP_PASSES: (f64, f64) = (50.0, 260.0);

/// `x` seconds as the estimates print them: two significant digits.
fn seconds(x: f64) -> String {
    format!("{} s", crate::numfmt::sig(x, 2))
}

/// [`design`] with a progress bar and estimates ([`Watch`]); the same design, bit for
/// bit.
pub fn design_watched(
    base: &Rig,
    uncertainty: &Uncertainty,
    req: &DesignRequest,
    watch: Watch,
) -> Result<Design, Error> {
    let t0 = Instant::now();
    let mut scenarios = uncertainty.scenarios(base)?;
    check_target(&scenarios, req)?;
    let target = req.target;
    let nominal_rig = scenarios[0].rig;
    let search_opts = SimOptions {
        rtol: req.sqp.rtol,
        ..Default::default()
    };
    let verify_opts = SimOptions {
        rtol: VERIFY_RTOL,
        ..Default::default()
    };
    let hold = req.hold.filter(|h| *h > 0.0);
    check_hold(&scenarios, &target, hold)?;
    let z0 =
        initial_guess_held(&nominal_rig, &target, hold, &search_opts).map_err(|e| match e {
            Error::Sim(e) => admit::failure(&scenarios[0], "under the starting law", &e),
            other => other,
        })?;
    // Every scenario must run the first simulations of the design: the full-opening run
    // of the horizon check and the starting law (whose metrics the screening reuses). A
    // scenario that cannot is pulled toward the nominal rig until it can (`admit`).
    let law0 = z0.law(&target);
    let reach_opts = SimOptions::default();
    watch.phase("scenarios");
    let t_probe = Instant::now();
    let (first_runs, pulls) = admit::admit(&mut scenarios, |rig| {
        let reach = baseline::time_to_band(rig, &target, target.horizon, &reach_opts);
        watch.ran(1);
        let reach = reach?;
        let (m, _) = evaluate_held(rig, &law0, &target, hold, &search_opts)?;
        watch.ran(1);
        Ok((reach, m))
    })?;
    // Wall time of one simulation on this machine's pool, for the estimates.
    let per_sim = t_probe.elapsed().as_secs_f64() / (2 * scenarios.len()) as f64;
    let pulled: Vec<admit::Pull> = pulls.into_iter().flatten().collect();
    if !pulled.is_empty() {
        // A pulled point has new pressures at rest.
        check_target(&scenarios, req)?;
    }
    let reach: Vec<Option<f64>> = first_runs.iter().map(|r| r.0).collect();
    check_reach(&scenarios, &reach, &target)?;
    let polish = SqpSettings {
        rtol: VERIFY_RTOL,
        max_iter: 12,
        delta0: 0.3,
        ..req.sqp
    };
    // The law a loop accepts is verified once: the loop's own acceptance test, the check
    // for scenarios to add and the final outcomes all ask about the same vector, so the
    // last verification is kept (same simulations, same bits).
    let last_verified: std::sync::Mutex<Option<([f64; problem::N_VARS], Vec<ScenarioOutcome>)>> =
        std::sync::Mutex::new(None);
    let verify_time = std::sync::Mutex::new(0.0f64);
    let verify = |z: &DesignVector| -> Result<(Vec<ScenarioOutcome>, bool), Error> {
        let key = z.to_array();
        if let Some((k, o)) = last_verified.lock().expect("verification memo").as_ref() {
            if k.iter().zip(&key).all(|(a, b)| a.to_bits() == b.to_bits()) {
                return Ok((o.clone(), false));
            }
        }
        let tv = Instant::now();
        let o = outcomes(
            &scenarios,
            &z.law(&target),
            &target,
            &req.limits,
            hold,
            &verify_opts,
            false,
        )?;
        *verify_time.lock().expect("verification time") = tv.elapsed().as_secs_f64();
        *last_verified.lock().expect("verification memo") = Some((key, o.clone()));
        Ok((o, true))
    };
    // Design for the scenarios that matter; verify on all of them, and add the ones the
    // law fails (cutting planes) until it passes everywhere or nothing is left to add.
    let first_metrics: Vec<Option<Metrics>> = first_runs.iter().map(|r| Some(r.1)).collect();
    let mut active = screen_metrics(&first_metrics, &target, &req.margins);
    let per_pass = per_sim * active.len() as f64;
    let (lo, hi) = (per_pass * LOOP_PASSES.0, per_pass * LOOP_PASSES.1);
    if hi > LONG_WORK_S {
        watch.say(&format!(
            "design: about {} to {} for {} of {} scenarios over a {} s horizon; `horizon` {} takes about {} to {}",
            seconds(lo),
            seconds(hi),
            active.len(),
            scenarios.len(),
            target.horizon,
            crate::numfmt::sig(target.horizon / 10.0, 2),
            seconds(lo / 10.0),
            seconds(hi / 10.0)
        ));
    }
    watch.phase("QP loop");
    let mut z = z0;
    let mut stats: Option<SqpStats> = None;
    // Each round starts from the last round's solution and curvature (sqp::solve_warm).
    let mut curvature: Option<sqp::Curvature> = None;
    let vector = loop {
        let sub: Vec<RigScenario> = active.iter().map(|&i| scenarios[i].clone()).collect();
        let problem = Problem {
            target,
            limits: req.limits,
            margins: req.margins,
            scenarios: &sub,
            hold,
        };
        let (v, st) = sqp::solve_and_polish_warm(
            &problem,
            z,
            &req.sqp,
            Some(polish),
            |z| {
                let (o, ran) = verify(z)?;
                if ran {
                    watch.ran(scenarios.len());
                }
                Ok(o.iter().all(|o| o.passes()))
            },
            watch.bar,
            &mut curvature,
        )?;
        match &mut stats {
            Some(s) => s.absorb(st),
            None => stats = Some(st),
        }
        watch.phase("verification");
        let (verified, ran) = verify(&v)?;
        if ran {
            watch.ran(scenarios.len());
        }
        let failing: Vec<usize> = verified
            .iter()
            .enumerate()
            .filter(|(i, o)| !o.passes() && !active.contains(i))
            .map(|(i, _)| i)
            .collect();
        if failing.is_empty() {
            break v;
        }
        active.extend(failing);
        active.sort_unstable();
        z = v;
    };
    let sqp_stats = stats.expect("one round at least");
    let designed_for: Vec<String> = active.iter().map(|&i| scenarios[i].name.clone()).collect();
    let law = vector.law(&target);
    let (outs, ran) = verify(&vector)?;
    if ran {
        watch.ran(scenarios.len());
    }
    let per_verify = *verify_time.lock().expect("verification time") / scenarios.len() as f64;
    if let Some(bad) = outs.iter().find(|o| !o.passes()) {
        let v = &bad.violations[0];
        let also = if bad.violations.len() > 1 {
            format!(
                " (also: {})",
                bad.violations[1..]
                    .iter()
                    .map(Violation::to_string)
                    .collect::<Vec<_>>()
                    .join("; ")
            )
        } else {
            String::new()
        };
        let others = outs.iter().filter(|o| !o.passes()).count() - 1;
        let held = match hold {
            Some(t) => {
                let (name, h) = outs
                    .iter()
                    .filter_map(|o| o.metrics.hold.map(|h| (&o.name, h.held)))
                    .fold(
                        (&bad.name, f64::INFINITY),
                        |a, b| if b.1 < a.1 { b } else { a },
                    );
                format!(
                    "; with `hold` {t} s the best design holds ±tol {} s after the lock (scenario '{name}')",
                    crate::numfmt::sig(if h.is_finite() { h } else { 0.0 }, 3)
                )
            }
            None => String::new(),
        };
        return Err(InputError::new(format!(
            "no throttle law found that meets every constraint: in scenario '{}' the best design has {v}{also}{}{held}; {}",
            bad.name,
            if others > 0 { format!(", and {others} more scenario(s) fail") } else { String::new() },
            hint(v)
        ))
        .into());
    }
    let mut timing = Timing {
        design_s: t0.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let baseline = if req.baseline {
        watch.phase("baseline");
        let tb = Instant::now();
        let b = baseline::search(
            &nominal_rig,
            &target,
            &req.limits,
            &search_opts,
            &verify_opts,
        )?;
        let out = match b {
            Some(b) => BaselineOutcome {
                scenarios: outcomes(
                    &scenarios,
                    &b.law,
                    &target,
                    &req.limits,
                    hold,
                    &verify_opts,
                    true,
                )?,
                law: Some(b.law),
                search: Some(b.search),
            },
            None => BaselineOutcome {
                law: None,
                search: None,
                scenarios: vec![],
            },
        };
        timing.baseline_s = tb.elapsed().as_secs_f64();
        Some(out)
    } else {
        None
    };
    let mut notes = uncertainty.notes();
    notes.extend(pulled.iter().map(admit::Pull::note));
    let monte_carlo = if req.monte_carlo > 0 {
        let tm = Instant::now();
        let rigs = uncertainty.sample(base, req.monte_carlo, req.seed)?;
        let est = per_verify * rigs.len() as f64;
        if est > LONG_WORK_S {
            watch.say(&format!(
                "monte carlo: about {} for {} draws; `monte_carlo` {} takes about {}",
                seconds(est),
                rigs.len(),
                rigs.len() / 10,
                seconds(est / 10.0)
            ));
        }
        watch.phase("monte carlo");
        if let Some(b) = watch.bar {
            b.set_position(0);
            b.set_length(rigs.len() as u64);
        }
        let mc = monte_carlo_watched(&rigs, &law, &target, hold, &verify_opts, &watch)?;
        timing.monte_carlo_s = tm.elapsed().as_secs_f64();
        Some(MonteCarlo {
            seed: req.seed,
            ..mc
        })
    } else {
        None
    };
    Ok(Design {
        request: req.clone(),
        nominal_rig,
        uncertainty_kind: uncertainty.kind(),
        notes,
        pulled,
        drift: vec![],
        oil_temp_c: None,
        forced: None,
        scenarios,
        vector,
        law,
        outcomes: outs,
        sqp: sqp_stats,
        designed_for,
        baseline,
        monte_carlo,
        timing,
    })
}

/// A scenario whose outcome under the starting law differs from the nominal rig's by
/// less than this fraction of `tol` in final error (and by less than [`SCREEN_SETTLE`]
/// in settle time and the pressure margin in the pressure extremes) is left out of the
/// QP loop: it adds constraints that say what the nominal rig's already say. Sigma points
/// of a fit that determines its parameters to 0.01 % are such scenarios.
pub const SCREEN_ERROR: f64 = 0.02;
/// Settle-time difference below which a scenario is screened out, s.
pub const SCREEN_SETTLE: f64 = 1.0e-3;

/// Indices of the scenarios the QP loop designs for: the nominal rig and every scenario
/// whose outcome under `law` differs from the nominal's (see [`SCREEN_ERROR`]), or whose
/// simulation fails. Every design is verified on all scenarios, and one that fails a
/// screened-out scenario is re-designed with it ([`design`]), so screening saves
/// simulations, never a constraint.
pub fn screen(
    scenarios: &[RigScenario],
    law: &Law,
    target: &Target,
    margins: &Margins,
    opts: &SimOptions,
) -> Vec<usize> {
    let ms: Vec<Option<Metrics>> = scenarios
        .par_iter()
        .map(|s| evaluate(&s.rig, law, target, opts).ok().map(|r| r.0))
        .collect();
    screen_metrics(&ms, target, margins)
}

/// [`screen`] on metrics already simulated (`None`: the simulation failed), one per
/// scenario, nominal first.
pub fn screen_metrics(ms: &[Option<Metrics>], target: &Target, margins: &Margins) -> Vec<usize> {
    let Some(n) = ms[0] else {
        return (0..ms.len()).collect();
    };
    let differs = |m: &Metrics| {
        let settle = match (m.settle_time, n.settle_time) {
            (Some(a), Some(b)) => (a - b).abs() > SCREEN_SETTLE,
            (None, None) => false,
            _ => true,
        };
        (m.final_error - n.final_error).abs() > SCREEN_ERROR * target.tol
            || settle
            || (m.p_h_min - n.p_h_min).abs() > margins.pressure
            || (m.p_h_max - n.p_h_max).abs() > margins.pressure
            || m.locked != n.locked
    };
    (0..ms.len())
        .filter(|&i| i == 0 || ms[i].as_ref().is_none_or(differs))
        .collect()
}

/// Runs a law on many rigs and counts those that end locked within `±tol`; a rig whose
/// simulation fails is counted apart and as outside the band.
pub fn monte_carlo(
    rigs: &[Rig],
    law: &Law,
    target: &Target,
    opts: &SimOptions,
) -> Result<MonteCarlo, Error> {
    monte_carlo_watched(rigs, law, target, None, opts, &Watch::default())
}

/// [`monte_carlo`], counting each draw on the bar.
fn monte_carlo_watched(
    rigs: &[Rig],
    law: &Law,
    target: &Target,
    hold: Option<f64>,
    opts: &SimOptions,
    watch: &Watch,
) -> Result<MonteCarlo, Error> {
    let runs: Vec<Option<Metrics>> = rigs
        .par_iter()
        .map(|r| {
            let m = evaluate_held(r, law, target, hold, opts).ok().map(|x| x.0);
            watch.ran(1);
            m
        })
        .collect();
    let ms: Vec<Metrics> = runs.iter().flatten().copied().collect();
    let holds = |m: &Metrics| match hold {
        None => true,
        Some(t) => m.hold.is_some_and(|h| h.held + 1e-9 >= t),
    };
    let within = ms
        .iter()
        .filter(|m| m.final_error.abs() <= target.tol && m.locked && holds(m))
        .count();
    Ok(MonteCarlo {
        draws: rigs.len(),
        failed_simulations: rigs.len() - ms.len(),
        within_tol: within,
        fraction: if rigs.is_empty() {
            0.0
        } else {
            within as f64 / rigs.len() as f64
        },
        worst_final_error: worst_error(ms.iter().map(|m| m.final_error)),
        seed: 0,
    })
}

/// The position trace of a law on a rig at the verifying tolerance: `(t, u, y, v)`.
pub fn trace(rig: &Rig, law: &Law, target: &Target) -> Result<Vec<(f64, f64, f64, f64)>, Error> {
    let opts = SimOptions {
        rtol: VERIFY_RTOL,
        ..Default::default()
    };
    let (_, r) = evaluate(rig, law, target, &opts)?;
    let s = &r.samples;
    Ok((0..s.t.len())
        .map(|k| (s.t[k], s.u[k], s.x[k][Y], s.x[k][1]))
        .collect())
}
