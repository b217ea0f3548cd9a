//! Replaying a measured trace: its recorded throttle opening becomes the input of a
//! simulation whose output is compared with the recorded channels.
//!
//! Both ways run the simulator's own segment loop (`simulate::drive`) and differ only in
//! how they step through a piece:
//!
//! * **adaptive** — exactly the integration [`crate::simulate::simulate`] performs for a
//!   `profile` law without a stop trigger (the same loop and integrator, so the results
//!   agree bit for bit; a test checks it), which also records the accepted step sizes as
//!   a [`StepPlan`];
//! * **frozen** — the same integration with the steps of a recorded plan and no error
//!   control. The solution of a one-step method on a fixed step sequence is a smooth
//!   function of the parameters, so finite differences of frozen runs against the
//!   adaptive nominal run differentiate the discrete solution itself ("internal
//!   numerical differentiation", Bock 1981): no step-size-selection noise. Their
//!   accuracy is then that of the integration itself (a few 1e-6 at rtol 1e-10, against
//!   a 1e-11 reference), where differences of independent adaptive runs stay at ~1e-3
//!   even at rtol 1e-8 (measured in `tests/fit.rs`).
//!
//! End stops are events in both drivers; a frozen run lands on them by Newton iteration on
//! the last step of the piece, so the event time, too, moves smoothly with the parameters.
//! A frozen run whose event structure differs from the plan's (an end stop reached one
//! piece earlier, say) reports [`Frozen::Mismatch`]; the caller falls back to an adaptive
//! run.

use crate::error::{InputError, InputErrorKind, SimError};
use crate::integrator::{rodas4_step, Advance, EventSet, Integrator, Stats, Step, System};
use crate::law::{merge_collinear, Law, Schedule};
use crate::model::{Model, State};
use crate::params::Rig;
use crate::sensitivity::JumpShift;
use crate::simulate::{drive, Chambers, Events, Segment, Stepper};
use crate::simulate::{simulate_supplied, tolerances, SimOptions, SimResult, Start};
use crate::trace::{Channel, Trace};

/// The input of a replay: the throttle knots (time from the trace's first sample), the
/// sample times (shifted the same way) and the valve position.
#[derive(Debug, Clone)]
pub struct ReplayInput {
    /// Piecewise-linear opening `(t, u)`, collinear knots merged, with the isolated
    /// jumps at [`ReplayInput::phase`] (see [`CommandReplay`]).
    pub knots: Vec<(f64, f64)>,
    /// Sample times from 0.
    pub times: Vec<f64>,
    /// Time of the trace's first sample (subtracted from every time).
    pub t_shift: f64,
    /// Directional valve, from the trace's `# valve` metadata.
    pub valve: i8,
    /// How the pneumatic chambers stood at the first sample, from `# chambers`.
    pub chambers: Chambers,
    /// How the logged command is read between samples (`# throttle_replay`).
    pub replay: CommandReplay,
    /// The logged command `(t, u)` from 0, what [`ReplayInput::law_at`] rebuilds the
    /// knots from at another phase.
    pub samples: Vec<(f64, f64)>,
    /// The isolated jumps of the logged command (none for `linear`).
    pub jumps: Vec<CommandJump>,
    /// The command phase of `knots`: `None` without jumps.
    pub phase: Option<f64>,
    /// The drop of the supply the trace logged at the valve (its `p_s` channel) below
    /// the channel's level at rest, from 0, linear between samples as the command is:
    /// the replay feeds the chamber from `p_a` minus it instead of the rig's modelled
    /// supply (docs/effects.md, "Supply droop"; [`supply_drop`]). `None` without the
    /// channel (or with no value in it).
    pub supply: Option<Schedule>,
    /// Whether the trace logs a supply, and how the replay takes it (`# supply_replay`):
    /// `None` without a `p_s` channel; [`SupplyReplay::Auto`] replays it like `Logged`
    /// (the fit's entry points choose between the two by likelihood and hand the chosen
    /// one down, [`crate::fit::selection::entry`]).
    pub supply_replay: Option<SupplyReplay>,
}

impl ReplayInput {
    /// The replay input of a trace; an error (naming the file) if the trace has no
    /// `throttle_u` column, no throttle value at all, or a bad `# valve`. The isolated
    /// jumps sit at the phase the trace's `# throttle_replay` names (`auto`: at the start
    /// value of the fitted phase, [`PHASE_START`]).
    pub fn from_trace(trace: &Trace) -> Result<ReplayInput, InputError> {
        let src = &trace.source;
        let Some(u) = trace.channel(Channel::Throttle) else {
            return Err(InputError::new(format!(
                "{src}: no throttle_u column: a fit replays the recorded throttle opening, so \
                 every trace needs one"
            )));
        };
        if trace.is_empty() {
            return Err(InputError::new(format!("{src}: the trace has no samples")));
        }
        let t_shift = trace.time[0];
        let samples: Vec<(f64, f64)> = trace
            .time
            .iter()
            .zip(u)
            .filter_map(|(&t, u)| u.map(|u| (t - t_shift, u)))
            .collect();
        if samples.is_empty() {
            return Err(InputError::new(format!(
                "{src}: column 'throttle_u' has no value: the trace cannot be replayed"
            ))
            .with_kind(InputErrorKind::NotReplayable));
        }
        let replay = CommandReplay::of(trace)?;
        let jumps = match replay {
            CommandReplay::Linear => vec![],
            _ => isolated_jumps(&samples),
        };
        let phase = (!jumps.is_empty()).then(|| replay.fixed_phase().unwrap_or(PHASE_START));
        let supply_replay = SupplyReplay::of(trace)?;
        let supply = match supply_replay {
            Some(SupplyReplay::Modelled) | None => None,
            Some(SupplyReplay::Auto | SupplyReplay::Logged) => {
                supply_drop(trace, t_shift).map(Schedule::new)
            }
        };
        let mut input = ReplayInput {
            supply,
            supply_replay,
            knots: vec![],
            times: trace.time.iter().map(|&t| t - t_shift).collect(),
            t_shift,
            valve: trace.valve()?,
            chambers: trace.chambers()?,
            replay,
            samples,
            jumps,
            phase,
        };
        input.knots = input.knots_at(phase);
        Ok(input)
    }

    /// The isolated jumps as the replay at `phase` places them, with `dτ/dφ`: what the
    /// sensitivity of the command phase moves ([`crate::sensitivity::Column::Phase`]).
    pub fn jump_shifts(&self, phase: f64) -> Vec<JumpShift> {
        self.jumps
            .iter()
            .map(|j| JumpShift {
                t: j.instant(phase).clamp(j.t_before, j.t_after),
                dt_dcol: -j.period(),
                u_before: j.u_before,
                u_after: j.u_after,
            })
            .collect()
    }

    /// Whether the trace's command phase is a fitted coordinate: `auto` with at least one
    /// isolated jump (a trace without one has no phase to estimate).
    pub fn phase_is_free(&self) -> bool {
        self.replay == CommandReplay::Auto && !self.jumps.is_empty()
    }

    /// The same input with its jumps at `phase` (the fitted phase of a FIT.json trace, or
    /// a trial value of the fit); unchanged without jumps.
    pub fn with_phase(mut self, phase: f64) -> ReplayInput {
        if !self.jumps.is_empty() {
            self.phase = Some(phase);
            self.knots = self.knots_at(self.phase);
        }
        self
    }

    /// The knots with the isolated jumps at `phase` (every change linear without one).
    fn knots_at(&self, phase: Option<f64>) -> Vec<(f64, f64)> {
        let knots = match phase {
            Some(phi) if !self.jumps.is_empty() => jump_knots(&self.samples, &self.jumps, phi),
            _ => self.samples.clone(),
        };
        merge_collinear(&knots, 1e-12)
    }

    /// The replayed throttle as a `profile` law without a stop trigger.
    pub fn law(&self) -> Law {
        Law::Profile {
            knots: self.knots.clone(),
            stop: None,
        }
    }

    /// The replayed throttle with the jumps at `phase` (`None`: at [`ReplayInput::phase`]).
    pub fn law_at(&self, phase: Option<f64>) -> Law {
        match phase {
            Some(phi) if self.phase.is_some() && Some(phi) != self.phase => Law::Profile {
                knots: self.knots_at(Some(phi)),
                stop: None,
            },
            _ => self.law(),
        }
    }
}

/// Knots at which the supply pressure is linear in between: a logged supply changes
/// smoothly (a line's pressure), so kinks within this of the line through their
/// neighbours are none, Pa (a millionth of a pascal: far below any sensor's step).
const SUPPLY_COLLINEAR: f64 = 1e-6;

/// The logged supply's drop `(t − t_shift, level − p_s)` below its level at rest
/// ([`crate::trace::supply::rest_level`]), the reading smoothed first
/// ([`crate::trace::supply::smoothed`]); collinear knots merged; `None` without a `p_s`
/// channel or without a value in it.
///
/// Why a drop and not the pressure itself: a supply sensor reads with an offset like
/// every pressure sensor, and the supply at rest is what the rig's `p_a` already is (the
/// settled start is at it). Fed with the raw reading, a 1 kPa offset moves the driving
/// force by `1 kPa · s_p` for the whole run, and on a valve-switch run of the
/// documentation's test rig it biased `c_eta` by 4 % (docs/effects.md).
///
/// Replayed at its sample times, as the command is: with a sensor delay the supply
/// sensor reads late like the chamber sensors, and the replay does not shift it (a
/// delay of a few ms beside a supply line's tens of ms).
pub fn supply_drop(trace: &Trace, t_shift: f64) -> Option<Vec<(f64, f64)>> {
    let ps = trace.channel(Channel::Supply)?;
    let logged: Vec<(f64, f64)> = trace
        .time
        .iter()
        .zip(ps)
        .filter_map(|(&t, p)| p.map(|p| (t - t_shift, p)))
        .collect();
    if logged.is_empty() {
        return None;
    }
    let settled = matches!(trace.chambers(), Ok(Chambers::Settled));
    let raw: Vec<f64> = logged.iter().map(|k| k.1).collect();
    let level = crate::trace::supply::rest_level(&raw, settled);
    // The reading's noise would enter the fed chamber as the plant's supply: smoothed
    // first, zero-phase, at the bandwidth its own noise leaves (docs/effects.md).
    let logged = crate::trace::supply::smoothed(logged);
    let knots: Vec<(f64, f64)> = logged.iter().map(|&(t, p)| (t, level - p)).collect();
    Some(merge_collinear(&knots, SUPPLY_COLLINEAR))
}

/// How a fit takes a supply pressure the trace logged (its `p_s` channel), from the
/// trace's `# supply_replay` metadata (docs/formats.md, "How a fit reads the supply
/// pressure").
///
/// Why a choice: replayed, the reading is an input the model takes as exact, so the
/// sensor's noise that survives the smoothing (some 30 Pa rms in slow windows of a
/// 500 Pa sensor) enters the run as if it were the plant's supply. Where the supply
/// droops by kilopascals (a valve switch's choked fill) the replay is worth that noise;
/// where it droops by tens of pascals (rig E's speed run: 23 Pa) the noise is the larger
/// part, and the six-run thermal fit put each run's `c_eta` 4–13 standard errors off on
/// most seeds, where the rig's modelled supply (the droop law, or a stiff supply)
/// kept them within 2.6 (docs/effects.md, "A measured supply"). Which way a log is
/// better read is the data's to say, as the command phase is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupplyReplay {
    /// The fit replays the reading and, separately, the rig's modelled supply, and keeps
    /// the one with the lower BIC (the default).
    Auto,
    /// The reading is the supply: replayed at its samples (smoothed), `supply_droop`
    /// does not act on the trace.
    Logged,
    /// The reading is left out of the replay: the trace runs on the rig's modelled
    /// supply like a trace without the channel.
    Modelled,
}

impl SupplyReplay {
    /// The names of the choices, as the metadata spells them.
    pub const NAMES: [&'static str; 3] = ["auto", "logged", "modelled"];

    /// The trace's choice, `None` where it logs no supply; a value other than those of
    /// [`SupplyReplay::NAMES`] is an error naming the file and the key.
    pub fn of(trace: &Trace) -> Result<Option<SupplyReplay>, InputError> {
        let choice = match trace.meta(SUPPLY_REPLAY_KEY).map(str::trim) {
            None | Some("auto") => SupplyReplay::Auto,
            Some("logged") => SupplyReplay::Logged,
            Some("modelled") => SupplyReplay::Modelled,
            Some(v) => {
                return Err(InputError::for_file(
                    &*trace.source,
                    format!(
                        "metadata '{SUPPLY_REPLAY_KEY}' = '{}': expected auto, logged or modelled",
                        crate::trace::show(v)
                    ),
                )
                .with_key(SUPPLY_REPLAY_KEY))
            }
        };
        let logs = trace
            .channel(Channel::Supply)
            .is_some_and(|c| c.iter().any(Option::is_some));
        Ok(logs.then_some(choice))
    }

    /// The name as the metadata spells it.
    pub fn name(self) -> &'static str {
        match self {
            SupplyReplay::Auto => "auto",
            SupplyReplay::Logged => "logged",
            SupplyReplay::Modelled => "modelled",
        }
    }
}

/// The metadata key of [`SupplyReplay`].
pub const SUPPLY_REPLAY_KEY: &str = "supply_replay";

/// How a replay reads the logged throttle command between its samples, from the trace's
/// `# throttle_replay` metadata (docs/formats.md, "How a fit reads the throttle").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandReplay {
    /// Linear between samples, except isolated jumps, whose instant inside their sample
    /// period (the command phase) the fit estimates per trace: the default.
    Auto,
    /// Isolated jumps act from the sample that first logs the new value (phase 0): a
    /// controller that logs its own output (`# throttle_replay = zoh`).
    Zoh,
    /// Isolated jumps at the midpoint between their two samples (phase 0.5:
    /// `# throttle_replay = midpoint`, the default of earlier builds).
    Midpoint,
    /// Linear between every two samples (`# throttle_replay = linear`).
    Linear,
}

impl CommandReplay {
    /// The names of the choices, as the metadata spells them.
    pub const NAMES: [&'static str; 4] = ["auto", "zoh", "midpoint", "linear"];

    /// The trace's choice; a value other than those of [`CommandReplay::NAMES`] is an
    /// error naming the file and the key.
    pub fn of(trace: &Trace) -> Result<CommandReplay, InputError> {
        match trace.meta("throttle_replay").map(str::trim) {
            None | Some("auto") => Ok(CommandReplay::Auto),
            Some("zoh") => Ok(CommandReplay::Zoh),
            Some("midpoint") => Ok(CommandReplay::Midpoint),
            Some("linear") => Ok(CommandReplay::Linear),
            Some(v) => Err(InputError::for_file(
                &*trace.source,
                format!(
                    "metadata 'throttle_replay' = '{}': expected auto, zoh, midpoint or linear",
                    crate::trace::show(v)
                ),
            )
            .with_key("throttle_replay")),
        }
    }

    /// The name as the metadata spells it.
    pub fn name(self) -> &'static str {
        match self {
            CommandReplay::Auto => "auto",
            CommandReplay::Zoh => "zoh",
            CommandReplay::Midpoint => "midpoint",
            CommandReplay::Linear => "linear",
        }
    }

    /// The phase a fixed choice puts the jumps at (`None` for `auto`, fitted, and
    /// `linear`, which has no jumps).
    pub fn fixed_phase(self) -> Option<f64> {
        match self {
            CommandReplay::Zoh => Some(0.0),
            CommandReplay::Midpoint => Some(0.5),
            CommandReplay::Auto | CommandReplay::Linear => None,
        }
    }
}

/// Start value of a fitted command phase: the midpoint, the instant a log places a jump
/// with the least error when nothing else is known (and what earlier builds fixed).
pub const PHASE_START: f64 = 0.5;

/// An isolated jump of the logged command (see [`isolated_jumps`]): the last sample
/// with the old value and the first with the new one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandJump {
    /// Time of the last sample logging the old value, from the trace's first sample.
    pub t_before: f64,
    /// Time of the first sample logging the new value.
    pub t_after: f64,
    /// The old value.
    pub u_before: f64,
    /// The new value.
    pub u_after: f64,
}

impl CommandJump {
    /// The instant the jump acts at command phase `phi`: `t_after − φ·(t_after −
    /// t_before)`, so φ = 0 is the sample that first logs the new value (a controller
    /// logging its own output, `zoh`) and φ = 0.5 the midpoint.
    pub fn instant(&self, phi: f64) -> f64 {
        if phi == 0.5 {
            // The midpoint exactly as earlier builds computed it (`midpoint` replays the
            // same bytes).
            0.5 * (self.t_before + self.t_after)
        } else {
            self.t_after - phi * self.period()
        }
    }

    /// `dτ/dφ` of [`CommandJump::instant`]: minus the jump's sample period.
    pub fn period(&self) -> f64 {
        self.t_after - self.t_before
    }
}

/// Smallest change of the command between two samples that can be a jump (of the full
/// opening 1): far above a logger's quantisation (1e-5 in `synth`), far below any step
/// a controller makes on purpose.
pub const JUMP_MIN: f64 = 0.01;
/// A change is isolated when its neighbours change by at most this fraction of it.
pub const JUMP_ISOLATION: f64 = 0.02;

/// The isolated jumps of the logged samples `(t, u)`.
///
/// Why not simply linear: a controller's command is held between its own updates, so a
/// step in it shows in a 1 kHz log as one sample-to-sample change with no change on
/// either side. Replayed linearly, that step becomes a 1 ms ramp; a spool (and the oil
/// column behind it) responds to the jump and the ramp differently at second order, and
/// on rig D of the datasets that difference alone biased `e_oil` by 0.36 % on noise-free
/// traces, many standard errors. So an *isolated* change (at least [`JUMP_MIN`], its two
/// neighbouring changes at most [`JUMP_ISOLATION`] of it, over a gap of at most 1.5 median
/// sample periods) is replayed as a jump, somewhere in its sample period: where depends on
/// the logging set-up, not on the rig ([`CommandJump::instant`]). Every other change stays
/// linear: ramps span several samples, and a ramp shorter than one period that straddles
/// a sample shows as two changes of comparable size, which are not isolated.
pub fn isolated_jumps(samples: &[(f64, f64)]) -> Vec<CommandJump> {
    let n = samples.len();
    if n < 2 {
        return vec![];
    }
    let mut gaps: Vec<f64> = samples.windows(2).map(|w| w[1].0 - w[0].0).collect();
    gaps.sort_by(f64::total_cmp);
    let period = gaps[gaps.len() / 2];
    let change = |k: usize| samples[k + 1].1 - samples[k].1;
    let mut jumps = vec![];
    for k in 0..n - 1 {
        let d = change(k);
        let before = if k > 0 { change(k - 1).abs() } else { 0.0 };
        let after = if k + 2 < n { change(k + 1).abs() } else { 0.0 };
        let (t0, u0) = samples[k];
        let (t1, u1) = samples[k + 1];
        let isolated = d.abs() >= JUMP_MIN
            && before <= JUMP_ISOLATION * d.abs()
            && after <= JUMP_ISOLATION * d.abs()
            && t1 - t0 <= 1.5 * period;
        if isolated {
            jumps.push(CommandJump {
                t_before: t0,
                t_after: t1,
                u_before: u0,
                u_after: u1,
            });
        }
    }
    jumps
}

/// The knots through the logged `samples` with each of `jumps` (found by
/// [`isolated_jumps`] on the same samples) a jump at command phase `phi` and every other
/// change linear (not yet merged).
pub fn jump_knots(samples: &[(f64, f64)], jumps: &[CommandJump], phi: f64) -> Vec<(f64, f64)> {
    let mut knots = Vec::with_capacity(samples.len() + 2 * jumps.len());
    let mut next = jumps.iter().peekable();
    knots.push(samples[0]);
    for w in samples.windows(2) {
        let ((t0, u0), (t1, u1)) = (w[0], w[1]);
        if let Some(j) = next.next_if(|j| j.t_before == t0) {
            // At φ = 1 the jump sits on the earlier sample, at φ = 0 on the later one.
            let tau = j.instant(phi).clamp(t0, t1);
            knots.push((tau, u0));
            knots.push((tau, u1));
        }
        knots.push((t1, u1));
    }
    knots
}

/// The knots of the command with every isolated jump at the midpoint between its two
/// samples (`# throttle_replay = midpoint`).
pub fn command_knots(samples: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if samples.len() < 2 {
        return samples.to_vec();
    }
    jump_knots(samples, &isolated_jumps(samples), 0.5)
}

/// The throttle law a fit replays for `trace` (its `throttle_u` column as a `profile`
/// law, times from the first sample, no stop trigger).
pub fn replay_law(trace: &Trace) -> Result<Law, InputError> {
    Ok(ReplayInput::from_trace(trace)?.law())
}

/// The model's trace under the recorded throttle, from `y0`, at the fit's default
/// tolerance: samples at the trace's times (shifted to start at 0). A trace that cannot
/// be replayed (no `throttle_u`) gives a [`SimError::NonPhysical`] at `t = 0` whose text
/// names the file; [`replay_law`] reports it as an input error instead.
pub fn replay(rig: &Rig, trace: &Trace, y0: f64) -> Result<SimResult, SimError> {
    replay_with(
        rig,
        trace,
        y0,
        &SimOptions {
            rtol: crate::fit::vocabulary::settings::DEFAULT_FIT_RTOL,
            ..Default::default()
        },
    )
}

/// [`replay`] with explicit integration options.
pub fn replay_with(
    rig: &Rig,
    trace: &Trace,
    y0: f64,
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    replay_at(rig, trace, y0, None, opts)
}

/// [`replay_with`] with the trace's isolated jumps at command phase `phase` (a fitted
/// phase, FIT.json's `command_phase`; `None`: the phase the trace's `# throttle_replay`
/// names, [`PHASE_START`] for `auto`): how a fitted trace is replayed again.
pub fn replay_at(
    rig: &Rig,
    trace: &Trace,
    y0: f64,
    phase: Option<f64>,
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    let input = ReplayInput::from_trace(trace).map_err(|e| SimError::NonPhysical {
        t: 0.0,
        why: e.to_string(),
    })?;
    simulate_supplied(
        rig,
        &input.law_at(phase),
        input.supply.as_ref(),
        Start::new(y0, input.valve).with_chambers(input.chambers),
        &input.times,
        opts,
    )
}

/// The model's trace of a fitted trace `tf` (a FIT.json record) under the recorded
/// throttle, replayed as the fit replayed it: from its fitted `y0`, under the
/// `throttle_replay` it recorded and at its fitted (or fixed) command phase, at the
/// fit's default tolerance. Every later use of a fitted trace (the plot, the batch's
/// curves) goes through it, so that none replays the jumps elsewhere than the fit did.
pub fn replay_fitted(
    rig: &Rig,
    trace: &Trace,
    tf: &crate::fit::vocabulary::records::TraceFit,
) -> Result<SimResult, SimError> {
    let mut trace = std::borrow::Cow::Borrowed(trace);
    if CommandReplay::NAMES.contains(&tf.throttle_replay.as_str()) {
        trace
            .to_mut()
            .set_meta("throttle_replay", tf.throttle_replay.as_str());
    }
    let phase = tf.command_phase.is_finite().then_some(tf.command_phase);
    let opts = SimOptions {
        rtol: crate::fit::vocabulary::settings::DEFAULT_FIT_RTOL,
        ..Default::default()
    };
    replay_at(rig, &trace, tf.y0, phase, &opts)
}

/// How one integration piece (between kinks, or ending at an event) ended.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PieceEnd {
    /// Reached the segment's end time.
    Reached,
    /// Event `k` of the piece's event list fired.
    Event(usize),
}

#[derive(Debug, Clone, PartialEq)]
struct Piece {
    /// Start time of the piece in the nominal run.
    t0: f64,
    /// End time of the piece in the nominal run (a segment's end moves with a jump of the
    /// command when the command phase is perturbed).
    t1: f64,
    /// Accepted step sizes.
    steps: Vec<f64>,
    end: PieceEnd,
}

/// The accepted steps of an adaptive replay, piece by piece, for frozen replays.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepPlan {
    pieces: Vec<Piece>,
}

impl StepPlan {
    /// Number of accepted steps.
    pub fn n_steps(&self) -> usize {
        self.pieces.iter().map(|p| p.steps.len()).sum()
    }
}

/// Why a frozen run could not follow its plan.
#[derive(Debug, Clone, PartialEq)]
pub enum Frozen {
    /// The event structure differs from the plan's (or a fixed step failed): rerun
    /// adaptively.
    Mismatch,
    /// The simulation failed.
    Sim(SimError),
}

/// Model states at the sample times, with the integrator's work.
#[derive(Debug, Clone)]
pub struct ReplayOutput {
    /// States at the sample times.
    pub x: Vec<State>,
    /// Integrator work.
    pub stats: Stats,
}

/// Which driver a run uses.
enum Mode<'p> {
    Adaptive(Box<Integrator<6>>, StepPlan),
    Frozen(&'p StepPlan, usize, Stats),
}

impl ReplayInput {
    /// Adaptive replay (as `simulate` would do it) that records its step plan, the
    /// isolated jumps at command phase `phase` (`None`: at [`ReplayInput::phase`]).
    pub fn run_adaptive(
        &self,
        rig: &Rig,
        y0: f64,
        phase: Option<f64>,
        opts: &SimOptions,
    ) -> Result<(ReplayOutput, StepPlan), SimError> {
        let integ = Integrator::new(tolerances(rig, opts), 1e-4);
        let mut mode = Mode::Adaptive(Box::new(integ), StepPlan::default());
        let x = self.drive(rig, y0, phase, &mut mode).map_err(|e| match e {
            Frozen::Sim(e) => e,
            Frozen::Mismatch => unreachable!("adaptive runs have no plan to mismatch"),
        })?;
        match mode {
            Mode::Adaptive(integ, plan) => Ok((
                ReplayOutput {
                    x,
                    stats: integ.stats,
                },
                plan,
            )),
            Mode::Frozen(..) => unreachable!(),
        }
    }

    /// Frozen replay on the steps of `plan` (no error control), the jumps at `phase`.
    pub fn run_frozen(
        &self,
        rig: &Rig,
        y0: f64,
        phase: Option<f64>,
        plan: &StepPlan,
    ) -> Result<ReplayOutput, Frozen> {
        let mut mode = Mode::Frozen(plan, 0, Stats::default());
        let x = self.drive(rig, y0, phase, &mut mode)?;
        let Mode::Frozen(_, used, stats) = mode else {
            unreachable!()
        };
        if used != plan.pieces.len() {
            return Err(Frozen::Mismatch);
        }
        Ok(ReplayOutput { x, stats })
    }

    fn drive(
        &self,
        rig: &Rig,
        y0: f64,
        phase: Option<f64>,
        mode: &mut Mode<'_>,
    ) -> Result<Vec<State>, Frozen> {
        let model = Model::new(*rig, self.valve);
        let start = Start::new(y0, self.valve).with_chambers(self.chambers);
        let mut out: Vec<State> = Vec::with_capacity(self.times.len());
        drive(
            &model,
            &self.law_at(phase),
            self.supply.as_ref(),
            start,
            &self.times,
            mode,
            &mut |_, _, x| out.push(*x),
        )?;
        Ok(out)
    }
}

impl From<SimError> for Frozen {
    fn from(e: SimError) -> Frozen {
        Frozen::Sim(e)
    }
}

/// The fit's two ways through a piece: adaptive steps, recorded into the plan, or the
/// plan's steps replayed.
impl Stepper for Mode<'_> {
    type Error = Frozen;
    fn piece(
        &mut self,
        seg: &Segment<'_>,
        events: &Events<'_>,
        t: &mut f64,
        x: &mut State,
        t_seg: f64,
        emit: &mut dyn FnMut(&Step<6>),
    ) -> Result<Advance, Frozen> {
        match self {
            Mode::Adaptive(integ, plan) => {
                let t0 = *t;
                let mut steps = vec![];
                let r = integ.advance(seg, t, x, t_seg, events, &mut |s| {
                    steps.push(s.h);
                    emit(s)
                })?;
                plan.pieces.push(Piece {
                    t0,
                    t1: *t,
                    steps,
                    end: match r {
                        Advance::Reached => PieceEnd::Reached,
                        Advance::Event(k) => PieceEnd::Event(k),
                    },
                });
                Ok(r)
            }
            Mode::Frozen(plan, used, stats) => {
                let piece = plan.pieces.get(*used).ok_or(Frozen::Mismatch)?;
                *used += 1;
                frozen_piece(seg, events, piece, t, x, t_seg, stats, emit)
            }
        }
    }
}

/// Follows one recorded piece with fixed steps. A piece that ended at its segment's end
/// keeps its steps (scaled to the piece's length if its start or end moved: an event
/// before it, a jump of the command at a perturbed phase); one that ended at an event
/// keeps all but its last step, whose length Newton's method fits to the event.
#[allow(clippy::too_many_arguments)]
fn frozen_piece(
    seg: &Segment<'_>,
    events: &Events<'_>,
    piece: &Piece,
    t: &mut f64,
    x: &mut State,
    t_seg: f64,
    stats: &mut Stats,
    emit: &mut dyn FnMut(&Step<6>),
) -> Result<Advance, Frozen> {
    let n = piece.steps.len();
    if n == 0 {
        return Err(Frozen::Mismatch);
    }
    let crossed = |s: &Step<6>| (0..events.len()).any(|k| events.g(k, &s.x1) >= 0.0);
    let step = |t: f64, x: &State, h: f64, stats: &mut Stats| -> Result<Step<6>, Frozen> {
        if h.is_nan() || h <= 0.0 || !h.is_finite() {
            return Err(Frozen::Mismatch);
        }
        stats.steps += 1;
        rodas4_step(seg, t, x, h, stats).ok_or(Frozen::Mismatch)
    };
    // A recorded step, which must not cross an event.
    let fixed = |t: f64, x: &State, h: f64, stats: &mut Stats| -> Result<Step<6>, Frozen> {
        let s = step(t, x, h, stats)?;
        if crossed(&s) {
            return Err(Frozen::Mismatch);
        }
        Ok(s)
    };
    // A step kept: handed on, and the run moved to its end at `t_end`.
    let mut keep = |s: &Step<6>, t_end: f64, t: &mut f64, x: &mut State| {
        emit(s);
        *t = t_end;
        *x = s.x1;
        seg.flush(x);
    };
    match piece.end {
        PieceEnd::Reached => {
            // Exactly 1 where neither end moved, so such a piece is followed bit for bit.
            let nominal = piece.t1 - piece.t0;
            let factor = if nominal <= 0.0 {
                1.0
            } else {
                (t_seg - *t) / nominal
            };
            for (i, &h) in piece.steps.iter().enumerate() {
                let last = i + 1 == n;
                let h = if last { t_seg - *t } else { h * factor };
                let s = fixed(*t, x, h, stats)?;
                keep(&s, if last { t_seg } else { s.t1() }, t, x);
            }
            Ok(Advance::Reached)
        }
        PieceEnd::Event(k) => {
            if k >= events.len() {
                return Err(Frozen::Mismatch);
            }
            for &h in &piece.steps[..n - 1] {
                let s = fixed(*t, x, h, stats)?;
                keep(&s, s.t1(), t, x);
            }
            // Newton on the length of the last step: g_k(x(t + h)) = 0, iterated to
            // rounding level so that the landing time is a smooth function of the rig.
            let mut h = piece.steps[n - 1];
            let mut landed = None;
            for _ in 0..16 {
                if h <= 0.0 || *t + h > t_seg {
                    return Err(Frozen::Mismatch);
                }
                let s = step(*t, x, h, stats)?;
                let g = events.g(k, &s.x1);
                let f = seg.rhs(s.t1(), &s.x1);
                stats.rhs += 1;
                let gd = events.g_dot(k, &s.x1, &f);
                let dt = if gd.abs() > 0.0 { -g / gd } else { 0.0 };
                let scale = 1.0 + t.abs();
                if dt.abs() <= 1e-12 * scale {
                    landed = Some(s);
                }
                if dt.abs() <= 4.0 * f64::EPSILON * scale {
                    break;
                }
                h += dt;
            }
            let s = landed.ok_or(Frozen::Mismatch)?;
            if (0..events.len()).any(|j| j != k && events.g(j, &s.x1) >= 0.0) {
                return Err(Frozen::Mismatch);
            }
            keep(&s, s.t1(), t, x);
            Ok(Advance::Event(k))
        }
    }
}

/// The model's value of a channel in a state (`None` for channels the model does not
/// output as a state: time and throttle).
pub fn channel_value(c: Channel, x: &State) -> Option<f64> {
    c.state_index().map(|i| x[i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{PP1, PP2, Y};
    use crate::record::sim_trace;
    use crate::simulate::{sample_times, simulate};

    fn profile_trace(valve: i8, y0: f64, t_end: f64, u: impl Fn(f64) -> f64) -> Trace {
        let times = sample_times(t_end, 1000.0);
        let knots: Vec<(f64, f64)> = times.iter().map(|&t| (t, u(t))).collect();
        let law = Law::Profile { knots, stop: None };
        let start = Start::new(y0, valve);
        let rig = Rig::reference();
        let res = simulate(&rig, &law, start, &times, &SimOptions::default()).unwrap();
        sim_trace("t.csv", &rig, &law, start, &res)
    }

    #[test]
    fn adaptive_replay_is_simulate_bit_for_bit_and_frozen_repeats_it() {
        // Fast run into the top end stop: pieces end at kinks and at an event.
        let tr = profile_trace(1, 0.3, 2.5, |t| (t * 10.0).min(1.0));
        let input = ReplayInput::from_trace(&tr).unwrap();
        let rig = Rig::reference();
        let opts = SimOptions {
            rtol: 1e-7,
            ..Default::default()
        };
        let (out, plan) = input.run_adaptive(&rig, 0.3, None, &opts).unwrap();
        let sim = replay_with(&rig, &tr, 0.3, &opts).unwrap();
        assert_eq!(out.x, sim.samples.x);
        assert!(sim
            .events
            .iter()
            .any(|e| e.kind == crate::simulate::EventKind::EndStop));
        let frozen = input.run_frozen(&rig, 0.3, None, &plan).unwrap();
        assert_eq!(frozen.x, out.x);
        // A perturbed frozen run stays close to an adaptive one at the perturbed rig.
        let mut r2 = rig;
        r2.e_oil *= 1.01;
        let f2 = input.run_frozen(&r2, 0.3, None, &plan).unwrap();
        let (a2, _) = input.run_adaptive(&r2, 0.3, None, &opts).unwrap();
        let worst =
            f2.x.iter()
                .zip(&a2.x)
                .map(|(a, b)| (a[Y] - b[Y]).abs())
                .fold(0.0, f64::max);
        assert!(worst < 1e-7, "{worst}");
    }

    #[test]
    fn replay_starts_from_the_recorded_chambers_and_checks_the_precharge() {
        // A valve-switch log: the adaptive replay equals simulate from the same start.
        let times = sample_times(0.6, 1000.0);
        let knots = vec![(0.0, 0.0), (0.3, 0.0), (0.4, 0.5)];
        let law = Law::Profile { knots, stop: None };
        let start = Start::new(0.05, 1).with_chambers(Chambers::Reversed);
        let rig = Rig::reference();
        let res = simulate(&rig, &law, start, &times, &SimOptions::default()).unwrap();
        let tr = sim_trace("sw.csv", &rig, &law, start, &res);
        let input = ReplayInput::from_trace(&tr).unwrap();
        assert_eq!(input.chambers, Chambers::Reversed);
        let (out, _) = input
            .run_adaptive(&rig, 0.05, None, &SimOptions::default())
            .unwrap();
        assert_eq!(out.x, res.samples.x);
        assert_eq!((out.x[0][PP1], out.x[0][PP2]), (rig.p_0, rig.p_a));
        // A precharge that cannot hold the reversed pneumatic force: an error at t = 0.
        let mut weak = rig;
        weak.p_hc = 5e4;
        match input.run_adaptive(&weak, 0.05, None, &SimOptions::default()) {
            Err(SimError::NonPhysical { t, why }) => {
                assert_eq!(t, 0.0);
                assert!(why.contains("precharge"), "{why}");
            }
            other => panic!("expected a non-physical start, got {other:?}"),
        }
    }

    #[test]
    fn an_isolated_change_becomes_a_jump_at_the_midpoint_and_ramps_stay_linear() {
        let h = 1e-3;
        let at = |k: usize| k as f64 * h;
        // A step between samples 3 and 4.
        let step: Vec<(f64, f64)> = (0..8)
            .map(|k| (at(k), if k < 4 { 0.0 } else { 0.6 }))
            .collect();
        let knots = command_knots(&step);
        let law = crate::law::Schedule::new(merge_collinear(&knots, 1e-12));
        assert_eq!(law.eval(3.4999e-3).0, 0.0);
        assert_eq!(law.eval(3.5e-3).0, 0.6);
        assert_eq!(law.eval(at(4)).0, 0.6);
        // A ramp over five samples, a ramp shorter than a period that straddles a sample
        // (two comparable changes), a change below JUMP_MIN and a jump across a gap in the
        // log all stay linear: every knot is a sample.
        let ramp: Vec<(f64, f64)> = (0..10)
            .map(|k| (at(k), (k as f64 - 2.0).clamp(0.0, 5.0) * 0.1))
            .collect();
        let short = vec![
            (at(0), 0.0),
            (at(1), 0.0),
            (at(2), 0.4),
            (at(3), 1.0),
            (at(4), 1.0),
        ];
        let tiny = vec![(at(0), 0.0), (at(1), 0.0), (at(2), 0.005), (at(3), 0.005)];
        let gap = vec![
            (at(0), 0.0),
            (at(1), 0.0),
            (at(2), 0.0),
            (at(9), 0.5),
            (at(10), 0.5),
        ];
        for samples in [ramp, short, tiny, gap] {
            assert_eq!(command_knots(&samples), samples);
        }
    }

    #[test]
    fn a_stepped_command_replays_the_spool_rig_that_logged_it() {
        // A second-order spool under a command that jumps half a sample after a DAQ
        // instant, as a controller's held output does: the replay's jump at the midpoint
        // reproduces the plant to integration accuracy; a linear 1 ms ramp does not.
        let mut rig = Rig::reference();
        rig.spool_wn = 220.0;
        rig.spool_zeta = 0.6;
        let step = |t: f64, u: f64| crate::law::SeqStep {
            trigger: crate::law::Trigger::AtTime(t),
            u,
            ramp: 0.0,
        };
        let law = Law::Sequence {
            steps: vec![step(0.1005, 0.6), step(0.4005, 0.2)],
            t_c: None,
        };
        let times = sample_times(0.7, 1000.0);
        let start = Start::new(0.02, 1);
        let opts = SimOptions {
            rtol: 1e-9,
            ..Default::default()
        };
        let truth = simulate(&rig, &law, start, &times, &opts).unwrap();
        let mut tr = sim_trace("steps.csv", &rig, &law, start, &truth);
        let worst_p = |tr: &Trace| {
            let out = replay_with(&rig, tr, 0.02, &opts).unwrap();
            out.samples
                .x
                .iter()
                .zip(&truth.samples.x)
                .map(|(a, b)| (a[crate::model::PH1] - b[crate::model::PH1]).abs())
                .fold(0.0, f64::max)
        };
        let auto = worst_p(&tr);
        tr.set_meta("throttle_replay", "linear");
        let linear = worst_p(&tr);
        assert!(auto < 1.0, "jump replay misses p_h1 by {auto} Pa");
        assert!(linear > 100.0 * auto, "linear {linear} Pa, jumps {auto} Pa");
        tr.set_meta("throttle_replay", "hold");
        let err = ReplayInput::from_trace(&tr).unwrap_err();
        assert_eq!(err.key(), Some("throttle_replay"));
    }

    #[test]
    fn the_command_phase_places_each_jump_in_its_sample_period() {
        let h = 1e-3;
        let at = |k: usize| k as f64 * h;
        // A step first logged at sample 4 and one back down first logged at sample 8.
        let samples: Vec<(f64, f64)> = (0..12)
            .map(|k| (at(k), if (4..8).contains(&k) { 0.6 } else { 0.1 }))
            .collect();
        let jumps = isolated_jumps(&samples);
        assert_eq!(jumps.len(), 2);
        assert_eq!((jumps[0].t_before, jumps[0].t_after), (at(3), at(4)));
        for phi in [0.0, 0.25, 0.5, 0.9, 1.0] {
            let law = crate::law::Schedule::new(merge_collinear(
                &jump_knots(&samples, &jumps, phi),
                1e-12,
            ));
            for (j, (before, after)) in jumps.iter().zip([(0.1, 0.6), (0.6, 0.1)]) {
                // τ = t_after − φ Δt: φ = 0 the sample that first logs the new value.
                let tau = j.t_after - phi * h;
                assert!((j.instant(phi) - tau).abs() < 1e-15, "{phi}");
                assert_eq!(law.eval(j.instant(phi)).0, after, "φ {phi}");
                assert_eq!(law.eval(j.instant(phi) - 1e-9).0, before, "φ {phi}");
            }
        }
        // The replay choices: zoh and midpoint fix the phase, auto fits it, linear has no
        // jumps; a trace without an isolated jump has no phase whatever the choice.
        let mut tr = profile_trace(1, 0.02, 0.02, |t| if t < 0.0095 { 0.0 } else { 0.5 });
        let input = |tr: &Trace| ReplayInput::from_trace(tr).unwrap();
        assert!(input(&tr).phase_is_free());
        assert_eq!(input(&tr).phase, Some(PHASE_START));
        for (name, phase) in [
            ("zoh", Some(0.0)),
            ("midpoint", Some(0.5)),
            ("linear", None),
        ] {
            tr.set_meta("throttle_replay", name);
            let i = input(&tr);
            assert_eq!((i.phase, i.phase_is_free()), (phase, false), "{name}");
            assert_eq!(i.replay.name(), name);
        }
        tr.set_meta("throttle_replay", "later");
        let e = ReplayInput::from_trace(&tr).unwrap_err().to_string();
        assert!(e.contains("expected auto, zoh, midpoint or linear"), "{e}");
        let ramp = profile_trace(1, 0.02, 0.02, |t| t * 10.0);
        assert_eq!(
            (input(&ramp).phase, input(&ramp).phase_is_free()),
            (None, false)
        );
    }

    #[test]
    fn trace_without_throttle_is_an_input_error_naming_the_file() {
        let mut tr = profile_trace(1, 0.02, 0.1, |t| t);
        tr.source = "runs/a.csv".into();
        tr.throttle = None;
        let e = replay_law(&tr).unwrap_err().to_string();
        assert!(e.starts_with("runs/a.csv: no throttle_u column"), "{e}");
        let e = replay(&Rig::reference(), &tr, 0.02)
            .unwrap_err()
            .to_string();
        assert!(e.contains("runs/a.csv"), "{e}");
    }
}
