//! Forward sensitivities `S = ∂x/∂p` of a replay, integrated with the state by the same
//! Rodas4 steps: the fit's Jacobian without a perturbed run per column.
//!
//! **Scheme: internal differentiation of the discrete step.** Each accepted step
//! `x_1 = Φ_h(t_0, x_0; p)` is differentiated exactly: with `W = I/(γh) − J(t_0, x_0)` and
//! the stages `W k_i = f(t_i, U_i) + d_i h f_t + Σ c_ij k_j / h`, the derivative along a
//! column is
//!
//! ```text
//! W dk_i = J(U_i) dU_i + f_p(t_i, U_i) + d_i h df_t + Σ c_ij dk_j / h + dJ k_i,
//! dU_i = S_0 + Σ a_ij dk_j,        S_1 = dU_6 + dk_6,
//! ```
//!
//! where `dJ`, `df_t` are the derivatives of the step's Jacobian and time derivative
//! along `(S_0, e_p)` (a central difference of the analytic Jacobian, step `1e-5` of the
//! parameter's scale: its error is ~1e-10 relative, and only it needs a second
//! derivative). `J(U_i)` is the analytic state Jacobian at each stage and `f_p` the
//! analytic [`Model::rhs_param_derivative`]; every column's six stage solves reuse the
//! step's LU, and the stages are those the integrator kept of the very step it took
//! ([`Integrator::advance_with_stages`]: no step is taken twice). Why this and not the staggered direct method (`S' = J S + f_p` through the
//! same stages): the fit's residuals are the *discrete* solution, whose derivative differs
//! from the exact sensitivity by up to ~1e4·rtol relative on the lightly damped oil column
//! (see `fit::assess::FINAL_RTOL`), a few 1e-6 at rtol 1e-10 and 1e-3 at the search's
//! 1e-7. The staggered method approximates the exact sensitivity, so it disagrees with
//! the discrete one by that much; the internal derivative *is* the derivative of what the
//! fit minimises (what finite differences of frozen replays approximate, without their
//! truncation and rounding error), at any tolerance.
//!
//! The sample's dense output is differentiated the same way (the `kd` terms from the
//! `dk_i`), and flushed components ([`crate::integrator::System::flush`]) have zero
//! sensitivity.
//!
//! **Parameters outside the right-hand side.**
//! - The spool (`spool_tau`, `spool_wn`, `spool_zeta`) enters through the opening
//!   `u(t; p)`: `f_p = f_u ∂u/∂p` with `∂u/∂p` of the closed form of [`crate::spool`],
//!   by a central difference of that closed form (no integration involved: the spool's
//!   perturbed state is carried from piece to piece exactly as the simulator carries the
//!   nominal one, seated where it seats); 0 where the opening is held at 0 or 1.
//! - The sensor delay `d` only shifts the sampling instant, `x(t − d)`: its column is
//!   `−x'(t − d)`, the time derivative of the dense output (0 before the start).
//! - A command phase ([`Column::Phase`]) moves the instants `τ_j` of the replayed
//!   command's isolated jumps, `dτ_j/dφ` each. Without a spool the opening itself jumps
//!   there, so moving `τ` by `dτ` lets the old or the new opening act `dτ` longer: at
//!   `τ` the sensitivity jumps by `(f(x, u⁻) − f(x, u⁺)) dτ/dφ`. Behind a spool the
//!   opening is continuous (the jump reaches the spool, not the oil), and the column is
//!   a spool column like `spool_wn`'s: `f_p = f_u ∂u/∂φ`, with the perturbed spools
//!   started at `τ` in the state the closed form gives when the command jumps at
//!   `τ ± ε dτ/dφ` ([`crate::spool::SpoolPiece::restarted`]: the spool's linear flow
//!   run forwards or backwards over `ε dτ/dφ`), carried from piece to piece as the
//!   parameters' perturbed spools are.
//!
//! **Jumps.** At the start, `S = ∂x_0/∂p` of the static balance
//! ([`Model::initial_state_with`], a central difference of that closed form). At an end stop
//! `g(x) = 0` the event time moves by `dτ = −(g_x S⁻ + g_p)/(g_x f⁻)` and the reset
//! `x⁺ = R(x⁻)` (position on the stop, velocity 0) gives
//! `S⁺ = R_x (S⁻ + f⁻ dτ) + R_p − f⁺ dτ`; a release from a stop changes only the mode
//! (`f` is continuous there, the formula gives no jump). Segment boundaries at fixed
//! instants (kinks and jumps of the replayed command) carry `S` across unchanged, and so
//! do spool contacts, whose instant moves with the spool's parameters but where the
//! opening is continuous. A law with position triggers (not a replay) is not covered:
//! [`SensError::Unsupported`], and the caller uses finite differences.

use crate::error::SimError;
use crate::integrator::{
    Advance, EventSet, Integrator, Stages, Stats, Step, System, DENSE_H, STAGE_A, STAGE_C,
    STAGE_DT, STAGE_TIMES,
};
use crate::law::Law;
use crate::model::{Jac, Model, Motion, Param, RigLu, State, V, Y};
use crate::params::Rig;
use crate::simulate::Stepper;
use crate::simulate::{drive, hit_end_stop, tolerances, Ev, Events, Segment, SimOptions, Start};
use crate::spool::{Spool, SpoolPiece, SpoolState};

/// What a sensitivity column differentiates by (natural units).
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// A rig parameter by name.
    Param(String),
    /// The initial position `y0`, m.
    Y0,
    /// A command phase: the replayed command's jumps that move with it, in time order.
    Phase(Vec<JumpShift>),
}

/// A jump of the replayed command whose instant moves with a column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JumpShift {
    /// The jump's instant in the run (a knot time of the law: a segment starts there).
    pub t: f64,
    /// `dτ/d(column)`.
    pub dt_dcol: f64,
    /// The command before the jump.
    pub u_before: f64,
    /// The command after it.
    pub u_after: f64,
}

/// Why sensitivities could not be computed.
#[derive(Debug, Clone, PartialEq)]
pub enum SensError {
    /// The run itself failed.
    Sim(SimError),
    /// Something the scheme does not cover (the caller falls back to finite differences).
    Unsupported(String),
}

impl From<SimError> for SensError {
    fn from(e: SimError) -> Self {
        SensError::Sim(e)
    }
}

/// Whether the scheme differentiates `column` at all (a law with position triggers is
/// found out only by running): every rig parameter (each has an analytic `∂f/∂p`,
/// [`Model::rhs_param_derivative`]), the sensor delay and `y0`.
pub fn covers(column: &Column) -> bool {
    match column {
        Column::Y0 | Column::Phase(_) => true,
        Column::Param(n) => Rig::info(n).is_ok() && Param::of(n).is_some(),
    }
}

/// How the derivative of a step's Jacobian along a column (the only second derivative
/// of the scheme) is taken: a central difference (error ~1e-10 relative: the
/// covariance's and the score tests' Jacobian) or a forward one against the step's own
/// Jacobian (error ~1e-5 relative in that term, one Jacobian per column and step
/// instead of two: the search's, where only the path depends on it and the optimum does
/// not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curvature {
    /// `(J(p + ε) − J(p − ε)) / 2ε` along the column: two Jacobians per column and step.
    Central,
    /// `(J(p + ε) − J(p)) / ε`, the step's own `J(p)` shared: one per column and step.
    Forward,
}

/// A run with its sensitivities at the samples.
#[derive(Debug, Clone, Default)]
pub struct SensRun {
    /// States at the sample times (exactly those of the adaptive run).
    pub x: Vec<State>,
    /// `s[k * columns + j]`: `∂x(t_k)/∂(column j)` at sample `k` ([`SensRun::at`]): one
    /// flat vector, where a vector per sample cost an allocation per sample.
    pub s: Vec<State>,
    /// Number of columns.
    pub columns: usize,
    /// Integrator work of the nominal run (a step shortened onto an event, re-taken once
    /// for its stages, is not counted twice).
    pub stats: Stats,
}

impl SensRun {
    /// `∂x(t_k)/∂(column j)`.
    #[inline]
    pub fn at(&self, k: usize, j: usize) -> &State {
        &self.s[k * self.columns + j]
    }

    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.s
            .len()
            .checked_div(self.columns)
            .unwrap_or(self.x.len())
    }
}

/// Relative step of the central differences of closed forms and of the Jacobian.
const EPS: f64 = 1e-5;

/// A column prepared: its kind, perturbation and the perturbed models.
struct Col {
    kind: Kind,
    /// The parameter's `∂f/∂p`, resolved once (a rig parameter's column only).
    param: Option<Param>,
    /// Perturbation in natural units.
    eps: f64,
    /// Model at `p ± eps` (the nominal one for `y0` and the delay).
    plus: Model,
    minus: Model,
    /// The spool at `p ± eps`, if it differs from the nominal one.
    spools: Option<(Spool, Spool)>,
    /// The perturbed spool pieces of the current segment.
    pieces: Option<(SpoolPiece, SpoolPiece)>,
}

#[derive(Debug, Clone, PartialEq)]
enum Kind {
    Param(String),
    Y0,
    Delay,
    /// A command phase: its jumps and the next one to reach.
    Phase(Vec<JumpShift>, usize),
}

/// The adaptive replay of [`crate::fit::replay::ReplayInput::run_adaptive`] with the
/// sensitivities of `columns` carried along: the same integrator on the same segments,
/// so the states are bit for bit those of the nominal run. The step Jacobian's
/// derivative is taken as `curvature` says (central for the covariance, forward for the
/// search).
pub fn run_with(
    rig: &Rig,
    law: &Law,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
    columns: &[Column],
    curvature: Curvature,
) -> Result<SensRun, SensError> {
    run_supplied(rig, law, None, start, times, opts, columns, curvature)
}

/// [`run_with`] for a replay that feeds the chambers from a logged supply (`supply`,
/// its drop below its level at rest, docs/effects.md): the drop is data, so no column
/// moves it; it enters the stages' right-hand sides, Jacobians and time derivatives as
/// the segments give it.
#[allow(clippy::too_many_arguments)]
pub fn run_supplied(
    rig: &Rig,
    law: &Law,
    supply: Option<&crate::law::Schedule>,
    start: Start,
    times: &[f64],
    opts: &SimOptions,
    columns: &[Column],
    curvature: Curvature,
) -> Result<SensRun, SensError> {
    let model = Model::new(*rig, start.valve);
    let mut cols = vec![];
    let spool = Spool::of(rig);
    for c in columns {
        let kind = match c {
            Column::Param(n) if n == "sensor_delay" => Kind::Delay,
            Column::Param(n) => Kind::Param(n.clone()),
            Column::Y0 => Kind::Y0,
            Column::Phase(jumps) => Kind::Phase(jumps.clone(), 0),
        };
        let (param, eps, plus, minus, spools) = match &kind {
            Kind::Param(name) => {
                let info =
                    Rig::info(name).map_err(|e| SensError::Unsupported(format!("{name}: {e}")))?;
                let v = rig.get(name).expect("known name");
                let eps = EPS * v.abs().max(info.scale);
                let at = |dv: f64| {
                    let mut r = *rig;
                    *r.get_mut(name).expect("known name") = v + dv;
                    r
                };
                let (rp, rm) = (at(eps), at(-eps));
                let (sp, sm) = (Spool::of(&rp), Spool::of(&rm));
                let spools = (sp != spool || sm != spool).then_some((sp, sm));
                let Some(param) = Param::of(name) else {
                    return Err(SensError::Unsupported(format!(
                        "{name} has no analytic ∂f/∂p"
                    )));
                };
                (
                    Some(param),
                    eps,
                    Model::new(rp, start.valve),
                    Model::new(rm, start.valve),
                    spools,
                )
            }
            Kind::Y0 => (None, EPS * rig.stroke.max(1e-3), model, model, None),
            Kind::Delay => (None, 0.0, model, model, None),
            // A spool sees the moved jump as a perturbed spool state: the nominal spool,
            // its own pieces (see the module's doc).
            Kind::Phase(..) => (
                None,
                EPS,
                model,
                model,
                (spool != Spool::Direct).then_some((spool, spool)),
            ),
        };
        cols.push(Col {
            kind,
            param,
            eps,
            plus,
            minus,
            spools,
            pieces: None,
        });
    }
    // The start: ∂x0/∂p of the static balance.
    let s0: Vec<State> = cols
        .iter()
        .map(|c| match c.kind {
            Kind::Param(_) => {
                (c.plus.initial_state_with(start.y0, start.chambers)
                    - c.minus.initial_state_with(start.y0, start.chambers))
                    / (2.0 * c.eps)
            }
            Kind::Y0 => {
                (model.initial_state_with(start.y0 + c.eps, start.chambers)
                    - model.initial_state_with(start.y0 - c.eps, start.chambers))
                    / (2.0 * c.eps)
            }
            Kind::Delay | Kind::Phase(..) => State::zeros(),
        })
        .collect();
    let delay = rig.sensor_delay;
    let mut st = SensStepper {
        integ: Integrator::new(tolerances(rig, opts), 1e-4),
        model: &model,
        cols,
        s: s0,
        times,
        delay,
        next_plant: 0,
        out: Vec::with_capacity(times.len() * columns.len()),
        started: false,
        buf: Vec::new(),
        work: Vec::new(),
        curvature,
    };
    // Samples at t <= 0 hold the start, as in `drive`.
    while st.next_plant < times.len() && st.plant_time(st.next_plant) <= 0.0 {
        st.out.extend_from_slice(&st.s);
        st.next_plant += 1;
    }
    let mut x = Vec::with_capacity(times.len());
    drive(
        &model,
        law,
        supply,
        start,
        times,
        &mut st,
        &mut |_, _, s| x.push(*s),
    )?;
    // Times beyond the last step: the final state.
    while st.out.len() < times.len() * columns.len() {
        for (c, sj) in st.cols.iter().zip(&st.s) {
            st.out.push(if c.kind == Kind::Delay {
                State::zeros()
            } else {
                *sj
            });
        }
    }
    Ok(SensRun {
        x,
        s: st.out,
        columns: columns.len(),
        stats: st.integ.stats,
    })
}

struct SensStepper<'a> {
    integ: Integrator<6>,
    model: &'a Model,
    cols: Vec<Col>,
    /// Current sensitivities, one per column.
    s: Vec<State>,
    times: &'a [f64],
    delay: f64,
    next_plant: usize,
    /// The sensitivities at the samples so far, flat as [`SensRun::s`].
    out: Vec<State>,
    started: bool,
    /// Every column's step, reused from step to step.
    buf: Vec<ColumnStep>,
    /// Every column's work inside a step, reused from step to step.
    work: Vec<ColumnWork>,
    curvature: Curvature,
}

impl SensStepper<'_> {
    fn plant_time(&self, k: usize) -> f64 {
        (self.times[k] - self.delay).max(0.0)
    }
}

/// Value of event `ev` for a model (the stroke and the static force depend on the rig).
fn event_g(ev: &Ev, model: &Model, x: &State) -> f64 {
    match *ev {
        Ev::Level { level, dir } => dir * (x[Y] - level),
        Ev::Top(_) => x[Y] - model.rig.stroke,
        Ev::Bottom => -x[Y],
        Ev::Release(dir) => dir * model.static_force(x),
    }
}

impl Stepper for SensStepper<'_> {
    type Error = SensError;
    fn piece(
        &mut self,
        seg: &Segment<'_>,
        events: &Events<'_>,
        t: &mut f64,
        x: &mut State,
        t_seg: f64,
        emit: &mut dyn FnMut(&Step<6>),
    ) -> Result<Advance, SensError> {
        if events.list.iter().any(|e| matches!(e, Ev::Level { .. })) {
            return Err(SensError::Unsupported(
                "position triggers (a law with a stop) are not differentiated".into(),
            ));
        }
        // The perturbed spools start this piece where the perturbed spools of the last one
        // stand now, or seated where the nominal one is seated.
        let nominal_start = seg.opening.start();
        for (c, sj) in self.cols.iter_mut().zip(self.s.iter_mut()) {
            let last = c.pieces;
            if let Some((sp, sm)) = c.spools {
                let (a, b) = if nominal_start == SpoolState::SEATED || !self.started {
                    (nominal_start, nominal_start)
                } else {
                    let (pp, pm) = c.pieces.expect("pieces of the last segment");
                    (pp.state(*t), pm.state(*t))
                };
                c.pieces = Some((seg.opening.with_spool(sp, a), seg.opening.with_spool(sm, b)));
            }
            let Kind::Phase(jumps, next) = &mut c.kind else {
                continue;
            };
            // A jump this piece starts at moves with the phase (module doc).
            while let Some(j) = jumps.get(*next).copied().filter(|j| j.t <= *t) {
                *next += 1;
                if j.t != *t {
                    continue;
                }
                match (c.spools, last) {
                    (Some((sp, _)), Some((pp, pm))) => {
                        // The spool's state at τ had the jump come at τ + shift: the last
                        // piece's spool up to then, the new command's from there.
                        let shift = c.eps * j.dt_dcol;
                        let moved = |before: &SpoolPiece, dt: f64| {
                            let at = *t + dt;
                            seg.opening.restarted(at, before.state(at)).state(*t)
                        };
                        c.pieces = Some((
                            seg.opening.with_spool(sp, moved(&pp, shift)),
                            seg.opening.with_spool(sp, moved(&pm, -shift)),
                        ));
                    }
                    (Some(_), None) => {}
                    (None, _) => {
                        let ps = seg.supply_at(*t);
                        let f = |u: f64| {
                            self.model
                                .rhs_supplied(u.clamp(0.0, 1.0), ps, seg.motion, x)
                        };
                        *sj += (f(j.u_before) - f(j.u_after)) * j.dt_dcol;
                    }
                }
            }
        }
        self.started = true;
        let model: &Model = self.model;
        let SensStepper {
            integ,
            cols,
            s,
            times,
            delay,
            next_plant,
            out,
            buf,
            work,
            curvature,
            ..
        } = self;
        let curvature = *curvature;
        let mut failed: Option<SensError> = None;
        // Only the delay's columns (or none): no step's inside is needed, and the plain
        // advance keeps no stages (the stage Jacobians were most of a column-less run's
        // overhead over `simulate`).
        let r = if cols.iter().all(|c| c.kind == Kind::Delay) {
            integ.advance(seg, t, x, t_seg, events, &mut |step| {
                emit(step);
                sample(step, cols, times, *delay, next_plant, out, buf, seg, s);
            })?
        } else {
            integ.advance_with_stages(seg, t, x, t_seg, events, &mut |step, stages| {
                emit(step);
                if failed.is_some() {
                    return;
                }
                match propagate(seg, cols, s, step, stages, work, buf, curvature) {
                    Ok(()) => sample(step, cols, times, *delay, next_plant, out, buf, seg, s),
                    Err(e) => failed = Some(e),
                }
            })?
        };
        if let Some(e) = failed {
            return Err(e);
        }
        if let Advance::Event(k) = r {
            jump(seg, model, events, k, *t, x, cols, s)?;
        }
        Ok(r)
    }
}

/// The samples a step reaches, from every column's dense output over it (`dense`, as
/// [`propagate`] left it; a delay column's is the state's rate), and the columns carried
/// to the step's end (flushed components are constants). The dense output's `θ` is
/// taken once per sample for all columns.
#[allow(clippy::too_many_arguments)]
#[inline]
fn sample(
    step: &Step<6>,
    cols: &[Col],
    times: &[f64],
    delay: f64,
    next_plant: &mut usize,
    out: &mut Vec<State>,
    dense: &mut Vec<ColumnStep>,
    seg: &Segment<'_>,
    s: &mut [State],
) {
    let zero = State::zeros();
    if dense.len() != cols.len() {
        // Delay columns only: no propagated columns.
        dense.clear();
        dense.resize(cols.len(), (zero, zero, zero, zero));
    }
    let plant = |k: usize| (times[k] - delay).max(0.0);
    let t1 = step.t1();
    while *next_plant < times.len() && plant(*next_plant) <= t1 {
        let k = *next_plant;
        let ts = plant(k);
        if ts >= t1 {
            out.extend(cols.iter().zip(dense.iter()).map(|(c, d)| {
                if c.kind == Kind::Delay {
                    delay_column(step, times[k] - delay, ts.min(t1))
                } else {
                    d.1
                }
            }));
        } else {
            let th = step.theta(ts);
            out.extend(cols.iter().zip(dense.iter()).map(|(c, (s0, s1, d1, d2))| {
                if c.kind == Kind::Delay {
                    delay_column(step, times[k] - delay, ts)
                } else {
                    Step::<6>::dense_at(th, s0, s1, d1, d2)
                }
            }));
        }
        *next_plant += 1;
    }
    if cols.is_empty() {
        return;
    }
    let mut xf = step.x1;
    seg.flush(&mut xf);
    let flushed: [bool; 6] = std::array::from_fn(|i| xf[i] == 0.0 && step.x1[i] != 0.0);
    let any_flushed = flushed.contains(&true);
    for (sj, d) in s.iter_mut().zip(dense.iter()) {
        *sj = d.1;
        if any_flushed {
            for (v, &f) in sj.iter_mut().zip(&flushed) {
                if f {
                    *v = 0.0;
                }
            }
        }
    }
}

/// A delay column's sample: `−x'(t − d)`, 0 before the start (`unclamped` is `t − d`).
#[inline]
fn delay_column(step: &Step<6>, unclamped: f64, ts: f64) -> State {
    if unclamped > 0.0 {
        -step.rate(ts)
    } else {
        State::zeros()
    }
}

/// `(S_0, S_1, dkd1, dkd2)` of one column over a step.
type ColumnStep = (State, State, State, State);

/// The opening `(u, du/dt)` of a perturbed spool piece over a step in which the nominal
/// opening follows the spool (`held = None`) or is held at a value: the same branch as
/// the nominal one, so that a perturbation never straddles a contact (the instant of
/// which moves with the spool's parameters; at a segment's end the left limit counts).
#[inline]
fn opening_in(piece: &SpoolPiece, t: f64, held: Option<f64>) -> (f64, f64) {
    match (piece.spool(), held) {
        (Spool::Direct, _) => piece.opening(t),
        (_, Some(v)) => (v, 0.0),
        (_, None) => {
            let st = piece.state(t);
            (st.u, st.du)
        }
    }
}

/// The branches the nominal opening is on over a step, which the perturbed openings keep
/// (no step straddles a spool contact or the overlap's corner, so the step's midpoint
/// tells): whether it follows the spool (`None`) or is held at 0 or 1, and which side of
/// the spool overlap the port is on.
#[inline]
fn branches(seg: &Segment<'_>, step: &Step<6>) -> (Option<f64>, bool) {
    let t = step.t0 + 0.5 * step.h;
    let mid = seg.opening.state(t).u;
    let held = if seg.opening.spool() == Spool::Direct || (mid > 0.0 && mid < 1.0) {
        None
    } else {
        Some(mid.clamp(0.0, 1.0))
    };
    (held, seg.opening.opening(t).0 > seg.model.rig.spool_overlap)
}

/// One column's work inside a step: the derivatives of the step's Jacobian and `∂f/∂t`
/// along the column, of the stage increments (`dk_i`) and of the last stage state.
#[derive(Debug, Clone, Copy)]
struct ColumnWork {
    d_jac: Jac,
    d_ft: State,
    dk: [State; 6],
    du6: State,
}

/// Carries every column's sensitivity across one accepted step (see the module's doc),
/// from the stages the integrator kept of that very step.
///
/// Stage by stage, all columns at once: the stage's Jacobian `J(U_i)`, opening
/// sensitivity and the pieces of `∂f/∂p` are evaluated once and used by every column
/// (nothing of a stage is kept beyond it), and the products with the Jacobians skip
/// their structural zeros ([`Model::jac_mul`]).
#[allow(clippy::too_many_arguments)]
fn propagate(
    seg: &Segment<'_>,
    cols: &[Col],
    s: &[State],
    step: &Step<6>,
    stages: &Stages<6, RigLu>,
    work: &mut Vec<ColumnWork>,
    res: &mut Vec<ColumnStep>,
    curvature: Curvature,
) -> Result<(), SensError> {
    let (t0, h, x0) = (step.t0, step.h, step.x0);
    let model = seg.model;
    let ih = 1.0 / h;
    let (held, port_open) = branches(seg, step);
    // The derivative of the step's Jacobian and time derivative along each column. The
    // work is updated in place (every `dk_i` is written before it is read).
    let zero = State::zeros();
    work.resize(
        cols.len(),
        ColumnWork {
            d_jac: Jac::zeros(),
            d_ft: zero,
            dk: [zero; 6],
            du6: zero,
        },
    );
    for ((c, s0), w) in cols.iter().zip(s).zip(work.iter_mut()) {
        if c.kind == Kind::Delay {
            continue;
        }
        let (op_p, op_m) = match &c.pieces {
            Some((p, m)) => (p, m),
            None => (&seg.opening, &seg.opening),
        };
        let e = c.eps;
        // `(∂f/∂x, ∂f/∂t)`: `∂f/∂t = f_u du/dt`, plus `∂f/∂p_s dp_s/dt` under a logged
        // supply that changes.
        let jac_at = |m: &Model, op: &SpoolPiece, x: &State| {
            let (u, du) = if c.pieces.is_some() {
                opening_in(op, t0, held)
            } else {
                seg.opening.opening(t0)
            };
            match seg.supply {
                None => {
                    let (j, f_u) = m.jacobian_on(u, port_open, seg.motion, x);
                    (j, f_u * du)
                }
                Some(sl) => {
                    let (j, f_u, f_ps) =
                        m.jacobian_supplied(u, port_open, Some(sl.at(t0)), seg.motion, x);
                    (j, f_u * du - f_ps * sl.slope)
                }
            }
        };
        let (jp, ftp) = jac_at(&c.plus, op_p, &(x0 + s0 * e));
        (w.d_jac, w.d_ft) = match curvature {
            Curvature::Central => {
                let (jm, ftm) = jac_at(&c.minus, op_m, &(x0 - s0 * e));
                ((jp - jm) / (2.0 * e), (ftp - ftm) / (2.0 * e))
            }
            // The unperturbed end is the step's own Jacobian (`System::jacobian` at the
            // step's start), except where the column's spool reads the opening its own way.
            Curvature::Forward if c.pieces.is_none() => {
                ((jp - stages.jac) / e, (ftp - stages.ft) / e)
            }
            Curvature::Forward => {
                let (j0, ft0) = jac_at(model, &seg.opening, &x0);
                ((jp - j0) / e, (ftp - ft0) / e)
            }
        };
    }
    // The opening's sensitivity f_u is needed only by columns whose spool moves it.
    let spool_moves = held.is_none() && cols.iter().any(|c| c.pieces.is_some());
    let any_param = cols.iter().any(|c| matches!(c.kind, Kind::Param(_)));
    for i in 0..6 {
        let ts = t0 + STAGE_TIMES[i] * h;
        let u = seg.opening.opening(ts).0;
        let ui = &stages.u[i];
        let ps = seg.supply_at(ts);
        let jac = |ui: &State| {
            let (j, f_u, _) = model.jacobian_supplied(u, port_open, ps, seg.motion, ui);
            (j, f_u)
        };
        // J(U_1) is the step's own Jacobian; the others are evaluated here.
        let stage_jac = (i > 0).then(|| jac(ui));
        let (jac_i, f_u) = match &stage_jac {
            Some((j, f_u)) => (j, *f_u),
            None if spool_moves => (&stages.jac, jac(ui).1),
            None => (&stages.jac, State::zeros()),
        };
        let pieces = any_param
            .then(|| model.param_pieces_supplied(u, port_open, ps, seg.motion, ui, stages.f[i]));
        for ((c, s0), w) in cols.iter().zip(s).zip(work.iter_mut()) {
            if c.kind == Kind::Delay {
                continue;
            }
            let mut du = *s0;
            for (dk, a) in w.dk[..i.min(5)].iter().zip(&STAGE_A[i]) {
                du += dk * *a;
            }
            let mut rhs = Model::jac_mul(jac_i, &du)
                + Model::jac_mul(&w.d_jac, &stages.k[i])
                + w.d_ft * (STAGE_DT[i] * h);
            for (dk, c) in w.dk[..i].iter().zip(&STAGE_C[i]) {
                rhs += dk * (c * ih);
            }
            if let (Some(param), Some(p)) = (c.param, &pieces) {
                rhs += p.derivative_of(param);
            }
            // The spool columns' opening sensitivity (a parameter's, or a command phase's).
            if c.param.is_some() || matches!(c.kind, Kind::Phase(..)) {
                if let (Some((op_p, op_m)), None) = (&c.pieces, held) {
                    let du_dp = (op_p.state(ts).u - op_m.state(ts).u) / (2.0 * c.eps);
                    rhs += f_u * du_dp;
                }
            }
            w.dk[i] = stages.lu.solve(rhs);
            if i == 5 {
                w.du6 = du;
            }
        }
    }
    res.clear();
    for ((c, s0), w) in cols.iter().zip(s).zip(work.iter()) {
        if c.kind == Kind::Delay {
            let zero = State::zeros();
            res.push((zero, zero, zero, zero));
            continue;
        }
        let s1 = w.du6 + w.dk[5];
        let mut d1 = State::zeros();
        let mut d2 = State::zeros();
        for (dk, (h1, h2)) in w.dk[..5].iter().zip(DENSE_H[0].iter().zip(&DENSE_H[1])) {
            d1 += dk * *h1;
            d2 += dk * *h2;
        }
        if !s1.iter().all(|v| v.is_finite()) {
            return Err(SensError::Unsupported("a sensitivity is not finite".into()));
        }
        res.push((*s0, s1, d1, d2));
    }
    Ok(())
}

/// The sensitivity jump at event `k`, landed on at `(t_e, x⁻)` (module doc, **Jumps**).
#[allow(clippy::too_many_arguments)]
fn jump(
    seg: &Segment<'_>,
    model: &Model,
    events: &Events<'_>,
    k: usize,
    t_e: f64,
    x: &State,
    cols: &[Col],
    s: &mut [State],
) -> Result<(), SensError> {
    let ev = &events.list[k];
    let f_minus = seg.rhs(t_e, x);
    let (x_plus, motion_plus, reset) = match ev {
        Ev::Top(_) | Ev::Bottom => {
            let mut xp = *x;
            let m = hit_end_stop(model, &mut xp, matches!(ev, Ev::Top(_)));
            (xp, m, true)
        }
        Ev::Release(_) => (*x, Motion::Free, false),
        Ev::Level { .. } => {
            return Err(SensError::Unsupported("position trigger".into()));
        }
    };
    let after = Segment {
        model,
        opening: seg.opening,
        motion: motion_plus,
        supply: seg.supply,
    };
    let f_plus = after.rhs(t_e, &x_plus);
    let g_dot = events.g_dot(k, x, &f_minus);
    if g_dot == 0.0 || !g_dot.is_finite() {
        return Err(SensError::Unsupported(
            "an event reached tangentially".into(),
        ));
    }
    for (c, sj) in cols.iter().zip(s.iter_mut()) {
        if c.kind == Kind::Delay {
            continue;
        }
        let g_p = if c.eps > 0.0 {
            (event_g(ev, &c.plus, x) - event_g(ev, &c.minus, x)) / (2.0 * c.eps)
        } else {
            0.0
        };
        let dtau = -(events.g_dot(k, x, sj) + g_p) / g_dot;
        let mut before = *sj + f_minus * dtau;
        if reset {
            before[V] = 0.0;
            before[Y] = match ev {
                Ev::Top(_) => (c.plus.rig.stroke - c.minus.rig.stroke) / (2.0 * c.eps),
                _ => 0.0,
            };
        }
        *sj = before - f_plus * dtau;
    }
    Ok(())
}
