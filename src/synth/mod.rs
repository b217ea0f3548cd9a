//! The rig emulator behind `pneuhyd synth`: measured-like traces from a rig and an
//! experiment, for testing the fitter and the calibrator on data whose truth is known.
//!
//! A trace is made in two stages. The **plant** is the model (docs/model.md) with the rig's
//! effects of docs/effects.md (spool, entrained air, sensor delay, Stribeck friction, leakage),
//! simulated by [`crate::simulate`] exactly as `simulate` and the fit's replay do: the
//! model owns the effects, so the emulator has no second copy of them. The **data
//! logger** then samples it at the DAQ rate like a rig's sensors do:
//!
//! ```text
//! position_m(t_k) = Q(y(t_k - d) + sigma_y n_k,         q_y)     (encoder)
//! p_*_pa(t_k)     = Q(p_*(t_k - d) + o_* + sigma_p n_k,  q_p)     (pressure sensors)
//! throttle_u(t_k) = Q(u_cmd(t_k),                        q_u)     (the command, as logged)
//! ```
//!
//! with `t_k = k / rate`, `n_k` independent standard normals, `o_*` one offset per sensor
//! and trace drawn from `N(0, sigma_o^2)`, `Q(x, q)` rounding to a multiple of `q`, the
//! plant at rest before the start (`y(t) = y(0)` for `t < 0`). Velocity is not measured
//! by default (a rig has no velocity sensor). Every random number comes from the
//! in-house generator of [`noise`] seeded by [`SynthOptions::seed`], so the same inputs
//! give the same bytes.
//!
//! **Where a commanded jump falls in the sample period** is a property of the logging
//! set-up, which the fit estimates as the trace's command phase (docs/formats.md, "How a
//! fit reads the throttle"). By default the plant's jumps are where the experiment puts
//! them, and a sample logs a jump from the first instant after it. With
//! [`SynthOptions::log_phase`] every jump of a time-triggered step (a `sequence` step with
//! `ramp = 0` at `at_t`) is moved to `t_k − φ / rate`, `t_k` the first DAQ instant at or
//! after the experiment's `at_t`, and logged from `t_k` on: φ = 0 is a controller that
//! logs its own output (the jump on the sample instant, logged there), φ = 0.5 a jump at
//! mid-sample, `random` one φ per trace drawn from the seed. The trace records φ as
//! `# daq.command_phase`.

pub mod fleet;
pub mod noise;

use crate::error::{Error, InputError, SimError};
use crate::experiment::Experiment;
use crate::law::{Law, Trigger};
use crate::model::{Chambers, State, PH1, PH2, PP1, PP2, V, Y};
use crate::params::Rig;
use crate::record::law_meta;
use crate::simulate::{sample_times, simulate, SimOptions, DEFAULT_RTOL};
use crate::trace::{Channel, Trace};
use noise::{quantise, Rng};

/// Settings of the emulated rig's sensors (the plant's effects are rig parameters). The
/// defaults are a plausible test rig: a 1 µm encoder with 5 µm noise, pressure sensors
/// with 500 Pa noise and offsets of about 1000 Pa, a 1 Pa ADC, a 1 kHz DAQ.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Seed of every random number of the trace.
    pub seed: u64,
    /// Written as `# rig = NAME`, the key that groups traces of one rig in a calibration.
    pub rig_name: Option<String>,
    /// DAQ rate, Hz; `None` = the experiment's `rate_hz`.
    pub rate_hz: Option<f64>,
    /// Standard deviation of the position noise, m.
    pub position_noise: f64,
    /// Quantisation step of the position sensor, m (0 = none).
    pub position_step: f64,
    /// Standard deviation of the pressure noise, Pa.
    pub pressure_noise: f64,
    /// Standard deviation of each pressure sensor's offset (one draw per trace), Pa.
    pub pressure_offset: f64,
    /// Quantisation step of the pressure sensors, Pa (0 = none).
    pub pressure_step: f64,
    /// Quantisation step of the logged throttle command (0 = none).
    pub throttle_step: f64,
    /// Channels left out of the trace (`throttle`, `velocity`, `p_h1`, ...).
    pub drop: Vec<Channel>,
    /// Whether to write the plant's velocity (noise-free) as `velocity_m_s`.
    pub velocity: bool,
    /// Whether to log the supply pressure at the valve as `p_s_pa`: the rig's supply,
    /// drooped by the flow it carries where `supply_droop > 0` (docs/effects.md), read by
    /// a sensor like the chamber pressures' (noise, offset, step; its own streams).
    pub supply: bool,
    /// Relative tolerance of the plant's integration.
    pub rtol: f64,
    /// Where the jumps of time-triggered steps fall in the sample period (module doc);
    /// `None`: where the experiment puts them.
    pub log_phase: Option<LogPhase>,
    /// The run's oil temperature, °C: written as `# oil_temp_c`, and the plant runs on
    /// the rig at it ([`crate::thermal::at_oil_temp`]: `c_eta` and `e_oil` follow the
    /// rig's thermal coefficients). `None`: no temperature recorded, the rig as given.
    pub oil_temp_c: Option<f64>,
}

/// The command phase of a synthesised trace's jumps ([`SynthOptions::log_phase`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogPhase {
    /// This phase, in [0, 1): 0 a controller's own log, 0.5 mid-sample.
    Fixed(f64),
    /// One phase per trace, uniform in [0, 1), drawn from the seed.
    Random,
}

impl LogPhase {
    /// The named conventions `controller` (0), `midpoint` (0.5), `random`, or a phase
    /// in [0, 1); an error naming the flag otherwise.
    pub fn parse(v: &str) -> Result<LogPhase, InputError> {
        match v.trim() {
            "controller" => Ok(LogPhase::Fixed(0.0)),
            "midpoint" => Ok(LogPhase::Fixed(0.5)),
            "random" => Ok(LogPhase::Random),
            t => match t.parse::<f64>() {
                Ok(phi) if (0.0..1.0).contains(&phi) => Ok(LogPhase::Fixed(phi)),
                _ => Err(InputError::new(format!(
                    "`log_phase` {t}: expected controller, midpoint, random or a phase in [0, 1)"
                ))),
            },
        }
    }

    /// The phase of a trace made with `seed` (its own random stream, so the noise of the
    /// sensors is the same whatever the phase).
    pub fn phase(self, seed: u64) -> f64 {
        match self {
            LogPhase::Fixed(phi) => phi,
            LogPhase::Random => Rng::stream(seed, 6).uniform(),
        }
    }
}

/// `exp` with every jump of a time-triggered step moved to command phase `phi` on the
/// DAQ grid of `rate` (module doc), and the DAQ instants at which such a jump is logged
/// on the instant itself (φ = 0) with the command from there, `(k, u)`.
fn with_log_phase(exp: &Experiment, rate: f64, phi: f64) -> (Experiment, Vec<(usize, f64)>) {
    let mut exp = exp.clone();
    let mut on_sample = vec![];
    if let Law::Sequence { steps, .. } = &mut exp.law {
        for step in steps.iter_mut() {
            let Trigger::AtTime(at) = step.trigger else {
                continue;
            };
            if step.ramp != 0.0 || at <= 0.0 {
                continue;
            }
            let k = (at * rate - 1e-9).ceil().max(1.0) as usize;
            let moved = if phi == 0.0 {
                k as f64 / rate
            } else {
                (k as f64 - phi) / rate
            };
            step.trigger = Trigger::AtTime(moved);
            if phi == 0.0 {
                on_sample.push((k, step.u.clamp(0.0, 1.0)));
            }
        }
    }
    (exp, on_sample)
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            seed: 0,
            rig_name: None,
            rate_hz: None,
            position_noise: 5e-6,
            position_step: 1e-6,
            pressure_noise: 500.0,
            pressure_offset: 1000.0,
            pressure_step: 1.0,
            throttle_step: 1e-5,
            drop: vec![],
            velocity: false,
            supply: false,
            rtol: DEFAULT_RTOL,
            log_phase: None,
            oil_temp_c: None,
        }
    }
}

impl SynthOptions {
    /// The channels named in `names` (each once, in the order given), for
    /// [`SynthOptions::drop`]; an unknown name is an error suggesting the nearest one.
    pub fn drop_channels(names: &[String]) -> Result<Vec<Channel>, InputError> {
        let mut drop = vec![];
        for name in names {
            let name = name.trim();
            let all = Channel::ALL.map(|c| c.name());
            let c = Channel::from_name(name).ok_or_else(|| {
                InputError::new(format!(
                    "unknown channel '{name}'{} (throttle, velocity, p_h1, p_h2, p_p1, p_p2 or p_s)",
                    crate::params::suggest(name, all.into_iter())
                ))
            })?;
            if !drop.contains(&c) {
                drop.push(c);
            }
        }
        Ok(drop)
    }

    /// Perfect sensors (no noise, offsets or quantisation): the trace holds the model's
    /// own values, as `simulate` would give them.
    pub fn ideal() -> SynthOptions {
        SynthOptions {
            position_noise: 0.0,
            position_step: 0.0,
            pressure_noise: 0.0,
            pressure_offset: 0.0,
            pressure_step: 0.0,
            throttle_step: 0.0,
            ..SynthOptions::default()
        }
    }

    /// The DAQ rate for an experiment.
    pub fn rate_for(&self, exp: &Experiment) -> f64 {
        self.rate_hz.unwrap_or(exp.run.rate_hz)
    }

    /// Checks every setting, naming the command-line flag it comes from.
    pub fn validate(&self, rig: &Rig, exp: &Experiment) -> Result<(), InputError> {
        let nonneg = |setting: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(InputError::new(format!(
                    "`{setting}` {v}: must be a finite number >= 0"
                )))
            }
        };
        nonneg("position_noise", self.position_noise)?;
        nonneg("position_step", self.position_step)?;
        nonneg("pressure_noise", self.pressure_noise)?;
        nonneg("pressure_offset", self.pressure_offset)?;
        nonneg("pressure_step", self.pressure_step)?;
        nonneg("throttle_step", self.throttle_step)?;
        if self.throttle_step > 0.5 {
            return Err(InputError::new(format!(
                "`throttle_step` {}: must be at most 0.5 (the opening spans 0 to 1)",
                self.throttle_step
            )));
        }
        if rig.sensor_delay >= exp.run.t_end {
            return Err(InputError::new(format!(
                "parameter 'sensor_delay' = {}: must be shorter than the run (t_end = {})",
                rig.sensor_delay, exp.run.t_end
            )));
        }
        if !(self.rtol > 0.0 && self.rtol < 0.1) {
            return Err(InputError::new(format!(
                "`rtol` {}: must lie in (0, 0.1)",
                self.rtol
            )));
        }
        if let Some(r) = self.rate_hz {
            let mut run = exp.run;
            run.rate_hz = r;
            run.validate(rig).map_err(|e| e.context("`rate`"))?;
        }
        for c in &self.drop {
            if c.is_required() {
                return Err(InputError::new(format!(
                    "`drop` {c}: time and position are in every trace"
                )));
            }
        }
        if let Some(t) = self.oil_temp_c {
            crate::thermal::check_oil_temp(t)
                .map_err(|why| InputError::new(format!("`oil_temp` {t}: {why}")))?;
        }
        if let Some(name) = &self.rig_name {
            if name.is_empty() || name.trim() != name || name.chars().any(|c| c.is_control()) {
                return Err(InputError::new(format!(
                    "`rig_name` {name:?}: must be a non-empty name without surrounding spaces or line breaks"
                )));
            }
        }
        Ok(())
    }
}

/// What the emulated rig did, before the sensors: the DAQ times, the logged command
/// and the plant's state at each sensor's (delayed) sampling instant.
#[derive(Debug, Clone)]
pub struct Emulation {
    /// DAQ times `k / rate`, s.
    pub times: Vec<f64>,
    /// The throttle command at the DAQ times.
    pub command: Vec<f64>,
    /// The plant's state at `max(t_k - sensor_delay, 0)`.
    pub plant: Vec<State>,
    /// Instant the controller's stop fired, if it did.
    pub t_stop: Option<f64>,
}

/// Runs the emulated rig (plant and controller) through an experiment.
pub fn emulate(rig: &Rig, exp: &Experiment, opts: &SynthOptions) -> Result<Emulation, SimError> {
    let sim = SimOptions {
        rtol: opts.rtol,
        ..SimOptions::default()
    };
    let times = sample_times(exp.run.t_end, opts.rate_for(exp));
    let res = simulate(rig, &exp.law, exp.run.start(), &times, &sim)?;
    Ok(Emulation {
        times,
        command: res.samples.u,
        plant: res.samples.x,
        t_stop: res.t_stop,
    })
}

/// Generates a measured-like trace of `exp` on `rig` (see the module documentation).
/// The trace's `source` is `"synth"`; metadata record the rig name, the run, the seed,
/// the law, the effects and the sensor settings (not the rig's parameters: a measured
/// trace does not know them).
pub fn synthesize(rig: &Rig, exp: &Experiment, opts: &SynthOptions) -> Result<Trace, Error> {
    rig.validate()?;
    exp.validate(rig)?;
    opts.validate(rig, exp)?;
    // The plant at the run's oil temperature; the trace records the temperature, as a
    // rig's logger would, not the values it moves.
    let plant = crate::thermal::run_rig(rig, opts.oil_temp_c, "synth")
        .map_err(|e| InputError::new(format!("`oil_temp`: {}", e.what)))?;
    let with_temp = |mut tr: Trace| {
        if let Some(t) = opts.oil_temp_c {
            tr.set_meta(crate::thermal::OIL_TEMP_KEY, format!("{t}"));
        }
        tr
    };
    let rig = &plant;
    let Some(log_phase) = opts.log_phase else {
        let em = emulate(rig, exp, opts)?;
        return Ok(with_temp(record(rig, exp, opts, &em)));
    };
    let phi = log_phase.phase(opts.seed);
    let (moved, on_sample) = with_log_phase(exp, opts.rate_for(exp), phi);
    moved
        .validate(rig)
        .map_err(|e| e.context("`log_phase`: the moved steps"))?;
    let mut em = emulate(rig, &moved, opts)?;
    // A controller logs the value it outputs from that sample on.
    for (k, u) in on_sample {
        if let Some(c) = em.command.get_mut(k) {
            *c = u;
        }
    }
    let mut tr = record(rig, &moved, opts, &em);
    tr.set_meta("daq.command_phase", format!("{phi}"));
    Ok(with_temp(tr))
}

/// The pressure channels with their state index and noise stream.
const PRESSURES: [(Channel, usize); 4] = [
    (Channel::PH1, PH1),
    (Channel::PH2, PH2),
    (Channel::PP1, PP1),
    (Channel::PP2, PP2),
];

/// The data logger: sensors applied to an emulation.
fn record(rig: &Rig, exp: &Experiment, opts: &SynthOptions, em: &Emulation) -> Trace {
    let n = em.times.len();
    let keep = |c: Channel| !opts.drop.contains(&c);
    // One stream per sensor (0 position, 1-4 pressure noise, 5 the offsets), drawn for
    // every sample whether or not the channel is kept.
    let mut rng_y = Rng::stream(opts.seed, 0);
    let mut rng_p: Vec<Rng> = (1..=4).map(|k| Rng::stream(opts.seed, k)).collect();
    let mut rng_o = Rng::stream(opts.seed, 5);
    let offsets: Vec<f64> = (0..4)
        .map(|_| opts.pressure_offset * rng_o.normal())
        .collect();

    let position: Vec<f64> = em
        .plant
        .iter()
        .map(|x| {
            quantise(
                x[Y] + opts.position_noise * rng_y.normal(),
                opts.position_step,
            )
        })
        .collect();
    let mut tr = Trace::new("synth", em.times.clone(), position);
    if keep(Channel::Throttle) {
        tr.throttle = Some(
            em.command
                .iter()
                .map(|&u| Some(quantise(u, opts.throttle_step).clamp(0.0, 1.0)))
                .collect(),
        );
    }
    if opts.velocity && keep(Channel::Velocity) {
        tr.velocity = Some(em.plant.iter().map(|x| Some(x[V])).collect());
    }
    for (j, (c, idx)) in PRESSURES.into_iter().enumerate() {
        let rng = &mut rng_p[j];
        let values: Vec<Option<f64>> = (0..n)
            .map(|k| {
                let p = em.plant[k][idx] + offsets[j] + opts.pressure_noise * rng.normal();
                Some(quantise(p, opts.pressure_step))
            })
            .collect();
        if keep(c) {
            *tr.channel_slot_mut(c).expect("optional channel") = Some(values);
        }
    }
    if opts.supply && keep(Channel::Supply) {
        // Its offset is the fifth draw of the offsets' stream and its noise a stream of
        // its own, so every other channel keeps its bytes.
        let offset = opts.pressure_offset * rng_o.normal();
        let mut rng = Rng::stream(opts.seed, 7);
        let model = crate::model::Model::new(*rig, exp.run.valve);
        let fed = if model.valve > 0 { PP1 } else { PP2 };
        tr.p_s = Some(
            em.plant
                .iter()
                .map(|x| {
                    let p = model.supply_at(x[fed]).0 + offset + opts.pressure_noise * rng.normal();
                    Some(quantise(p, opts.pressure_step))
                })
                .collect(),
        );
    }

    let mut meta: Vec<(String, String)> = vec![
        ("generator".into(), "pneuhyd synth".into()),
        ("synthetic".into(), "true".into()),
    ];
    if let Some(name) = &opts.rig_name {
        meta.push(("rig".into(), name.clone()));
    }
    meta.push(("valve".into(), format!("{}", exp.run.valve)));
    if exp.run.chambers != Chambers::Settled {
        meta.push(("chambers".into(), exp.run.chambers.name().into()));
    }
    meta.push(("y0".into(), format!("{}", exp.run.y0)));
    meta.push(("seed".into(), format!("{}", opts.seed)));
    meta.extend(law_meta(&exp.law));
    // The emulator's provenance: the plant's effects. Three keys were always written
    // (under their first names) and stay so; the other effects appear when they are on.
    for (k, v) in [
        ("effect.spool_lag_s", rig.spool_tau),
        ("effect.air_fraction", rig.air_fraction),
        ("effect.sensor_delay_s", rig.sensor_delay),
    ] {
        meta.push((k.into(), format!("{v}")));
    }
    for (name, v) in rig.listed() {
        let legacy = ["spool_tau", "air_fraction", "sensor_delay"];
        let effect = Rig::info(name).is_ok_and(|p| p.effect);
        if effect && !legacy.contains(&name) {
            meta.push((format!("effect.{name}"), format!("{v}")));
        }
    }
    for (k, v) in [
        ("daq.rate_hz", opts.rate_for(exp)),
        ("sensor.position_noise_m", opts.position_noise),
        ("sensor.position_step_m", opts.position_step),
        ("sensor.pressure_noise_pa", opts.pressure_noise),
        ("sensor.pressure_offset_sigma_pa", opts.pressure_offset),
        ("sensor.pressure_step_pa", opts.pressure_step),
        ("sensor.throttle_step", opts.throttle_step),
    ] {
        meta.push((k.into(), format!("{v}")));
    }
    let dropped: Vec<&str> = Channel::ALL
        .into_iter()
        .filter(|c| opts.drop.contains(c) && (*c != Channel::Velocity || opts.velocity))
        .map(|c| c.name())
        .collect();
    if !dropped.is_empty() {
        meta.push(("dropped".into(), dropped.join(",")));
    }
    for (k, v) in meta {
        tr.set_meta(k, v);
    }
    tr
}

#[cfg(test)]
mod tests;
