//! The simulation driver: couples the model, a throttle law and the integrator, cuts the
//! run into segments at every kink of the law, turns position triggers and end stops into
//! located events, and samples the solution at the requested times by dense output.

use crate::error::SimError;
use crate::integrator::{Advance, EventSet, Integrator, Stats, Step, System, Tolerances};
use crate::law::{Law, LawState, Schedule};
pub use crate::model::Chambers;
use crate::model::{Jac, Model, Motion, RigLu, State, PH1, PH2, PP1, PP2, V, Y};
use crate::params::Rig;
use crate::spool::{Contact, Spool, SpoolPiece, SpoolState};
use std::cmp::Ordering::{Equal, Less};

/// Default relative tolerance. Against a run at rtol 1e-11, S2 (3 s at 1 kHz) meets 1 µm
/// in position everywhere from rtol 1e-4 on, but 100 Pa in pressure only from 2.5e-5:
/// the largest pressure error is 642 Pa at 1e-4, 150 Pa at 5e-5, 101 Pa at 3e-5, 81 Pa at
/// 2.5e-5 and 67 Pa at 2e-5 (2e-5 is the loosest of the usual 1-2-5 steps that meets
/// both). 1e-5 gives 8.5e-9 m and 34 Pa, a margin of about three in pressure for rigs
/// stiffer than the reference, with the stop instant within 2.3e-8 s (BENCHMARKS.md).
pub const DEFAULT_RTOL: f64 = 1e-5;

/// Integration settings.
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    /// Relative tolerance; absolute tolerances are this times each state's scale
    /// (stroke, 0.1 m/s, supply pressure), so components of very different magnitudes
    /// are controlled alike.
    pub rtol: f64,
    /// Accepted-step limit.
    pub max_steps: usize,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            rtol: DEFAULT_RTOL,
            max_steps: 2_000_000,
        }
    }
}

/// Where and how a run starts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Start {
    /// Initial position, m.
    pub y0: f64,
    /// Directional valve: `1` extend, `-1` retract.
    pub valve: i8,
    /// How the pneumatic chambers stand at `t = 0`.
    pub chambers: Chambers,
}

impl Start {
    /// The default start: at rest at `y0`, chambers settled for `valve`.
    pub fn new(y0: f64, valve: i8) -> Start {
        Start {
            y0,
            valve,
            chambers: Chambers::Settled,
        }
    }

    /// The same start with the chambers standing as `chambers` says.
    pub fn with_chambers(self, chambers: Chambers) -> Start {
        Start { chambers, ..self }
    }
}

/// Something that happened during a run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EventRecord {
    /// Time, s.
    pub t: f64,
    /// Position, m.
    pub y: f64,
    /// What happened.
    pub kind: EventKind,
}

/// Kinds of [`EventRecord`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum EventKind {
    /// The sensor stop fired (throttle starts closing).
    Stop,
    /// A sequence step fired.
    Step,
    /// The load hit an end stop.
    EndStop,
    /// The load left an end stop.
    Release,
}

/// Samples of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Sample times, s.
    pub t: Vec<f64>,
    /// Relative throttle opening.
    pub u: Vec<f64>,
    /// States.
    pub x: Vec<State>,
}

/// Result of a simulation.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// Samples at the requested times.
    pub samples: Samples,
    /// Integrator work.
    pub stats: Stats,
    /// Instant the sensor stop fired, if it did.
    pub t_stop: Option<f64>,
    /// State at the end of the run.
    pub final_state: State,
    /// Events in order.
    pub events: Vec<EventRecord>,
}

/// One integration segment: the command is linear in time, the spool follows it in
/// closed form ([`SpoolPiece`]), the motion mode is fixed. Shared with the fitter's replay
/// so that both integrate exactly the same system.
pub(crate) struct Segment<'a> {
    pub(crate) model: &'a Model,
    pub(crate) opening: SpoolPiece,
    pub(crate) motion: Motion,
    /// The drop of the supply a replayed trace logged, over the segment (`None`: the
    /// rig's supply).
    pub(crate) supply: Option<SupplyLine>,
}

/// The drop of a logged supply pressure below its level at rest, over one segment:
/// linear in time between two of its knots, as the command is (docs/effects.md,
/// "Supply droop"); the chamber is fed from `p_a − drop`. Every knot of the logged
/// supply is a segment boundary, so no step straddles a kink of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SupplyLine {
    t0: f64,
    p0: f64,
    /// `d(drop)/dt`, Pa/s.
    pub(crate) slope: f64,
}

impl SupplyLine {
    /// The line the schedule follows from `t` on (right-continuous at a knot).
    pub(crate) fn of(supply: &Schedule, t: f64) -> SupplyLine {
        let (p0, slope) = supply.eval(t);
        SupplyLine { t0: t, p0, slope }
    }

    /// The drop at `t`, Pa.
    #[inline]
    pub(crate) fn at(&self, t: f64) -> f64 {
        self.p0 + self.slope * (t - self.t0)
    }
}

impl Segment<'_> {
    /// The throttle opening the oil sees at `t`.
    #[inline]
    pub(crate) fn u(&self, t: f64) -> f64 {
        self.opening.opening(t).0
    }

    /// The logged supply's drop at `t` (`None`: the rig's supply).
    #[inline]
    pub(crate) fn supply_at(&self, t: f64) -> Option<f64> {
        self.supply.map(|s| s.at(t))
    }
}

/// Below this speed the load counts as still (1 pm/s: a micrometre in eleven days).
pub const REST_SPEED: f64 = 1e-12;

/// Below this rate every chamber pressure counts as settled (1 mPa/s: 0.06 Pa a minute,
/// far below any sensor's resolution).
pub const REST_PRESSURE_RATE: f64 = 1e-3;

/// A state component whose magnitude falls below this fraction of its natural scale
/// (stroke, 0.1 m/s, supply pressure: the scales of the absolute tolerances) after a step
/// is set to exactly zero ([`System::flush`]).
///
/// Why: after the lock the load's velocity decays like `exp(-29 t)` towards an exact
/// zero and reaches the subnormal range (below 2.2e-308) some 20 s later, where each
/// simulated second cost 23 times more. At 1e-30 of its scale (1e-31 m/s for the
/// velocity) a value lies 15 orders of magnitude or more below the absolute tolerance at
/// any rtol above 1e-15, and some 275 orders above the subnormal range.
pub const FLUSH_TO_ZERO: f64 = 1e-30;

impl System<6> for Segment<'_> {
    type Lu = RigLu;
    #[inline]
    fn rhs(&self, t: f64, x: &State) -> State {
        match self.supply {
            None => self.model.rhs(self.u(t), self.motion, x),
            Some(s) => self
                .model
                .rhs_supplied(self.u(t), Some(s.at(t)), self.motion, x),
        }
    }
    #[inline]
    fn jacobian(&self, t: f64, x: &State) -> (Jac, State) {
        let (u, du) = self.opening.opening(t);
        match self.supply {
            None => {
                let (j, f_u) = self.model.jacobian(u, self.motion, x);
                (j, f_u * du)
            }
            // `∂f/∂t` of a replay gains the logged supply's rate (p_s = p_a − drop).
            Some(s) => {
                let open = u > self.model.rig.spool_overlap;
                let (j, f_u, f_ps) =
                    self.model
                        .jacobian_supplied(u, open, Some(s.at(t)), self.motion, x);
                (j, f_u * du - f_ps * s.slope)
            }
        }
    }
    #[inline]
    fn admissible(&self, x: &State) -> bool {
        x[PH1] > 0.0 && x[PH2] > 0.0 && x[PP1] > 0.0 && x[PP2] > 0.0
    }
    fn diagnose(&self, x: &State) -> Option<String> {
        // A pressure heading for zero: the model has no cavitation or vacuum, so the run
        // cannot continue, and that is the rig's problem, not the integrator's.
        let near_zero = 0.05 * self.model.rig.p_0;
        let (i, name) = [(PH1, "p_h1"), (PH2, "p_h2"), (PP1, "p_p1"), (PP2, "p_p2")]
            .into_iter()
            .min_by(|a, b| x[a.0].total_cmp(&x[b.0]))?;
        if x[i] >= near_zero {
            return None;
        }
        let hint = if i == PH1 || i == PH2 {
            "the oil would cavitate: the precharge p_hc is too low for the force on the locked or braked load"
        } else {
            "the chamber would reach vacuum"
        };
        Some(format!("{name} falls to {:.0} Pa: {hint}", x[i]))
    }
    /// At rest: the throttle stays shut to the end of the segment, the load moves slower
    /// than [`REST_SPEED`] and no pressure changes faster than [`REST_PRESSURE_RATE`].
    /// With the throttle shut the locked oil column holds the load, so nothing can start
    /// it moving again within the segment (a leak or an unsettled chamber shows up as a
    /// pressure rate and keeps the normal step limit).
    ///
    /// The check costs one right-hand side (not counted in [`Stats`]) and is only made
    /// once the load is that slow with the throttle shut.
    fn at_rest(&self, t: f64, x: &State) -> bool {
        x[V].abs() < REST_SPEED && self.opening.shut() && {
            let f = self.rhs(t, x);
            // Nor would it reach REST_SPEED within a second.
            f[V].abs() < REST_SPEED
                && [PH1, PH2, PP1, PP2]
                    .iter()
                    .all(|&i| f[i].abs() < REST_PRESSURE_RATE)
        }
    }
    #[inline]
    fn flush(&self, x: &mut State) {
        let r = &self.model.rig;
        let scale = [r.stroke, 0.1, r.p_a, r.p_a, r.p_a, r.p_a];
        for (v, s) in x.iter_mut().zip(scale) {
            if v.abs() < FLUSH_TO_ZERO * s {
                *v = 0.0;
            }
        }
    }
}

/// The event functions armed in one segment (shared with the fitter's replay).
pub(crate) enum Ev {
    /// A law trigger at a position level (id as in [`LawState::position_triggers`]).
    Level { level: f64, dir: f64 },
    /// Top end stop `y = stroke`.
    Top(f64),
    /// Bottom end stop `y = 0`.
    Bottom,
    /// Force turns inward while held at the top (`dir = -1`) or bottom (`dir = 1`).
    Release(f64),
}

pub(crate) struct Events<'a> {
    pub(crate) model: &'a Model,
    pub(crate) list: Vec<Ev>,
}

impl EventSet<6> for Events<'_> {
    fn len(&self) -> usize {
        self.list.len()
    }
    #[inline]
    fn g(&self, k: usize, x: &State) -> f64 {
        match self.list[k] {
            Ev::Level { level, dir } => dir * (x[Y] - level),
            Ev::Top(c) => x[Y] - c,
            Ev::Bottom => -x[Y],
            Ev::Release(dir) => dir * self.model.static_force(x),
        }
    }
    /// The position events are screened by the range of the position over the step
    /// ([`Step::range`]): each fires where `y` reaches its level, and `g`'s sign is that of
    /// `y - level` exactly (a rounded difference keeps its sign, `dir` is ±1). The release
    /// is not screened.
    #[inline]
    fn cannot_fire(&self, k: usize, s: &Step<6>) -> bool {
        let (lo, hi) = match self.list[k] {
            Ev::Release(_) => return false,
            _ => s.range(Y),
        };
        match self.list[k] {
            Ev::Level { level, dir: 1.0 } => hi < level,
            Ev::Level { level, dir: -1.0 } => lo > level,
            Ev::Top(c) => hi < c,
            Ev::Bottom => lo > 0.0,
            _ => false,
        }
    }
    fn g_dot(&self, k: usize, _x: &State, f: &State) -> f64 {
        let r = &self.model.rig;
        match self.list[k] {
            Ev::Level { dir, .. } => dir * f[Y],
            Ev::Top(_) => f[Y],
            Ev::Bottom => -f[Y],
            Ev::Release(dir) => dir * ((f[PP1] - f[PP2]) * r.s_p - (f[PH1] - f[PH2]) * r.s_h),
        }
    }
}

/// Absolute tolerances for a rig: `rtol` times each state's natural scale.
pub fn tolerances(rig: &Rig, opts: &SimOptions) -> Tolerances<6> {
    let p = rig.p_a;
    Tolerances {
        rtol: opts.rtol,
        atol: State::new(rig.stroke, 0.1, p, p, p, p) * opts.rtol,
        h_max: 0.05,
        max_steps: opts.max_steps,
    }
}

/// The initial state of a run, or an error if the precharge cannot hold the load in
/// static balance (a hydraulic pressure at or below zero). The fit's replay starts the
/// same way.
pub(crate) fn checked_initial_state(
    model: &Model,
    y0: f64,
    chambers: Chambers,
) -> Result<State, SimError> {
    let x = model.initial_state_with(y0, chambers);
    for (i, name) in [(PH1, "p_h1"), (PH2, "p_h2")] {
        if x[i].is_nan() || x[i] <= 0.0 {
            return Err(SimError::NonPhysical {
                t: 0.0,
                why: format!(
                    "initial {name} = {:.1} Pa: the precharge p_hc is too low to hold the load in static balance",
                    x[i]
                ),
            });
        }
    }
    Ok(x)
}

/// The motion at the start: held against the end stop that the valve drives towards if
/// the run starts on it, free otherwise (the fit's replay starts the same way).
pub(crate) fn initial_motion(y0: f64, stroke: f64, valve: i8) -> Motion {
    if y0 >= stroke && valve > 0 {
        Motion::AtTop
    } else if y0 <= 0.0 && valve < 0 {
        Motion::AtBottom
    } else {
        Motion::Free
    }
}

/// Simulates `law` on `rig` from `start`, sampling at `times` (sorted, from 0).
pub fn simulate(
    rig: &Rig,
    law: &Law,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    simulate_model(&Model::new(*rig, start.valve), law, start, times, opts)
}

/// [`simulate`] with the chambers fed from a logged supply pressure `supply` (the
/// replay of a trace with a `p_s` channel, docs/effects.md; `None`: the rig's supply).
pub fn simulate_supplied(
    rig: &Rig,
    law: &Law,
    supply: Option<&Schedule>,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    run_model(
        &Model::new(*rig, start.valve),
        law,
        supply,
        start,
        times,
        opts,
    )
}

/// [`simulate`] for a prepared [`Model`], for plants beyond the rig parameters (for
/// example [`Model::with_air`]). The model's valve direction must be `start.valve`.
pub fn simulate_model(
    model: &Model,
    law: &Law,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    run_model(model, law, None, start, times, opts)
}

fn run_model(
    model: &Model,
    law: &Law,
    supply: Option<&Schedule>,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
) -> Result<SimResult, SimError> {
    debug_assert_eq!(model.valve, if start.valve >= 0 { 1 } else { -1 });
    let mut integ = Integrator::new(tolerances(&model.rig, opts), 1e-4);
    let mut samples = Samples {
        t: Vec::with_capacity(times.len()),
        u: Vec::with_capacity(times.len()),
        x: Vec::with_capacity(times.len()),
    };
    let run = drive(
        model,
        law,
        supply,
        start,
        times,
        &mut integ,
        &mut |t, u, x| {
            samples.t.push(t);
            samples.u.push(u);
            samples.x.push(*x);
        },
    )?;
    Ok(SimResult {
        samples,
        stats: integ.stats,
        t_stop: run.t_stop,
        final_state: run.final_state,
        events: run.events,
    })
}

/// What carries the state across one piece of a segment (up to the segment's end or
/// the first event): the adaptive integrator for [`simulate`]; in the fit, the same
/// integrator recording its steps, or a replay of recorded steps.
///
/// Its implementations (here, in `fit::replay` and in `sensitivity`) repeat the
/// signature of [`Stepper::piece`] and nothing else: the bodies differ, and a macro to
/// save the seven lines would hide the one seam the simulation and the fit share.
pub(crate) trait Stepper {
    /// Why a piece failed.
    type Error: From<SimError>;
    /// Advances `(t, x)` on `seg` towards `t_seg`, stopping at the first event of
    /// `events`; `emit` sees every accepted step.
    fn piece(
        &mut self,
        seg: &Segment<'_>,
        events: &Events<'_>,
        t: &mut f64,
        x: &mut State,
        t_seg: f64,
        emit: &mut dyn FnMut(&Step<6>),
    ) -> Result<Advance, Self::Error>;
}

impl Stepper for Integrator<6> {
    type Error = SimError;
    fn piece(
        &mut self,
        seg: &Segment<'_>,
        events: &Events<'_>,
        t: &mut f64,
        x: &mut State,
        t_seg: f64,
        emit: &mut dyn FnMut(&Step<6>),
    ) -> Result<Advance, SimError> {
        self.advance(seg, t, x, t_seg, events, emit)
    }
}

/// A run's outcome beyond its samples.
pub(crate) struct Driven {
    /// State at the end.
    pub final_state: State,
    /// Instant the stop trigger fired, if it did.
    pub t_stop: Option<f64>,
    /// Law steps, stops and end-stop contacts, in time order.
    pub events: Vec<EventRecord>,
}

/// The run itself, shared by [`simulate`] and the fit's replay: cuts it into segments at
/// every kink and time trigger of the law and every seat or full-open contact of the
/// spool, arms the position triggers and end stops as events, fires the law's triggers
/// and applies the end-stop rule where they land, and hands every sample
/// `(t, u_cmd(t), x(t - sensor_delay))` at `times` to `sample`. A replay of a trace
/// that logged its supply pressure passes it as `supply`: its knots cut the segments
/// too, and each segment feeds the chamber from it ([`SupplyLine`]).
///
/// **Sensor delay** (docs/effects.md). Every sensor reads the plant `d = sensor_delay` late, so
/// the sample at `t` holds the plant at `max(t - d, 0)` (at rest before the start), and
/// the controller's position triggers act on the delayed reading: a level the plant
/// passes at `t'` fires at `t' + d`, a time event of the run. A level armed at `t` (the
/// next step of a sequence) that the plant already passed in `(t - d, t]` is found in the
/// dense output of the last steps; one the reading already passed fires at once. Time
/// triggers are the controller's clock and are not delayed; the logged command is not
/// delayed either.
pub(crate) fn drive<S: Stepper>(
    model: &Model,
    law: &Law,
    supply: Option<&Schedule>,
    start: Start,
    times: &[f64],
    stepper: &mut S,
    sample: &mut dyn FnMut(f64, f64, &State),
) -> Result<Driven, S::Error> {
    let t_end = times.last().copied().unwrap_or(0.0);
    let delay = model.rig.sensor_delay;
    let spool = Spool::of(&model.rig);
    let mut x = checked_initial_state(model, start.y0, start.chambers)?;
    let x_start = x;
    let mut law_state = LawState::new(law, start.valve);
    let c = model.rig.stroke;
    let mut motion = initial_motion(start.y0, c, start.valve);
    let mut events_log = vec![];
    let mut t = 0.0;
    // Samples: the plant state is taken at `t_k - d` (`next_plant`), the logged command
    // at `t_k` (`next_sample`), so with a delay a sample waits in `held` for its command.
    let plant_time = |k: usize| (times[k] - delay).max(0.0);
    let mut next_plant = 0usize;
    let mut next_sample = 0usize;
    let mut held: std::collections::VecDeque<State> = Default::default();
    let fired_before = law_state.fired.len();
    law_state.fire_due(0.0, x[Y]);
    log_fired(&law_state, fired_before, &mut events_log);
    let mut spool_state = SpoolState::at_rest(law_state.u(0.0).0);
    // Delayed position triggers: `(fire time, reading, level)` of levels the plant passed.
    let mut pending: Vec<(f64, f64, f64)> = vec![];
    // The steps of the last `d` seconds, for levels armed after the plant passed them.
    let mut recent: std::collections::VecDeque<Step<6>> = Default::default();
    // Samples at t = 0 (and any before the first step).
    while next_plant < times.len() && plant_time(next_plant) <= 0.0 {
        held.push_back(x);
        next_plant += 1;
    }
    while next_sample < next_plant && times[next_sample] <= 0.0 {
        sample(
            times[next_sample],
            law_state.u(0.0).0,
            &held.pop_front().unwrap(),
        );
        next_sample += 1;
    }
    while t < t_end {
        let t_law = law_state
            .next_time_event(t)
            .min(t_end)
            .min(pending.iter().map(|p| p.0).fold(f64::INFINITY, f64::min))
            .min(supply.and_then(|s| s.next_kink(t)).unwrap_or(f64::INFINITY));
        let (u0, slope) = law_state.u(t);
        let opening =
            SpoolPiece::new(spool, t, u0, slope, spool_state).with_edge(model.rig.spool_overlap);
        let contact = opening.next_contact(t, t_law).filter(|c| c.0 < t_law);
        let t_seg = contact.map_or(t_law, |c| c.0);
        let seg = Segment {
            model,
            opening,
            motion,
            supply: supply.map(|s| SupplyLine::of(s, t)),
        };
        let mut list = vec![];
        let dir = law_state.direction();
        let triggers: Vec<f64> = law_state
            .position_triggers()
            .into_iter()
            .map(|(_, level)| level)
            .filter(|l| !pending.iter().any(|p| p.2 == *l))
            .collect();
        for &level in &triggers {
            list.push(Ev::Level { level, dir });
        }
        match motion {
            Motion::Free => {
                list.push(Ev::Top(c));
                list.push(Ev::Bottom);
            }
            Motion::AtTop => list.push(Ev::Release(-1.0)),
            Motion::AtBottom => list.push(Ev::Release(1.0)),
        }
        let events = Events { model, list };
        let mut emit = |s: &Step<6>| {
            let t1 = s.t1();
            if delay == 0.0 {
                // No sensor delay: every sample straight from the dense output (the queue
                // below holds each one for no time at all, at a third of the cost of a run
                // of 3001 samples). The samples due in this step are counted in a local
                // and taken from a subslice: through the closure's captured references
                // each sample reloaded the counter and the times after the `sample` call.
                let from = next_sample;
                let rest = &times[from..];
                // The old loop's `ts <= t1`, negated (a NaN stops it too): `take_while`
                // cost one instruction more per sample.
                let due = rest
                    .iter()
                    .position(|ts| !matches!(ts.partial_cmp(&t1), Some(Less | Equal)))
                    .unwrap_or(rest.len());
                for &ts in &times[from..from + due] {
                    let x = if ts >= t1 { s.x1 } else { s.at(ts) };
                    sample(ts, seg.opening.command(ts), &x);
                }
                next_sample = from + due;
                next_plant = next_sample;
                return;
            }
            while next_plant < times.len() && plant_time(next_plant) <= t1 {
                let ts = plant_time(next_plant);
                held.push_back(if ts >= t1 { s.x1 } else { s.at(ts) });
                next_plant += 1;
            }
            while next_sample < next_plant && times[next_sample] <= t1 {
                let ts = times[next_sample];
                sample(ts, seg.opening.command(ts), &held.pop_front().unwrap());
                next_sample += 1;
            }
            if delay > 0.0 {
                recent.push_back(*s);
                while recent.front().is_some_and(|r| r.t1() < t1 - delay) {
                    recent.pop_front();
                }
            }
        };
        let r = stepper.piece(&seg, &events, &mut t, &mut x, t_seg, &mut emit)?;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(SimError::NonPhysical {
                t,
                why: "state is not finite".into(),
            }
            .into());
        }
        spool_state = match contact {
            Some((tc, Contact::Seat)) if matches!(r, Advance::Reached) && t >= tc => {
                SpoolState::SEATED
            }
            _ => seg.opening.state(t),
        };
        let before = law_state.fired.len();
        match r {
            Advance::Reached if delay > 0.0 => {
                // Time triggers at the controller's clock, no position passed.
                law_state.fire_due(t, -dir * f64::INFINITY);
            }
            Advance::Reached => {
                law_state.fire_due(t, x[Y]);
            }
            Advance::Event(k) if k < triggers.len() => {
                if delay > 0.0 {
                    pending.push((t + delay, x[Y], triggers[k]));
                } else {
                    law_state.fire_due(t, x[Y]);
                }
            }
            Advance::Event(k) => match events.list[k] {
                Ev::Top(_) | Ev::Bottom => {
                    motion = hit_end_stop(model, &mut x, matches!(events.list[k], Ev::Top(_)));
                    events_log.push(EventRecord {
                        t,
                        y: x[Y],
                        kind: EventKind::EndStop,
                    });
                }
                Ev::Release(_) => {
                    motion = Motion::Free;
                    events_log.push(EventRecord {
                        t,
                        y: x[Y],
                        kind: EventKind::Release,
                    });
                }
                Ev::Level { .. } => unreachable!("levels come first"),
            },
        }
        if delay > 0.0 {
            // Delayed position fires now due, in the order the plant passed them.
            pending.retain(|&(tf, reading, _)| {
                if tf <= t {
                    law_state.fire_due(t, reading);
                    false
                } else {
                    true
                }
            });
            if law_state.fired.len() > before {
                // Newly armed levels: judged on the delayed reading and the recent past.
                arm_delayed(&mut law_state, &mut pending, &recent, &x_start, t, delay);
            }
        }
        log_fired(&law_state, before, &mut events_log);
    }
    // Times beyond the last step (t_end reached exactly): repeat the final state.
    while next_plant < times.len() {
        held.push_back(x);
        next_plant += 1;
    }
    while next_sample < times.len() {
        sample(
            times[next_sample],
            law_state.u(t).0,
            &held.pop_front().unwrap(),
        );
        next_sample += 1;
    }
    Ok(Driven {
        final_state: x,
        t_stop: law_state.t_stop,
        events: events_log,
    })
}

/// The plant's position at `t` from the recent steps (the start before the first).
fn recent_position(recent: &std::collections::VecDeque<Step<6>>, x_start: &State, t: f64) -> f64 {
    match recent.iter().find(|s| s.t1() >= t) {
        Some(s) if t >= s.t0 => s.at(t)[Y],
        Some(s) => s.x0[Y],
        None => recent.back().map_or(x_start[Y], |s| s.x1[Y]),
    }
}

/// Position levels the law armed at `t` under a sensor delay `d`: a level the delayed
/// reading `y(t - d)` has passed fires at once (and may arm the next); one the plant
/// passed in `(t - d, t]` fires `d` after that crossing (located by bisection on the dense
/// output); the rest are left for the segment's events.
fn arm_delayed(
    law_state: &mut LawState,
    pending: &mut Vec<(f64, f64, f64)>,
    recent: &std::collections::VecDeque<Step<6>>,
    x_start: &State,
    t: f64,
    d: f64,
) {
    let dir = law_state.direction();
    law_state.fire_due(t, recent_position(recent, x_start, t - d));
    for (_, level) in law_state.position_triggers() {
        if pending.iter().any(|p| p.2 == level) {
            continue;
        }
        let g = |y: f64| dir * (y - level);
        let from = t - d;
        let Some(s) = recent.iter().find(|s| s.t1() > from && g(s.x1[Y]) >= 0.0) else {
            continue;
        };
        let (mut lo, mut hi) = (s.t0.max(from), s.t1());
        let mut y_hi = s.x1[Y];
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let ym = s.at(mid)[Y];
            if g(ym) >= 0.0 {
                hi = mid;
                y_hi = ym;
            } else {
                lo = mid;
            }
        }
        pending.push((hi + d, y_hi, level));
    }
}

/// The inelastic end stop: puts the load exactly on the stop at rest and says whether it
/// stays there (the net force pushes outward) or is free to leave.
pub(crate) fn hit_end_stop(model: &Model, x: &mut State, at_top: bool) -> Motion {
    x[Y] = if at_top { model.rig.stroke } else { 0.0 };
    x[V] = 0.0;
    let f = model.static_force(x);
    if at_top && f >= 0.0 {
        Motion::AtTop
    } else if !at_top && f <= 0.0 {
        Motion::AtBottom
    } else {
        Motion::Free
    }
}

fn log_fired(law: &LawState, before: usize, log: &mut Vec<EventRecord>) {
    for (i, &(t, y)) in law.fired.iter().enumerate().skip(before) {
        let kind = if law.t_stop == Some(t) && i + 1 == law.fired.len() {
            EventKind::Stop
        } else {
            EventKind::Step
        };
        log.push(EventRecord { t, y, kind });
    }
}

/// Sample times `k / rate_hz` from 0 to `t_end` inclusive.
pub fn sample_times(t_end: f64, rate_hz: f64) -> Vec<f64> {
    let n = (t_end * rate_hz + 1e-9).floor() as usize;
    (0..=n).map(|k| k as f64 / rate_hz).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::{Factor, GAMMA};

    /// The integrator, with `on_step` shown every accepted step (with its segment and
    /// events) before it is emitted: how the tests below look inside a run.
    struct Watch<F> {
        integ: Integrator<6>,
        on_step: F,
    }

    impl<F: FnMut(&Segment<'_>, &Events<'_>, &Step<6>)> Stepper for Watch<F> {
        type Error = SimError;
        fn piece(
            &mut self,
            seg: &Segment<'_>,
            events: &Events<'_>,
            t: &mut f64,
            x: &mut State,
            t_seg: f64,
            emit: &mut dyn FnMut(&Step<6>),
        ) -> Result<Advance, SimError> {
            let Watch { integ, on_step } = self;
            integ.advance(seg, t, x, t_seg, events, &mut |s| {
                on_step(seg, events, s);
                emit(s)
            })
        }
    }

    /// Runs scenario `sc` at the default tolerances with `on_step` watching every step.
    fn watch_steps(
        sc: &crate::scenarios::Scenario,
        on_step: impl FnMut(&Segment<'_>, &Events<'_>, &Step<6>),
    ) {
        let model = Model::new(sc.rig, sc.start.valve);
        let mut watch = Watch {
            integ: Integrator::new(tolerances(&sc.rig, &SimOptions::default()), 1e-4),
            on_step,
        };
        drive(
            &model,
            &sc.law,
            None,
            sc.start,
            &sc.times(),
            &mut watch,
            &mut |_, _, _| {},
        )
        .unwrap();
    }

    #[test]
    fn every_step_of_the_reference_scenarios_takes_the_structured_factorisation() {
        // S1, S2 (its lock and the rest after it included), a valve switch against the
        // locked load, and S2 on a rig with entrained air (the one non-dissipative term the
        // dominance check can trip on). Each accepted step's iteration matrix is factored
        // again to ask which path the rig's factorisation takes (the other falls back to
        // pivoting).
        let mut airy = crate::scenarios::s2_60s();
        airy.rig.air_fraction = 0.004;
        let mut switch = crate::scenarios::s2();
        switch.start = switch.start.with_chambers(Chambers::Reversed);
        for sc in [
            crate::scenarios::s1(),
            crate::scenarios::s2_60s(),
            switch,
            airy,
        ] {
            let (mut structured, mut steps) = (0usize, 0usize);
            watch_steps(&sc, |seg, _, s| {
                let (j, _) = seg.jacobian(s.t0, &s.x0);
                let lu = <RigLu as Factor<6>>::factor(&j, 1.0 / (GAMMA * s.h)).unwrap();
                structured += lu.is_structured() as usize;
                steps += 1;
            });
            assert!(steps > 100, "{}", sc.name);
            assert_eq!(structured, steps, "{}", sc.name);
        }
    }

    #[test]
    fn the_event_screen_rules_out_only_events_that_cannot_fire() {
        // S1, S2 (a level stop, then the lock), S2 run to 60 s and a valve switch against
        // the locked load (the release event, which is never screened). On every accepted
        // step, an event the screen rules out ([`EventSet::cannot_fire`]) must be negative
        // on a fine grid of the step's dense output.
        let mut switch = crate::scenarios::s2();
        switch.start = switch.start.with_chambers(Chambers::Reversed);
        for sc in [
            crate::scenarios::s1(),
            crate::scenarios::s2(),
            crate::scenarios::s2_60s(),
            switch,
        ] {
            let (mut screened, mut looked) = (0usize, 0usize);
            watch_steps(&sc, |_, events, s| {
                for k in 0..events.len() {
                    looked += 1;
                    if events.cannot_fire(k, s) {
                        screened += 1;
                        for i in 0..=200 {
                            let g = events.g(k, &s.at(s.t0 + s.h * i as f64 / 200.0));
                            assert!(g < 0.0, "event {k} screened at t {} but g = {g}", s.t0);
                        }
                    }
                }
            });
            // The screen must pay: most events of most steps are far away.
            assert!(
                screened * 10 >= looked * 8,
                "{}: {} of {}",
                sc.name,
                screened,
                looked
            );
        }
    }

    #[test]
    fn segment_time_derivative_is_the_spool_rate_times_the_opening_sensitivity() {
        // The Rosenbrock method needs df/dt of a segment: f_u du/dt with the spool's rate.
        let mut rig = Rig::reference();
        rig.spool_wn = 300.0;
        rig.spool_zeta = 0.5;
        let model = Model::new(rig, 1);
        let x = State::new(0.13, 0.06, 5.35e5, 2.2e5, 6.9984e5, 1.01323e5);
        let start = SpoolState { u: 0.3, du: 20.0 };
        for spool in [Spool::of(&rig), Spool::First { tau: 0.004 }, Spool::Direct] {
            let seg = Segment {
                model: &model,
                opening: SpoolPiece::new(spool, 1.0, 0.5, -2.0, start),
                motion: Motion::Free,
                supply: None,
            };
            for t in [1.001, 1.004, 1.02] {
                let (_, f_t) = seg.jacobian(t, &x);
                let h = 1e-8;
                let fd = (seg.rhs(t + h, &x) - seg.rhs(t - h, &x)) / (2.0 * h);
                for i in 0..6 {
                    assert!(
                        (fd[i] - f_t[i]).abs() <= 1e-5 * fd[i].abs().max(1.0),
                        "{spool:?} t {t} [{i}]: {} vs fd {}",
                        f_t[i],
                        fd[i]
                    );
                }
            }
        }
    }

    #[test]
    fn a_logged_supply_feeds_the_chamber_and_its_rate_is_in_the_time_derivative() {
        // Under a logged supply falling at 2 bar/s, f_t gains ∂f/∂p_s dp_s/dt (the fed
        // chamber's row), extending and retracting, and the Jacobian in the state is that
        // of a supply with no slope in the chamber pressure (the datum does not droop
        // with it, whatever supply_droop says).
        let mut rig = Rig::reference();
        rig.supply_droop = 2e4;
        // A drop below p_a = 7 bar from 1 to 1.4 bar over 0.2 s.
        let supply = Schedule::new(vec![(0.9, 1.0e5), (1.1, 1.4e5)]);
        for (valve, x) in [
            (1, State::new(0.13, 0.06, 5.35e5, 2.2e5, 4.9e5, 1.4e5)),
            (-1, State::new(0.13, -0.06, 2.2e5, 5.35e5, 1.4e5, 4.9e5)),
        ] {
            let model = Model::new(rig, valve);
            let seg = Segment {
                model: &model,
                opening: SpoolPiece::new(Spool::Direct, 1.0, 0.5, 0.0, SpoolState::SEATED),
                motion: Motion::Free,
                supply: Some(SupplyLine::of(&supply, 1.0)),
            };
            let at = seg.supply_at(1.05).unwrap();
            assert!((at - 1.3e5).abs() < 1e-6, "{at}");
            for t in [1.001, 1.05] {
                let (j, f_t) = seg.jacobian(t, &x);
                let h = 1e-6;
                let fd = (seg.rhs(t + h, &x) - seg.rhs(t - h, &x)) / (2.0 * h);
                let fed = if valve > 0 { PP1 } else { PP2 };
                assert!(
                    fd[fed].abs() > 1e3,
                    "{valve}: the fed chamber sees the rate"
                );
                for i in 0..6 {
                    assert!(
                        (fd[i] - f_t[i]).abs() <= 1e-6 * fd[i].abs().max(1.0),
                        "{valve} t {t} [{i}]: {} vs fd {}",
                        f_t[i],
                        fd[i]
                    );
                }
                for c in 0..6 {
                    let mut dx = State::zeros();
                    dx[c] = 1e-6 * x[c].abs().max(1e-3);
                    let fd = (seg.rhs(t, &(x + dx)) - seg.rhs(t, &(x - dx))) / (2.0 * dx[c]);
                    for i in 0..6 {
                        let tol = 1e-5 * fd[i].abs().max(j[(i, c)].abs());
                        assert!(
                            (fd[i] - j[(i, c)]).abs() <= tol.max(1e-4),
                            "{valve} J[{i},{c}] {} vs fd {}",
                            j[(i, c)],
                            fd[i]
                        );
                    }
                }
            }
        }
    }
}
