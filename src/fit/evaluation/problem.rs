//! The least-squares problem of a fit: the parameter transform, the weighted residuals of
//! every trace and their Jacobian, as an argmin `Operator` + `Jacobian` (for
//! Levenberg–Marquardt) and `CostFunction` (for Nelder–Mead).
//!
//! **Coordinates θ.** One entry per free rig parameter, then one per trace for its initial
//! position `y0` (a nuisance parameter: the first sample is noisy, and the run's start
//! determines the whole trajectory), then one per trace whose command phase is fitted
//! (`# throttle_replay = auto` with an isolated jump: where inside its sample period the
//! logged jumps act, [`super::replay::CommandJump::instant`]; a property of the logging
//! set-up, another nuisance), then, for each per-trace parameter (`per_trace`, see
//! [`Setup::per_trace`]), one value per trace, parameter after parameter. A per-trace
//! value touches its own trace only, so it is a trace coordinate like `y0`: its column
//! is the shared column restricted to the trace's rows, its leverage is 1, and
//! [`Setup::without_trace`] drops it. A parameter with `log_scale` in [`crate::params::PARAMS`] is
//! fitted as `ln(value)` (so 1e-5 m³ and 1e9 Pa are steered alike and stay positive); any
//! other as `value / scale`; `y0` as `y0 / 1 mm`; a phase as itself, bounded to [0, 1]
//! (0 is the sample that first logs the new value, so a controller's log, which sits
//! there, is reachable). Bounds are mapped through the same transform.
//!
//! **Residuals.** For each trace, channel (position and every pressure present) and
//! measured sample: `(model − measured) / σ`, with `σ` the channel's noise level in that
//! trace (see [`super::noise`]). Order: trace by trace, channel by channel in
//! [`Channel::ALL`] order, samples in time order.
//!
//! **Jacobian.** [`Evaluator::jacobian`]: the forward sensitivities of
//! [`crate::sensitivity`] (one run per trace, exact for the discrete solution) wherever
//! they cover a (column, trace) pair — the search's (at its rtol, the step Jacobian's
//! derivative one-sided), the final covariance's and the score tests' (central) — and
//! differences in θ elsewhere: forward in the search, central for the final Jacobian,
//! each perturbed run frozen on the nominal run's step sequence ([`mod@super::replay`]),
//! so the quotient differentiates the discrete solution without step-selection noise.
//! The runs are independent tasks, one per trace for the sensitivities and one per
//! (trace, column) pair that touches the trace for the differences (a `y0` column only
//! touches its own trace), executed with rayon and assembled in a fixed order: the result
//! does not depend on the thread count.

use super::noise::estimate_sigma;
use super::replay::{channel_value, Frozen, ReplayInput, StepPlan, PHASE_START};
use super::schedule::TraceOrder;
use crate::error::{InputError, SimError};
use crate::model::State;
use crate::params::{ParamInfo, Rig, Rule};
use crate::sensitivity::Curvature;
use crate::simulate::SimOptions;
use crate::trace::{Channel, Trace};
use argmin::core::{CostFunction, Error as ArgminError, Jacobian, Operator};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Unit of the `y0` coordinates: θ = y0 / 1 mm.
pub const Y0_UNIT: f64 = 1e-3;

/// Finite-difference step in θ: a relative change of 1e-4 for a log-scaled parameter
/// (θ = ln value, so the value moves by the factor e^1e-4), 1e-4 of its `scale` for the
/// others, 1e-4 mm (0.1 µm) for a `y0`.
pub const FD_STEP: f64 = 1e-4;

/// A free rig parameter and its transform.
#[derive(Debug, Clone)]
pub struct FreeParam {
    /// Name (a rig parameter).
    pub name: String,
    /// Table entry.
    pub info: &'static ParamInfo,
    /// Fitted as `ln(value)` (else as `value / scale`).
    pub log: bool,
    /// Lower bound in θ.
    pub lo: f64,
    /// Upper bound in θ.
    pub hi: f64,
    /// Start value (natural units, inside the bounds).
    pub start: f64,
    /// Bounds in natural units, exactly as given (θ bounds are derived from them).
    pub bounds: (f64, f64),
}

impl FreeParam {
    /// θ of a natural value.
    pub fn to_theta(&self, v: f64) -> f64 {
        if self.log {
            v.ln()
        } else {
            v / self.info.scale
        }
    }

    /// Natural value of a θ.
    pub fn from_theta(&self, th: f64) -> f64 {
        if self.log {
            th.exp()
        } else {
            th * self.info.scale
        }
    }

    /// d value / d θ at θ (for standard errors in natural units).
    pub fn dvalue_dtheta(&self, th: f64) -> f64 {
        if self.log {
            th.exp()
        } else {
            self.info.scale
        }
    }
}

/// The measured samples of one channel of one trace.
#[derive(Debug, Clone)]
pub struct ChannelData {
    /// Which channel.
    pub channel: Channel,
    /// Sample indices with a value.
    pub idx: Vec<usize>,
    /// The measured values at those samples (SI).
    pub meas: Vec<f64>,
    /// Noise level used as the weight `1/σ`.
    pub sigma: f64,
    /// Whether `sigma` was given rather than estimated.
    pub sigma_given: bool,
    /// Whether the channel's sensor offset is eliminated (see [`has_sensor_offset`]).
    pub offset_free: bool,
}

impl ChannelData {
    /// Model minus measurement in SI units at this channel's samples of the model states
    /// `x`, with the sensor offset eliminated where it is: what RMSEs are computed from.
    pub fn raw_residuals(&self, x: &[State]) -> Vec<f64> {
        let mut d: Vec<f64> = self
            .idx
            .iter()
            .zip(&self.meas)
            .map(|(&i, &m)| channel_value(self.channel, &x[i]).unwrap() - m)
            .collect();
        if self.offset_free && !d.is_empty() {
            remove_mean(&mut d);
        }
        d
    }
}

/// One trace prepared for the fit.
#[derive(Debug, Clone)]
pub struct TraceData {
    /// Source (file path).
    pub source: String,
    /// Replay input.
    pub input: ReplayInput,
    /// Channels with residuals.
    pub channels: Vec<ChannelData>,
    /// Start value of `y0`: the first position sample.
    pub y0_start: f64,
    /// Number of samples.
    pub n_samples: usize,
    /// Offset of this trace's residuals in the residual vector.
    pub offset: usize,
    /// Number of residuals of this trace.
    pub len: usize,
    /// The run's oil temperature, °C (`# oil_temp_c`; [`crate::thermal`]).
    pub oil_temp: Option<f64>,
}

impl TraceData {
    /// Prepares a trace: replay input, channels with data, noise levels (`noise` gives
    /// `σ` per channel name; the rest is estimated).
    pub fn new(trace: &Trace, noise: &[(String, f64)]) -> Result<TraceData, InputError> {
        let input = ReplayInput::from_trace(trace)?;
        if trace.len() < 3 {
            return Err(InputError::new(format!(
                "{}: only {} samples: a fit needs at least 3",
                trace.source,
                trace.len()
            )));
        }
        let mut channels = vec![];
        for c in Channel::FITTED {
            let values: Vec<Option<f64>> = (0..trace.len()).map(|i| trace.value(c, i)).collect();
            let idx: Vec<usize> = (0..values.len()).filter(|&i| values[i].is_some()).collect();
            if idx.is_empty() {
                continue;
            }
            let given = noise.iter().rev().find(|(n, _)| n == c.name()).map(|p| p.1);
            if c != Channel::Position && idx.iter().all(|&i| values[i] == Some(0.0)) {
                // No absolute pressure is 0 Pa: this is a sensor that is not plugged in.
                return Err(InputError::new(format!(
                    "{}: channel '{}' reads 0 Pa (absolute) in every sample, which no \
                     pressure is: an unplugged sensor? drop the column (or map it away)",
                    trace.source,
                    c.name()
                )));
            }
            let sigma = match given {
                Some(s) => s,
                None => estimate_sigma(&values).ok_or_else(|| {
                    InputError::new(format!(
                        "{}: channel '{}' has no three consecutive samples to estimate its \
                         noise level from; give it with `noise` {}=SIGMA",
                        trace.source,
                        c.name(),
                        c.name()
                    ))
                })?,
            };
            channels.push(ChannelData {
                channel: c,
                meas: idx.iter().map(|&i| values[i].unwrap()).collect(),
                idx,
                sigma,
                sigma_given: given.is_some(),
                offset_free: has_sensor_offset(c),
            });
        }
        let len = channels.iter().map(|c| c.idx.len()).sum();
        let oil_temp = crate::thermal::trace_oil_temp(trace)?;
        Ok(TraceData {
            oil_temp,
            source: trace.source.clone(),
            input,
            channels,
            y0_start: trace.position[0],
            n_samples: trace.len(),
            offset: 0,
            len,
        })
    }

    /// Weighted residuals of model states `x` (at the trace's samples) into `out`.
    pub fn residuals_into(&self, x: &[State], out: &mut [f64]) {
        let mut o = 0;
        for ch in &self.channels {
            let start = o;
            for (&i, &m) in ch.idx.iter().zip(&ch.meas) {
                out[o] = (channel_value(ch.channel, &x[i]).unwrap() - m) / ch.sigma;
                o += 1;
            }
            if ch.offset_free && o > start {
                remove_mean(&mut out[start..o]);
            }
        }
    }

    /// Keeps the pressure sensors' absolute readings (no offset elimination), for traces
    /// whose sensors are known to be referenced.
    pub fn keep_absolute_pressures(&mut self) {
        for c in &mut self.channels {
            c.offset_free = false;
        }
    }

    /// Number of sensor offsets this trace's residuals are free of (one per pressure
    /// channel): each costs one degree of freedom.
    pub fn n_offsets(&self) -> usize {
        self.channels.iter().filter(|c| c.offset_free).count()
    }
}

/// Whether a channel's sensor has an unknown constant offset that the fit eliminates.
///
/// Pressure transducers read with an offset of the order of a kPa (drift, mounting, the
/// gauge reference), which the model cannot know and which would otherwise bias every
/// parameter. Each pressure channel of each trace gets its own offset, eliminated by
/// variable projection: the residuals of the channel have their mean removed, which is
/// exactly the least-squares offset, so the Jacobian (taken of these residuals) is the
/// projected one and no extra column is needed. The position sensor is referenced at
/// the start of each trace by the `y0` nuisance instead.
pub fn has_sensor_offset(c: Channel) -> bool {
    c.is_pressure()
}

/// Subtracts the mean of `v` from each element.
pub fn remove_mean(v: &mut [f64]) {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    for x in v {
        *x -= mean;
    }
}

/// Everything a fit evaluates: the base rig, the free parameters, the traces.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Rig with the non-free parameters (and the start values of the free ones).
    pub base: Rig,
    /// Free parameters in θ order.
    pub free: Vec<FreeParam>,
    /// Traces in θ / residual order.
    pub traces: Vec<TraceData>,
    /// Integration options of every run.
    pub opts: SimOptions,
    /// Total number of residuals.
    pub m: usize,
    /// The order the per-trace work is handed to the threads (longest first; only the
    /// schedule depends on it, never a result).
    pub order: TraceOrder,
    /// The traces whose command phase is a θ coordinate, in θ order (after the `y0`s).
    pub phased: Vec<usize>,
    /// The free parameters with one value per trace (`per_trace`), in θ order after the
    /// command phases: parameter `p`'s value in trace `k` is θ coordinate
    /// [`Setup::per_trace_index`]`(p, k)`. They are not in `free`.
    pub per_trace: Vec<FreeParam>,
}

fn rule_interval(rule: Rule) -> (f64, f64) {
    match rule {
        Rule::Finite => (f64::NEG_INFINITY, f64::INFINITY),
        Rule::NonNegative => (0.0, f64::INFINITY),
        Rule::Positive => (0.0, f64::INFINITY),
        Rule::Between(a, b) => {
            let m = 1e-9 * (b - a);
            (a + m, b - m)
        }
        Rule::FromBelow(a, b) => (a, b - 1e-9 * (b - a)),
    }
}

/// An error of the fit settings, as [`crate::fit::vocabulary::settings::SettingsError`] names it (the
/// setting, never a flag): the set-up re-checks the settings against the rig, for the
/// callers that did not check them first.
fn setting(field: &'static str, value: Option<String>, why: String) -> InputError {
    crate::fit::vocabulary::settings::SettingsError { field, value, why }.into()
}

/// The rig's own rules and a trace to fit, checked before the settings are.
fn check_rig_and_traces(rig: &Rig, traces: &[Trace]) -> Result<(), InputError> {
    rig.validate().map_err(|e| e.context("rig"))?;
    if traces.is_empty() {
        return Err(InputError::new("no trace to fit"));
    }
    Ok(())
}

/// The free parameters `free` of `rig`, each with its θ transform and bounds (the rule's
/// interval, narrowed by `bounds`), and the warnings of start values moved into them.
fn free_params(
    rig: &Rig,
    free: &[String],
    bounds: &[(String, f64, f64)],
) -> Result<(Vec<FreeParam>, Vec<String>), InputError> {
    // The settings on their own (tolerance, noise levels, ...) were checked by
    // `FitSettings::validate`; what needs the rig is checked here.
    let mut warnings = vec![];
    let mut params: Vec<FreeParam> = vec![];
    for name in free {
        let name = name.trim();
        let info = Rig::info(name).map_err(|e| setting("free", None, e.to_string()))?;
        if params.iter().any(|p| p.name == name) {
            return Err(setting("free", None, format!("'{name}' is named twice")));
        }
        let v = rig.get(name).expect("known name");
        let log = info.log_scale;
        if log && v <= 0.0 {
            return Err(setting(
                "free",
                Some(name.to_string()),
                format!(
                    "the start value {v} must be > 0 (the parameter is fitted in log \
                     space); give one with `set` {name}=VALUE"
                ),
            ));
        }
        let (rlo, rhi) = rule_interval(info.rule);
        let (dlo, dhi) = if log {
            (v / 100.0, v * 100.0)
        } else {
            (v - 100.0 * info.scale, v + 100.0 * info.scale)
        };
        params.push(FreeParam {
            name: name.to_string(),
            info,
            log,
            lo: f64::NAN,
            hi: f64::NAN,
            start: v,
            bounds: (f64::NAN, f64::NAN),
        });
        let p = params.last_mut().unwrap();
        let (mut lo, mut hi) = (dlo.max(rlo), dhi.min(rhi));
        for (bn, blo, bhi) in bounds {
            if bn.trim() != name {
                continue;
            }
            if blo.is_nan() || bhi.is_nan() || blo >= bhi {
                return Err(setting(
                    "bounds",
                    Some(format!("{name}={blo}:{bhi}")),
                    "the lower bound must be below the upper bound".into(),
                ));
            }
            if log && *blo <= 0.0 {
                return Err(setting(
                    "bounds",
                    Some(format!("{name}={blo}:{bhi}")),
                    format!("{name} is fitted in log space, so its lower bound must be > 0"),
                ));
            }
            lo = blo.max(rlo);
            hi = bhi.min(rhi);
            if lo >= hi {
                return Err(setting(
                    "bounds",
                    Some(format!("{name}={blo}:{bhi}")),
                    format!("no admissible value ({name} {})", rule_text(info.rule)),
                ));
            }
        }
        if log && lo <= 0.0 {
            lo = hi.min(v) * 1e-12;
        }
        if v < lo || v > hi {
            let moved = v.clamp(lo, hi);
            warnings.push(format!(
                "the start value of {name} ({v:e}) lies outside its bounds [{lo:e}, \
                 {hi:e}]; the fit starts from {moved:e}"
            ));
            p.start = moved;
        }
        p.lo = p.to_theta(lo);
        p.hi = p.to_theta(hi);
        p.bounds = (lo, hi);
    }
    for (bn, _, _) in bounds {
        if !params.iter().any(|p| p.name == bn.trim()) {
            Rig::info(bn.trim()).map_err(|e| setting("bounds", None, e.to_string()))?;
            return Err(setting(
                "bounds",
                None,
                format!("'{}' is not a free parameter (add it to `free`)", bn.trim()),
            ));
        }
    }
    Ok((params, warnings))
}

impl Setup {
    /// Checks the settings against the rig and the traces and prepares the problem.
    /// Returns the setup and warnings (a start value moved into its bounds).
    pub fn new(
        rig: &Rig,
        traces: &[Trace],
        free: &[String],
        bounds: &[(String, f64, f64)],
        noise: &[(String, f64)],
        opts: SimOptions,
    ) -> Result<(Setup, Vec<String>), InputError> {
        Setup::new_per_trace(rig, traces, free, &[], bounds, noise, opts)
    }

    /// The free parameter `name` given one value per trace (a trace coordinate, see the
    /// module docs); with `fit_rule`, refused on fewer than two traces (a fit of one
    /// trace would fit it shared). Without it, for a plan: a planned run's own value is a
    /// nuisance of that run even alone.
    fn move_per_trace(&mut self, name: &str, fit_rule: bool) -> Result<(), InputError> {
        let Some(i) = self.free.iter().position(|p| p.name == name) else {
            Rig::info(name).map_err(|e| setting("per_trace", None, e.to_string()))?;
            return Err(setting(
                "per_trace",
                Some(name.to_string()),
                format!("{name} is not fitted: a per-trace parameter must be in `free` too"),
            ));
        };
        if fit_rule && self.traces.len() < 2 {
            return Err(setting(
                "per_trace",
                Some(name.to_string()),
                format!(
                    "one value of {name} per trace needs two traces or more (this fit has {}); \
                     with one trace, fit it shared",
                    self.traces.len()
                ),
            ));
        }
        let p = self.free.remove(i);
        self.per_trace.push(p);
        Ok(())
    }

    /// This set-up with the free parameters `names` given one value per trace, on any
    /// number of traces: what a plan needs of a fit with per-trace parameters, where each
    /// run's own value (a planned run's too) is a nuisance coordinate of that run.
    pub fn with_trace_coordinates(mut self, names: &[String]) -> Result<Setup, InputError> {
        for name in names {
            self.move_per_trace(name.trim(), false)?;
        }
        Ok(self)
    }

    /// [`Setup::new`] with the free parameters `per_trace` (each among `free`) fitted
    /// with one value per trace.
    pub fn new_per_trace(
        rig: &Rig,
        traces: &[Trace],
        free: &[String],
        per_trace: &[String],
        bounds: &[(String, f64, f64)],
        noise: &[(String, f64)],
        opts: SimOptions,
    ) -> Result<(Setup, Vec<String>), InputError> {
        if free.is_empty() {
            return Err(setting(
                "free",
                None,
                "name at least one rig parameter to fit".into(),
            ));
        }
        check_rig_and_traces(rig, traces)?;
        let (params, warnings) = free_params(rig, free, bounds)?;
        let mut setup = Setup::build(rig, traces, params, noise, opts)?;
        for name in per_trace {
            setup.move_per_trace(name.trim(), true)?;
        }
        if setup.free.is_empty() && setup.per_trace.is_empty() {
            return Err(setting(
                "free",
                None,
                "name at least one rig parameter to fit".into(),
            ));
        }
        setup.check_oil_temps()?;
        Ok((setup, warnings))
    }

    /// Every trace carries an oil temperature where the rig follows it or a thermal
    /// coefficient is fitted ([`crate::thermal`]): the set-up's one-line error names the
    /// first trace without one.
    fn check_oil_temps(&self) -> Result<(), InputError> {
        let thermal_free = self
            .free
            .iter()
            .chain(&self.per_trace)
            .find(|p| p.name.starts_with("thermal_k_"));
        for td in &self.traces {
            if td.oil_temp.is_some() {
                continue;
            }
            if let Some(p) = thermal_free {
                return Err(InputError::for_file(
                    td.source.clone(),
                    format!(
                        "no oil temperature ('# {} = ...'), so {} cannot be fitted: it is                          the change of c_eta/e_oil with the oil temperature of the runs                          (docs/effects.md, \"Oil temperature\")",
                        crate::thermal::OIL_TEMP_KEY,
                        p.name
                    ),
                )
                .with_key(crate::thermal::OIL_TEMP_KEY));
            }
            crate::thermal::run_rig(&self.base, None, &td.source)?;
        }
        Ok(())
    }

    /// A setup that fits only the `y0` of one trace (validation of a fitted rig).
    pub fn new_y0_only(
        rig: &Rig,
        trace: &Trace,
        noise: &[(String, f64)],
        opts: SimOptions,
    ) -> Result<(Setup, Vec<String>), InputError> {
        let traces = std::slice::from_ref(trace);
        check_rig_and_traces(rig, traces)?;
        Ok((Setup::build(rig, traces, vec![], noise, opts)?, vec![]))
    }

    /// The problem of the free parameters `params` (their start values set into `rig`)
    /// over `traces`.
    fn build(
        rig: &Rig,
        traces: &[Trace],
        params: Vec<FreeParam>,
        noise: &[(String, f64)],
        opts: SimOptions,
    ) -> Result<Setup, InputError> {
        let mut base = *rig;
        for p in &params {
            *base.get_mut(&p.name).unwrap() = p.start;
        }
        base.validate().map_err(|e| e.context("start rig"))?;
        // Each trace's data (its noise estimates sort its samples) side by side; the
        // first bad trace in order is the one named.
        let built: Vec<Result<TraceData, InputError>> = traces
            .par_iter()
            .map(|tr| TraceData::new(tr, noise))
            .collect();
        let mut tds = vec![];
        let mut m = 0;
        for td in built {
            let mut td = td?;
            td.offset = m;
            m += td.len;
            tds.push(td);
        }
        Ok(Setup {
            base,
            free: params,
            order: TraceOrder::new(tds.len()),
            phased: phased_traces(&tds),
            traces: tds,
            opts,
            m,
            per_trace: vec![],
        })
    }

    /// The same problem without trace `k` (its rows, its `y0` and its command phase), for
    /// leave-one-trace-out refits; [`Setup::theta_without_trace`] maps a θ onto it.
    pub fn without_trace(&self, k: usize) -> Setup {
        let mut s = self.clone();
        s.traces.remove(k);
        s.order = TraceOrder::new(s.traces.len());
        s.phased = phased_traces(&s.traces);
        let mut m = 0;
        for td in &mut s.traces {
            td.offset = m;
            m += td.len;
        }
        s.m = m;
        s
    }

    /// θ of [`Setup::without_trace`]`(k)`: `th` without trace `k`'s `y0` and phase.
    pub fn theta_without_trace(&self, th: &DVector<f64>, k: usize) -> DVector<f64> {
        let drop = self.trace_coordinates(k);
        DVector::from_iterator(
            th.len() - drop.len(),
            (0..th.len()).filter(|i| !drop.contains(i)).map(|i| th[i]),
        )
    }

    /// The θ coordinates that belong to trace `k` alone (its `y0` and command phase): the Jacobian
    /// columns that touch only its rows, profiled out of its information about the rig
    /// (`crate::fit::intervals::leverage`), and the coordinates [`Setup::without_trace`] drops. A new
    /// per-trace coordinate is listed here.
    pub fn trace_coordinates(&self, k: usize) -> Vec<usize> {
        (self.free.len()..self.n_theta())
            .filter(|&i| self.nuisance_trace(i) == Some(k))
            .collect()
    }

    /// Number of θ coordinates (free parameters, one `y0` per trace, one phase per
    /// phased trace).
    pub fn n_theta(&self) -> usize {
        self.per_trace_start() + self.per_trace.len() * self.traces.len()
    }

    /// θ index of the first per-trace value (after the command phases).
    fn per_trace_start(&self) -> usize {
        self.free.len() + self.traces.len() + self.phased.len()
    }

    /// θ index of per-trace parameter `p`'s value in trace `k`.
    pub fn per_trace_index(&self, p: usize, k: usize) -> usize {
        self.per_trace_start() + p * self.traces.len() + k
    }

    /// The per-trace parameter and trace of θ coordinate `i`, if it is a per-trace value.
    pub fn per_trace_of(&self, i: usize) -> Option<(usize, usize)> {
        let s = self.per_trace_start();
        let nt = self.traces.len();
        (i >= s && nt > 0 && i < self.n_theta()).then(|| ((i - s) / nt, (i - s) % nt))
    }

    /// The transform of θ coordinate `i` where it is a rig parameter's (shared or
    /// per-trace).
    pub fn param_of(&self, i: usize) -> Option<&FreeParam> {
        self.free
            .get(i)
            .or_else(|| self.per_trace_of(i).map(|(p, _)| &self.per_trace[p]))
    }

    /// θ index of trace `k`'s command phase, if it is fitted.
    pub fn phase_index(&self, k: usize) -> Option<usize> {
        let p = self.phased.iter().position(|&t| t == k)?;
        Some(self.free.len() + self.traces.len() + p)
    }

    /// Trace `k`'s command phase at θ where it is fitted (`None`: the phase its replay
    /// input fixes, or none).
    pub fn phase_at(&self, th: &DVector<f64>, k: usize) -> Option<f64> {
        self.phase_index(k).map(|i| th[i])
    }

    /// The trace a nuisance coordinate `i` belongs to (`None` for a rig parameter, which
    /// touches every trace).
    pub fn nuisance_trace(&self, i: usize) -> Option<usize> {
        let (nf, nt) = (self.free.len(), self.traces.len());
        if i < nf {
            None
        } else if i < nf + nt {
            Some(i - nf)
        } else if let Some((_, k)) = self.per_trace_of(i) {
            Some(k)
        } else {
            Some(self.phased[i - nf - nt])
        }
    }

    /// Whether θ coordinate `i` moves trace `k`'s residuals.
    pub fn touches(&self, i: usize, k: usize) -> bool {
        self.nuisance_trace(i).is_none_or(|t| t == k)
    }

    /// The start point θ₀.
    pub fn theta0(&self) -> DVector<f64> {
        let mut th: Vec<f64> = self.free.iter().map(|p| p.to_theta(p.start)).collect();
        for t in &self.traces {
            th.push(t.y0_start.clamp(0.0, self.base.stroke) / Y0_UNIT);
        }
        for &k in &self.phased {
            th.push(self.traces[k].input.phase.unwrap_or(PHASE_START));
        }
        for p in &self.per_trace {
            th.extend(self.traces.iter().map(|_| p.to_theta(p.start)));
        }
        DVector::from_vec(th)
    }

    /// Lower bounds of θ.
    pub fn lower(&self) -> DVector<f64> {
        let mut v: Vec<f64> = self.free.iter().map(|p| p.lo).collect();
        v.extend(self.traces.iter().map(|_| 0.0));
        v.extend(self.phased.iter().map(|_| 0.0));
        for p in &self.per_trace {
            v.extend(self.traces.iter().map(|_| p.lo));
        }
        DVector::from_vec(v)
    }

    /// Upper bounds of θ.
    pub fn upper(&self) -> DVector<f64> {
        let mut v: Vec<f64> = self.free.iter().map(|p| p.hi).collect();
        v.extend(self.traces.iter().map(|_| self.base.stroke / Y0_UNIT));
        v.extend(self.phased.iter().map(|_| 1.0));
        for p in &self.per_trace {
            v.extend(self.traces.iter().map(|_| p.hi));
        }
        DVector::from_vec(v)
    }

    /// Largest Levenberg–Marquardt step per θ coordinate: 1 for rig parameters (a factor
    /// e = 2.7 in log space, one `scale` otherwise), 1 mm for `y0`, half a sample period
    /// for a command phase.
    pub fn max_step(&self) -> DVector<f64> {
        let mut v: Vec<f64> = self.free.iter().map(|_| 1.0).collect();
        v.extend(self.traces.iter().map(|_| 1e-3 / Y0_UNIT));
        v.extend(self.phased.iter().map(|_| 0.5));
        v.extend((0..self.per_trace.len() * self.traces.len()).map(|_| 1.0));
        DVector::from_vec(v)
    }

    /// The rig at θ; an error if a value breaks its rule (a trial point to reject). A
    /// per-trace parameter has the mean of its traces' values here (the rig FIT.json
    /// reports); each trace runs on [`Setup::rig_for`].
    pub fn rig_at(&self, th: &DVector<f64>) -> Result<Rig, InputError> {
        let mut rig = self.shared_rig(th)?;
        for (p, fp) in self.per_trace.iter().enumerate() {
            let nt = self.traces.len();
            let mean = (0..nt)
                .map(|k| fp.from_theta(th[self.per_trace_index(p, k)]))
                .sum::<f64>()
                / nt as f64;
            rig.set(&fp.name, mean)?;
        }
        rig.validate()?;
        Ok(rig)
    }

    fn shared_rig(&self, th: &DVector<f64>) -> Result<Rig, InputError> {
        let mut rig = self.base;
        for (i, p) in self.free.iter().enumerate() {
            rig.set(&p.name, p.from_theta(th[i]))?;
        }
        Ok(rig)
    }

    /// The rig trace `k` runs on at θ: the shared parameters, the trace's own per-trace
    /// values, and the thermal law at its oil temperature ([`crate::thermal`]).
    pub fn rig_for(&self, th: &DVector<f64>, k: usize) -> Result<Rig, InputError> {
        let mut rig = self.shared_rig(th)?;
        for (p, fp) in self.per_trace.iter().enumerate() {
            rig.set(&fp.name, fp.from_theta(th[self.per_trace_index(p, k)]))?;
        }
        rig.validate()?;
        let td = &self.traces[k];
        crate::thermal::run_rig(&rig, td.oil_temp, &td.source)
    }

    /// Every trace's rig at θ ([`Setup::rig_for`]), as a trial point's error.
    fn rigs_at(&self, th: &DVector<f64>) -> Result<Vec<Rig>, EvalError> {
        (0..self.traces.len())
            .map(|k| {
                self.rig_for(th, k)
                    .map_err(|e| EvalError::Params(e.to_string()))
            })
            .collect()
    }

    /// `∂(value the model sees in trace k)/∂θ_i` for rig-parameter coordinate `i` and
    /// the run rig `run` of trace `k`, with the rig parameter whose sensitivity column
    /// carries it: the parameter itself, or for a thermal coefficient the quantity it
    /// moves (`c_eta` or `e_oil`, by `−(T − T_ref)` times its value at the run).
    fn sens_factor(&self, th: &DVector<f64>, i: usize, k: usize, run: &Rig) -> f64 {
        let p = self.param_of(i).expect("a rig-parameter coordinate");
        let t = self.traces[k].oil_temp;
        let dt = t.map_or(0.0, |t| t - crate::thermal::T_REF_C);
        match p.name.as_str() {
            "thermal_k_eta" => -dt * run.c_eta * p.info.scale,
            "thermal_k_oil" => -dt * run.e_oil * p.info.scale,
            name => {
                let g = match (name, t) {
                    ("c_eta", Some(t)) => crate::thermal::factor(run.thermal_k_eta, t),
                    ("e_oil", Some(t)) => crate::thermal::factor(run.thermal_k_oil, t),
                    _ => 1.0,
                };
                p.dvalue_dtheta(th[i]) * g
            }
        }
    }

    /// `y0` of trace `k` at θ.
    pub fn y0_at(&self, th: &DVector<f64>, k: usize) -> f64 {
        th[self.free.len() + k] * Y0_UNIT
    }

    /// Names of the θ coordinates: the free parameters, then `y0[SOURCE]`, then
    /// `command_phase[SOURCE]`.
    pub fn theta_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.free.iter().map(|p| p.name.clone()).collect();
        v.extend(self.traces.iter().map(|t| format!("y0[{}]", t.source)));
        v.extend(
            self.phased
                .iter()
                .map(|&k| format!("command_phase[{}]", self.traces[k].source)),
        );
        for p in &self.per_trace {
            v.extend(
                self.traces
                    .iter()
                    .map(|t| format!("{}[{}]", p.name, t.source)),
            );
        }
        v
    }
}

/// The traces whose command phase the fit estimates ([`ReplayInput::phase_is_free`]).
fn phased_traces(traces: &[TraceData]) -> Vec<usize> {
    (0..traces.len())
        .filter(|&k| traces[k].input.phase_is_free())
        .collect()
}

fn rule_text(rule: Rule) -> String {
    match rule {
        Rule::Finite => "must be finite".into(),
        Rule::NonNegative => "must be >= 0".into(),
        Rule::Positive => "must be > 0".into(),
        Rule::Between(a, b) => format!("must lie strictly between {a} and {b}"),
        Rule::FromBelow(a, b) => format!("must be >= {a} and < {b}"),
    }
}

/// A trial point that could not be evaluated (a rule broken, a simulation failed).
#[derive(Debug, Clone, PartialEq)]
pub enum EvalError {
    /// The parameters break a rule of the parameter table.
    Params(String),
    /// A replay failed.
    Sim(String, SimError),
}

impl std::fmt::Display for EvalError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EvalError::Params(m) => write!(f, "inadmissible parameters: {m}"),
            EvalError::Sim(src, e) => write!(f, "{src}: replay failed: {e}"),
        }
    }
}

/// Nominal runs at one point: residuals and the step plans for frozen perturbations.
#[derive(Debug, Clone)]
pub struct Nominal {
    /// Full θ.
    pub theta: DVector<f64>,
    /// Residual vector.
    pub r: DVector<f64>,
    /// Step plan of each trace.
    pub plans: Vec<StepPlan>,
    /// Model states of each trace at its samples.
    pub states: Vec<Vec<State>>,
}

/// Evaluation engine shared by the solvers: counts simulations, caches the last two nominal
/// points. A set of θ coordinates can be held fixed (profile likelihood): the solver then
/// sees only the `active` ones.
pub struct Evaluator<'a> {
    /// The problem.
    pub setup: &'a Setup,
    /// Simulation counter (shared by all evaluators of a fit).
    pub sims: &'a AtomicU64,
    /// Progress display.
    pub progress: Option<&'a indicatif::ProgressBar>,
    /// Full θ with the fixed values (active entries are overwritten).
    pub template: DVector<f64>,
    /// θ indices the solver varies, in order.
    pub active: Vec<usize>,
    /// The last [`NOMINAL_CACHE`] nominal points, the most recent first.
    cache: Mutex<Vec<Arc<Nominal>>>,
    /// The point of the last Jacobian, which for LM is its last accepted point: kept
    /// apart from the cache, which the trials after it may have filled, so that
    /// [`Evaluator::cached`] still has the optimum a search stopped at on a rejected step.
    at_jacobian: Mutex<Option<Arc<Nominal>>>,
}

/// Nominal points an [`Evaluator`] keeps. Two, because LM's extrapolation evaluates a
/// longer step that fails and then wants the Jacobian at the point before it: with one,
/// that point was simulated again (a fifth of the search's runs on rig A's 4-trace fit).
const NOMINAL_CACHE: usize = 2;

impl<'a> Evaluator<'a> {
    /// An evaluator varying every θ coordinate.
    pub fn new(
        setup: &'a Setup,
        sims: &'a AtomicU64,
        progress: Option<&'a indicatif::ProgressBar>,
    ) -> Self {
        let n = setup.n_theta();
        Evaluator::varying(setup, sims, progress, DVector::zeros(n), (0..n).collect())
    }

    /// An evaluator with θ index `fixed` held at `value` (the others from `template`).
    pub fn with_fixed(
        setup: &'a Setup,
        sims: &'a AtomicU64,
        progress: Option<&'a indicatif::ProgressBar>,
        template: DVector<f64>,
        fixed: usize,
    ) -> Self {
        let active = (0..setup.n_theta()).filter(|&i| i != fixed).collect();
        Evaluator::varying(setup, sims, progress, template, active)
    }

    /// An evaluator varying the θ coordinates `active` (the others from `template`),
    /// with an empty cache.
    fn varying(
        setup: &'a Setup,
        sims: &'a AtomicU64,
        progress: Option<&'a indicatif::ProgressBar>,
        template: DVector<f64>,
        active: Vec<usize>,
    ) -> Self {
        Evaluator {
            setup,
            sims,
            progress,
            template,
            active,
            cache: Mutex::new(Vec::new()),
            at_jacobian: Mutex::new(None),
        }
    }

    /// An evaluator of the same setup that varies this one's active coordinates but
    /// `held`, which stay at their values in `template` (a full θ).
    pub fn holding(&self, held: &[usize], template: DVector<f64>) -> Evaluator<'a> {
        Evaluator {
            setup: self.setup,
            sims: self.sims,
            progress: self.progress,
            template,
            active: self
                .active
                .iter()
                .copied()
                .filter(|i| !held.contains(i))
                .collect(),
            cache: Mutex::new(Vec::new()),
            at_jacobian: Mutex::new(None),
        }
    }

    /// This evaluator with `nominal` (runs made at its θ by another evaluator of the same
    /// setup) in its cache, so that the point is not simulated again.
    pub fn with_nominal(self, nominal: Arc<Nominal>) -> Self {
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(0, nominal);
        self
    }

    /// The runs at full θ `th` if this evaluator still holds them (one of its last two
    /// points, or the point of its last Jacobian), for another evaluator of the same
    /// setup ([`Evaluator::with_nominal`]).
    pub fn cached(&self, th: &DVector<f64>) -> Option<Arc<Nominal>> {
        let at_jacobian = self
            .at_jacobian
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .chain(&at_jacobian)
            .find(|n| &n.theta == th)
            .cloned()
    }

    /// Full θ of an active-coordinate vector.
    pub fn full(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut th = self.template.clone();
        for (j, &i) in self.active.iter().enumerate() {
            th[i] = x[j];
        }
        th
    }

    /// Active coordinates of a full θ.
    pub fn reduce(&self, th: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(self.active.len(), self.active.iter().map(|&i| th[i]))
    }

    fn count(&self, n: u64) {
        self.sims.fetch_add(n, Ordering::Relaxed);
        if let Some(pb) = self.progress {
            pb.inc(n);
        }
    }

    /// Adaptive runs of every trace at full θ (in parallel), with their plans.
    pub fn nominal(&self, th: &DVector<f64>) -> Result<Arc<Nominal>, EvalError> {
        {
            let mut c = self.cache.lock().unwrap();
            if let Some(i) = c.iter().position(|n| &n.theta == th) {
                let hit = c.remove(i);
                c.insert(0, Arc::clone(&hit));
                return Ok(hit);
            }
        }
        let s = self.setup;
        let rigs = s.rigs_at(th)?;
        // Each worker writes its trace's residuals straight into their rows (consecutive
        // in trace order): the calling thread neither assembles nor copies them.
        let mut r = vec![0.0; s.m];
        let runs: Vec<_> = s
            .order
            .map_with(trace_slices(&mut r, &s.traces), |k, rows| {
                let td = &s.traces[k];
                let (out, plan) = td
                    .input
                    .run_adaptive(&rigs[k], s.y0_at(th, k), s.phase_at(th, k), &s.opts)
                    .map_err(|e| EvalError::Sim(td.source.clone(), e))?;
                td.residuals_into(&out.x, rows);
                Ok((out.x, plan))
            });
        self.count(s.traces.len() as u64);
        let mut plans = vec![];
        let mut states = vec![];
        for run in runs {
            let (x, plan) = run?;
            plans.push(plan);
            states.push(x);
        }
        let r = DVector::from_vec(r);
        s.order
            .learn(&plans.iter().map(StepPlan::n_steps).collect::<Vec<_>>());
        let nom = Arc::new(Nominal {
            theta: th.clone(),
            r,
            plans,
            states,
        });
        let mut c = self.cache.lock().unwrap();
        c.insert(0, Arc::clone(&nom));
        c.truncate(NOMINAL_CACHE);
        drop(c);
        Ok(nom)
    }

    /// Residuals at full θ.
    pub fn residuals(&self, th: &DVector<f64>) -> Result<DVector<f64>, EvalError> {
        Ok(self.nominal(th)?.r.clone())
    }

    /// Jacobian of the residuals with respect to the active coordinates at full θ:
    /// forward differences of frozen runs (central differences if `central`).
    pub fn jacobian_full(
        &self,
        th: &DVector<f64>,
        central: bool,
        step: f64,
    ) -> Result<DMatrix<f64>, EvalError> {
        let nom = self.nominal(th)?;
        let tasks = self.fd_tasks(th, central, step, |_, _| true);
        let mut jac = zeros(self.setup.m, self.active.len());
        self.fd_fill(th, &nom, &tasks, &mut jac)?;
        Ok(jac)
    }

    /// The Jacobian at full θ from the forward sensitivities wherever they cover a
    /// (column, trace) pair, by finite differences of frozen runs elsewhere (forward, or
    /// central if `central`, θ step `step`): every column of a trace the sensitivities do
    /// not cover (a law with position triggers). The search's Jacobian (at the search's
    /// rtol, exact for the discrete solution LM minimises; the assessment's is
    /// [`Evaluator::jacobian_precise`]).
    pub fn jacobian(
        &self,
        th: &DVector<f64>,
        central: bool,
        step: f64,
    ) -> Result<DMatrix<f64>, EvalError> {
        let curvature = if central {
            Curvature::Central
        } else {
            Curvature::Forward
        };
        self.jacobian_with(th, curvature, central, step)
    }

    /// [`Evaluator::jacobian`] with the sensitivities' `curvature` and the finite
    /// differences' stencil (`central_fd`) chosen apart.
    pub fn jacobian_with(
        &self,
        th: &DVector<f64>,
        curvature: Curvature,
        central_fd: bool,
        step: f64,
    ) -> Result<DMatrix<f64>, EvalError> {
        self.jacobian_mixed(th, curvature, central_fd, step, &[])
    }

    /// [`Evaluator::jacobian_with`], the traces `by_differences` taken by finite
    /// differences whatever the sensitivities cover: how a test reaches the fallback,
    /// which no dataset trace needs (a replay the sensitivities do not cover, or whose
    /// states differ from the nominal run's).
    fn jacobian_mixed(
        &self,
        th: &DVector<f64>,
        curvature: Curvature,
        central_fd: bool,
        step: f64,
        by_differences: &[usize],
    ) -> Result<DMatrix<f64>, EvalError> {
        let nom = self.nominal(th)?;
        *self.at_jacobian.lock().unwrap_or_else(|e| e.into_inner()) = Some(Arc::clone(&nom));
        let use_col: Vec<bool> = (0..self.active.len())
            .map(|j| crate::sensitivity::covers(&self.column(j, None)))
            .collect();
        let mut jac = zeros(self.setup.m, self.active.len());
        let covered = self.sens_fill(
            th,
            Some(&nom),
            &use_col,
            curvature,
            by_differences,
            &mut jac,
        )?;
        let tasks = self.fd_tasks(th, central_fd, step, |j, k| !use_col[j] || !covered[k]);
        self.fd_fill(th, &nom, &tasks, &mut jac)?;
        Ok(jac)
    }

    /// The sensitivity column of active coordinate `j` on trace `k` (a command phase's
    /// column needs its trace's jumps at θ `th`; without a trace, an empty list: what
    /// [`crate::sensitivity::covers`] is asked).
    fn column(&self, j: usize, at: Option<(usize, &DVector<f64>)>) -> crate::sensitivity::Column {
        use crate::sensitivity::Column;
        let s = self.setup;
        let i = self.active[j];
        if let Some(p) = s.param_of(i) {
            // A thermal coefficient moves the value it scales (`Setup::sens_factor`).
            return Column::Param(match p.name.as_str() {
                "thermal_k_eta" => "c_eta".into(),
                "thermal_k_oil" => "e_oil".into(),
                n => n.to_string(),
            });
        }
        if i < s.free.len() + s.traces.len() {
            return Column::Y0;
        }
        Column::Phase(at.map_or_else(Vec::new, |(k, th)| {
            let input = &s.traces[k].input;
            input.jump_shifts(s.phase_at(th, k).or(input.phase).unwrap_or(PHASE_START))
        }))
    }

    /// The finite-difference runs of the (active column `j`, trace `k`) pairs that `want`
    /// names: `(j, θ index i, k, signed step, whether the next task is its
    /// central-difference partner)`. A column whose central stencil would leave the
    /// bounds (a parameter on its bound, e.g. a friction of 0 that a negative step would
    /// make unphysical) falls back to a one-sided difference pointing into the box.
    fn fd_tasks(
        &self,
        th: &DVector<f64>,
        central: bool,
        step: f64,
        want: impl Fn(usize, usize) -> bool,
    ) -> Vec<FdTask> {
        let s = self.setup;
        let (lo, hi) = (s.lower(), s.upper());
        let mut tasks = vec![];
        for (j, &i) in self.active.iter().enumerate() {
            let fits_up = th[i] + step <= hi[i];
            let fits_down = th[i] - step >= lo[i];
            let two_sided = central && fits_up && fits_down;
            let h = if fits_up { step } else { -step };
            for k in 0..s.traces.len() {
                if !s.touches(i, k) || !want(j, k) {
                    continue;
                }
                if two_sided {
                    tasks.push((j, i, k, h, true));
                    tasks.push((j, i, k, -h, false));
                } else {
                    tasks.push((j, i, k, h, false));
                }
            }
        }
        tasks
    }

    /// Runs the finite-difference `tasks` (in parallel) and writes their quotients into
    /// `jac`, in task order.
    fn fd_fill(
        &self,
        th: &DVector<f64>,
        nom: &Nominal,
        tasks: &[FdTask],
        jac: &mut DMatrix<f64>,
    ) -> Result<(), EvalError> {
        let s = self.setup;
        let results: Vec<Result<Vec<f64>, EvalError>> = tasks
            .par_iter()
            .map(|&(_, i, k, h, _)| {
                let mut tp = th.clone();
                tp[i] += h;
                let td = &s.traces[k];
                let rig = s
                    .rig_for(&tp, k)
                    .map_err(|e| EvalError::Params(e.to_string()))?;
                let y0 = s.y0_at(&tp, k);
                let phase = s.phase_at(&tp, k);
                let x = match td.input.run_frozen(&rig, y0, phase, &nom.plans[k]) {
                    Ok(o) => o.x,
                    Err(Frozen::Mismatch) => {
                        // The event structure changed: an adaptive run is the honest answer.
                        self.count(1);
                        td.input
                            .run_adaptive(&rig, y0, phase, &s.opts)
                            .map_err(|e| EvalError::Sim(td.source.clone(), e))?
                            .0
                            .x
                    }
                    Err(Frozen::Sim(e)) => return Err(EvalError::Sim(td.source.clone(), e)),
                };
                let mut r = vec![0.0; td.len];
                td.residuals_into(&x, &mut r);
                Ok(r)
            })
            .collect();
        self.count(tasks.len() as u64);
        // Central differences: the + and − runs of a (column, trace) pair are adjacent.
        let mut it = tasks.iter().zip(results);
        while let Some((&(j, _, k, h, paired), res)) = it.next() {
            let rp = res?;
            let td = &s.traces[k];
            if paired {
                let (_, rm) = it.next().expect("paired task");
                let rm = rm?;
                for o in 0..td.len {
                    jac[(td.offset + o, j)] = (rp[o] - rm[o]) / (2.0 * h);
                }
            } else {
                for o in 0..td.len {
                    jac[(td.offset + o, j)] = (rp[o] - nom.r[td.offset + o]) / h;
                }
            }
        }
        Ok(())
    }
}

/// A finite-difference run of [`Evaluator::fd_tasks`].
type FdTask = (usize, usize, usize, f64, bool);

impl Evaluator<'_> {
    /// The assessment's Jacobian at full θ (the covariance's and the score tests'): the
    /// forward sensitivities where they cover the problem (exact for the discrete
    /// solution; the step Jacobian's derivative one-sided, within ~5e-6 per column of
    /// the central one), else central differences of frozen runs with θ step `fd_step`
    /// (the fallback; the test oracle is [`Evaluator::jacobian_full`],
    /// `tests/sensitivity.rs`).
    pub fn jacobian_precise(
        &self,
        th: &DVector<f64>,
        fd_step: f64,
    ) -> Result<DMatrix<f64>, EvalError> {
        self.jacobian_with(th, Curvature::Forward, true, fd_step)
    }

    /// Jacobian of the residuals with respect to the active coordinates at full θ from the
    /// forward sensitivities of [`crate::sensitivity`] (one run per trace, its steps and
    /// states those of the nominal run), or `None` where they do not cover the whole
    /// problem (a law with position triggers, an event reached tangentially, a run whose
    /// states differ from the nominal run's).
    pub fn jacobian_sensitivity(
        &self,
        th: &DVector<f64>,
    ) -> Result<Option<DMatrix<f64>>, EvalError> {
        let Some(use_col) = self.sensitivity_columns() else {
            return Ok(None);
        };
        let nom = self.nominal(th)?;
        let mut jac = zeros(self.setup.m, self.active.len());
        let covered =
            self.sens_fill(th, Some(&nom), &use_col, Curvature::Central, &[], &mut jac)?;
        Ok(covered.iter().all(|&c| c).then_some(jac))
    }

    /// The search's Jacobian ([`Evaluator::jacobian`], forward) from the forward
    /// sensitivities alone, without the nominal runs they are otherwise checked against
    /// (each sensitivity run's Jacobian is that of its own discrete solution): for a
    /// caller that needs no residuals (`plan`'s information at many points, a seventh
    /// cheaper). `None` where the sensitivities do not cover every trace.
    pub fn jacobian_sensitivity_only(
        &self,
        th: &DVector<f64>,
    ) -> Result<Option<DMatrix<f64>>, EvalError> {
        let Some(use_col) = self.sensitivity_columns() else {
            return Ok(None);
        };
        let mut jac = zeros(self.setup.m, self.active.len());
        let covered = self.sens_fill(th, None, &use_col, Curvature::Forward, &[], &mut jac)?;
        Ok(covered.iter().all(|&c| c).then_some(jac))
    }

    /// Every active column, where the forward sensitivities cover each one (the columns
    /// [`Evaluator::sens_fill`] writes), else `None`.
    fn sensitivity_columns(&self) -> Option<Vec<bool>> {
        (0..self.active.len())
            .all(|j| crate::sensitivity::covers(&self.column(j, None)))
            .then(|| vec![true; self.active.len()])
    }

    /// Writes the sensitivity columns `use_col` of every trace but those in `skip` into
    /// `jac` (one run per trace, in parallel); per trace, whether the sensitivities
    /// covered it (else, as for the skipped ones, its columns are left at 0 for finite
    /// differences). With `nom`, a run whose states differ from its nominal run's does
    /// not cover its trace.
    fn sens_fill(
        &self,
        th: &DVector<f64>,
        nom: Option<&Nominal>,
        use_col: &[bool],
        curvature: Curvature,
        skip: &[usize],
        jac: &mut DMatrix<f64>,
    ) -> Result<Vec<bool>, EvalError> {
        use crate::sensitivity::{self, SensError};
        let s = self.setup;
        let rigs = s.rigs_at(th)?;
        let rows = trace_rows(jac, &s.traces);
        // Per trace: `Some(number of columns written)` where the sensitivities covered it.
        let runs: Vec<Result<Option<usize>, EvalError>> = s.order.map_with(rows, |k, mut rows| {
            let td = &s.traces[k];
            // The covered active columns that touch trace k.
            let which: Vec<usize> = (0..self.active.len())
                .filter(|&j| use_col[j] && s.touches(self.active[j], k))
                .collect();
            if which.is_empty() {
                return Ok(Some(0));
            }
            if skip.contains(&k) {
                return Ok(None);
            }
            let cols: Vec<_> = which
                .iter()
                .map(|&j| self.column(j, Some((k, th))))
                .collect();
            let input = &td.input;
            let start = crate::simulate::Start::new(s.y0_at(th, k), input.valve)
                .with_chambers(input.chambers);
            let law = input.law_at(s.phase_at(th, k));
            let supply = input.supply.as_ref();
            let times = &input.times;
            match sensitivity::run_supplied(
                &rigs[k], &law, supply, start, times, &s.opts, &cols, curvature,
            ) {
                Ok(run) if nom.is_none_or(|n| run.x == n.states[k]) => {
                    self.write_sens_rows(th, (k, &rigs[k]), &which, &run, &mut rows);
                    Ok(Some(which.len()))
                }
                Ok(_) | Err(SensError::Unsupported(_)) => Ok(None),
                Err(SensError::Sim(e)) => Err(EvalError::Sim(td.source.clone(), e)),
            }
        });
        self.count(
            runs.iter()
                .filter(|r| matches!(r, Ok(Some(w)) if *w > 0))
                .count() as u64,
        );
        let mut covered = Vec::with_capacity(runs.len());
        for run in runs {
            covered.push(run?.is_some());
        }
        Ok(covered)
    }
}

impl Evaluator<'_> {
    /// Trace `td`'s rows of the active columns `which` from its sensitivity run `sens`
    /// (`∂x/∂column` at each sample), column after column: the residuals' weights, the
    /// θ coordinates' scale, the sensor offsets projected out. Written by the worker that
    /// ran the trace straight into its rows of the Jacobian (`rows[j]`, active column j;
    /// see [`trace_rows`]), so the calling thread neither copies nor waits on a copy.
    fn write_sens_rows(
        &self,
        th: &DVector<f64>,
        (k, run): (usize, &Rig),
        which: &[usize],
        sens: &crate::sensitivity::SensRun,
        rows: &mut [&mut [f64]],
    ) {
        let s = self.setup;
        let td = &s.traces[k];
        let nf = s.free.len();
        let dv: Vec<f64> = which
            .iter()
            .map(|&j| {
                let i = self.active[j];
                if s.param_of(i).is_some() {
                    s.sens_factor(th, i, k, run)
                } else if i < nf + s.traces.len() {
                    Y0_UNIT
                } else {
                    // A command phase is its own θ coordinate.
                    1.0
                }
            })
            .collect();
        // Sample by sample, every column at once: a sample's sensitivities are adjacent
        // in `sens` (a column's are a stride of all the columns apart, which on the
        // assessment's 20 columns missed the cache at every read and made this the
        // last, lone task of the Jacobian phases). Each entry is the same expression.
        let mut o = 0;
        for ch in &td.channels {
            let si = ch
                .channel
                .state_index()
                .expect("a fitted channel is a state");
            let start = o;
            for &idx in &ch.idx {
                for (c, &j) in which.iter().enumerate() {
                    rows[j][o] = sens.at(idx, c)[si] * dv[c] / ch.sigma;
                }
                o += 1;
            }
            if ch.offset_free && o > start {
                for &j in which {
                    remove_mean(&mut rows[j][start..o]);
                }
            }
        }
    }
}

impl Operator for Evaluator<'_> {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, ArgminError> {
        self.residuals(&self.full(x))
            .map_err(|e| ArgminError::msg(e.to_string()))
    }
}

impl Jacobian for Evaluator<'_> {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, ArgminError> {
        Evaluator::jacobian(self, &self.full(x), false, FD_STEP)
            .map_err(|e| ArgminError::msg(e.to_string()))
    }
}

/// Cost of a point that cannot be evaluated, for Nelder–Mead (finite so that the simplex
/// statistics stay finite; far above any real cost).
pub const FAILED_COST: f64 = 1e100;

impl CostFunction for Evaluator<'_> {
    type Param = DVector<f64>;
    type Output = f64;
    /// `½‖r‖²` at the point projected onto the bounds, plus a penalty growing with the
    /// distance outside them (Nelder–Mead itself knows no bounds).
    fn cost(&self, x: &DVector<f64>) -> Result<f64, ArgminError> {
        let th = self.full(x);
        let lo = self.setup.lower();
        let hi = self.setup.upper();
        let mut proj = th.clone();
        let mut out2 = 0.0;
        for i in 0..th.len() {
            let p = th[i].clamp(lo[i], hi[i]);
            out2 += (th[i] - p) * (th[i] - p);
            proj[i] = p;
        }
        let c = match self.residuals(&proj) {
            Ok(r) => 0.5 * r.norm_squared(),
            Err(_) => return Ok(FAILED_COST),
        };
        Ok(if out2 > 0.0 {
            c + (1.0 + c) * 1e3 * out2
        } else {
            c
        })
    }
}

/// Each trace's rows of the residual vector `r` (consecutive in trace order), as disjoint
/// mutable slices.
fn trace_slices<'v>(r: &'v mut [f64], traces: &[TraceData]) -> Vec<&'v mut [f64]> {
    let m = r.len();
    let mut rest = r;
    let mut out = Vec::with_capacity(traces.len());
    for td in traces {
        debug_assert_eq!(m - rest.len(), td.offset, "trace rows are consecutive");
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(td.len);
        out.push(head);
        rest = tail;
    }
    debug_assert!(rest.is_empty(), "the traces' rows are the whole vector");
    out
}

/// Each trace's rows of every column of `jac`, as disjoint mutable slices: `out[k][j]` is
/// trace k's rows of column j. The traces' rows are consecutive in trace order (their
/// offsets), so each column splits into one piece per trace.
fn trace_rows<'m>(jac: &'m mut DMatrix<f64>, traces: &[TraceData]) -> Vec<Vec<&'m mut [f64]>> {
    let m = jac.nrows();
    let n = jac.ncols();
    let mut out: Vec<Vec<&mut [f64]>> = traces.iter().map(|_| vec![]).collect();
    if m == 0 {
        // No rows at all: every trace's pieces are empty (`chunks_mut` takes no 0).
        for rows in &mut out {
            rows.extend((0..n).map(|_| <&mut [f64]>::default()));
        }
        return out;
    }
    for column in jac.as_mut_slice().chunks_mut(m) {
        for (k, rows) in trace_slices(column, traces).into_iter().enumerate() {
            out[k].push(rows);
        }
    }
    out
}

/// An `m × n` matrix of zeros, zeroed in parallel. Why not `DMatrix::zeros`: a fit's
/// Jacobian is several MB, and since freed memory is kept for reuse (`src/main.rs`) the
/// allocator cannot hand out fresh zero pages, so the zeroing was a fifth of the calling
/// thread's instructions between the parallel phases.
fn zeros(m: usize, n: usize) -> DMatrix<f64> {
    DMatrix::from_vec(m, n, (0..m * n).into_par_iter().map(|_| 0.0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{read_trace, ReadOptions};

    /// A committed rig (`rig`, below the repository) and its traces `names` in `dir`.
    fn dataset(rig: &str, dir: &str, names: &[&str]) -> (crate::params::Rig, Vec<Trace>) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let rig = crate::params::Rig::from_toml_file(&root.join(rig)).expect("a committed rig");
        let traces = names
            .iter()
            .map(|n| {
                read_trace(
                    &root.join(format!("{dir}/{n}.csv")),
                    &ReadOptions::default(),
                )
                .expect("a dataset trace")
            })
            .collect();
        (rig, traces)
    }

    /// Rig A's committed rig and three of its dataset traces.
    fn rig_a() -> (crate::params::Rig, Vec<Trace>) {
        let names = ["speed_u030", "position_1", "valve_switch"];
        dataset("datasets/rigs/A.toml", "datasets/A", &names)
    }

    /// Rig A's committed rig and three of its dataset traces, fitted for two parameters.
    fn rig_a_setup() -> Setup {
        let (rig, traces) = rig_a();
        let free: Vec<String> = ["c_eta", "e_oil"].map(String::from).into();
        Setup::new(&rig, &traces, &free, &[], &[], SimOptions::default())
            .expect("a setup")
            .0
    }

    /// Per-trace columns are the shared column restricted to each trace's rows: at a
    /// point where every trace's c_eta equals the shared fit's, the per-trace Jacobian's
    /// column of trace k is, bit for bit, the shared column on trace k's rows and zero
    /// elsewhere, and the other columns are those of the shared fit.
    #[test]
    fn per_trace_columns_are_the_shared_column_restricted_to_each_trace() {
        let shared = rig_a_setup();
        let (rig, traces) = rig_a();
        let free: Vec<String> = ["c_eta", "e_oil"].map(String::from).into();
        let per = Setup::new_per_trace(
            &rig,
            &traces,
            &free,
            &["c_eta".to_string()],
            &[],
            &[],
            SimOptions::default(),
        )
        .expect("a per-trace setup")
        .0;
        let nt = traces.len();
        assert_eq!(per.n_theta(), shared.n_theta() + nt - 1);
        let sims = AtomicU64::new(0);
        let (ev_s, ev_p) = (
            Evaluator::new(&shared, &sims, None),
            Evaluator::new(&per, &sims, None),
        );
        let (th_s, th_p) = (shared.theta0(), per.theta0());
        let js = ev_s.jacobian_precise(&th_s, FD_STEP).expect("shared");
        let jp = ev_p.jacobian_precise(&th_p, FD_STEP).expect("per-trace");
        // Shared θ: c_eta, e_oil, y0 ×3, phases; per-trace θ: e_oil, y0 ×3, phases, c_eta ×3.
        let rest = shared.n_theta() - 1;
        for j in 0..rest {
            assert_eq!(js.column(j + 1), jp.column(j), "column {j}");
        }
        for (k, td) in per.traces.iter().enumerate() {
            let col = jp.column(per.per_trace_index(0, k));
            for i in 0..per.m {
                let inside = (td.offset..td.offset + td.len).contains(&i);
                let want = if inside { js[(i, 0)] } else { 0.0 };
                assert_eq!(col[i].to_bits(), want.to_bits(), "trace {k}, row {i}");
            }
        }
    }

    /// The thermal coefficient's analytic column (the c_eta sensitivity scaled by
    /// −(T − T_ref)·c_eta at the run) agrees with central differences of frozen runs,
    /// and c_eta's column carries the thermal factor.
    #[test]
    fn the_thermal_column_agrees_with_finite_differences() {
        let names = ["speed_u060", "valve_switch"];
        let (rig, traces) = dataset("datasets/rigs/E.toml", "datasets/E", &names);
        let free: Vec<String> = ["c_eta", "thermal_k_eta"].map(String::from).into();
        let setup = Setup::new(&rig, &traces, &free, &[], &[], SimOptions::default())
            .expect("a setup")
            .0;
        let sims = AtomicU64::new(0);
        let ev = Evaluator::new(&setup, &sims, None);
        let th = setup.theta0();
        let sens = ev.jacobian_precise(&th, FD_STEP).expect("sensitivities");
        let fd = ev.jacobian_full(&th, true, FD_STEP).expect("differences");
        for j in 0..2 {
            let (a, b) = (sens.column(j), fd.column(j));
            let rel = (a - b).norm() / a.norm();
            assert!(rel < 1e-4, "column {j}: {rel:e}");
        }
    }

    /// A Jacobian whose middle trace falls back to finite differences puts each trace's
    /// rows where they belong: that trace's rows are, bit for bit, those of the
    /// all-differences Jacobian (the same frozen runs from the same nominal point), every
    /// other trace's those of the all-sensitivities one, and its `y0` column is zero
    /// outside its rows. The two kinds agree to the differences' own accuracy, which is
    /// what makes the mixture a Jacobian at all.
    #[test]
    fn a_trace_by_finite_differences_fills_its_own_rows_only() {
        let setup = rig_a_setup();
        let sims = AtomicU64::new(0);
        let ev = Evaluator::new(&setup, &sims, None);
        let th = setup.theta0();
        let sens = ev
            .jacobian_mixed(&th, Curvature::Forward, false, FD_STEP, &[])
            .expect("sensitivities");
        let mixed = ev
            .jacobian_mixed(&th, Curvature::Forward, false, FD_STEP, &[1])
            .expect("mixed");
        let fd = ev.jacobian_full(&th, false, FD_STEP).expect("differences");
        let n = setup.n_theta();
        assert_eq!(mixed.shape(), (setup.m, n));
        for (k, td) in setup.traces.iter().enumerate() {
            let rows = td.offset..td.offset + td.len;
            let want = if k == 1 { &fd } else { &sens };
            for j in 0..n {
                for i in rows.clone() {
                    assert_eq!(
                        mixed[(i, j)].to_bits(),
                        want[(i, j)].to_bits(),
                        "trace {k}, row {i}, column {j}"
                    );
                }
            }
            // The y0 columns of the other traces are zero on these rows.
            for other in (0..setup.traces.len()).filter(|&o| o != k) {
                let j = setup.free.len() + other;
                assert!(
                    rows.clone().all(|i| mixed[(i, j)] == 0.0),
                    "trace {k}, y0 of {other}"
                );
            }
        }
        // Forward differences at the θ step 1e-4 against the exact discrete derivative
        // (measured: 5e-5 for c_eta, 1.8e-3 for e_oil, 2e-9 for the trace's y0; the
        // other traces' y0 columns are zero in both).
        let td = &setup.traces[1];
        for j in 0..n {
            let a = sens.view((td.offset, j), (td.len, 1));
            let b = fd.view((td.offset, j), (td.len, 1));
            let rel = (a - b).norm() / a.norm().max(f64::MIN_POSITIVE);
            assert!(rel < 5e-3, "column {j}: {rel:e}");
        }
    }
}
