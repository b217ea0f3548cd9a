//! The effects structure selection may add to a fit (docs/effects.md): each one's name,
//! parameters, start values and default bounds. A vocabulary the settings check names
//! against and the selection searches over, so it sits below both.

use crate::error::InputError;
use crate::params::{suggest, Rig};

/// An effect `--select` can add.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Entrained air: `air_fraction`.
    Air,
    /// First-order spool: `spool_tau`.
    Spool,
    /// Second-order spool: `spool_wn`, `spool_zeta`.
    Spool2,
    /// Sensor delay: `sensor_delay`.
    Delay,
    /// Stribeck friction: `f_s`, `v_st`.
    Stribeck,
    /// Leakage H1 ↔ H2: `g_leak`.
    Leak,
    /// Spool overlap (a dead band of the command): `spool_overlap`.
    Overlap,
    /// A supply that droops with the flow: `supply_droop`.
    Supply,
    /// Damping that drifts from run to run: `c_eta` fitted per trace.
    Drift,
    /// Damping that follows each run's oil temperature: `thermal_k_eta`.
    Thermal,
}

impl Effect {
    /// Every effect, in the order of docs/effects.md.
    pub const ALL: [Effect; 10] = [
        Effect::Air,
        Effect::Spool,
        Effect::Spool2,
        Effect::Delay,
        Effect::Stribeck,
        Effect::Leak,
        Effect::Overlap,
        Effect::Supply,
        Effect::Drift,
        Effect::Thermal,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Air => "air",
            Effect::Spool => "spool",
            Effect::Spool2 => "spool2",
            Effect::Delay => "delay",
            Effect::Stribeck => "stribeck",
            Effect::Leak => "leak",
            Effect::Overlap => "overlap",
            Effect::Supply => "supply",
            Effect::Drift => "drift",
            Effect::Thermal => "thermal",
        }
    }

    /// The rig parameters it frees.
    pub fn params(self) -> &'static [&'static str] {
        match self {
            Effect::Air => &["air_fraction"],
            Effect::Spool => &["spool_tau"],
            Effect::Spool2 => &["spool_wn", "spool_zeta"],
            Effect::Delay => &["sensor_delay"],
            Effect::Stribeck => &["f_s", "v_st"],
            Effect::Leak => &["g_leak"],
            Effect::Overlap => &["spool_overlap"],
            Effect::Supply => &["supply_droop"],
            Effect::Drift => &[],
            Effect::Thermal => &["thermal_k_eta"],
        }
    }

    /// The free parameters it fits with one value per trace (`drift`: `c_eta`).
    pub fn per_trace(self) -> &'static [&'static str] {
        match self {
            Effect::Drift => &["c_eta"],
            _ => &[],
        }
    }

    /// Whether two effects cannot be in one structure (the two spool models).
    pub fn excludes(self, other: Effect) -> bool {
        matches!(
            (self, other),
            (Effect::Spool, Effect::Spool2)
                | (Effect::Spool2, Effect::Spool)
                | (Effect::Drift, Effect::Thermal)
                | (Effect::Thermal, Effect::Drift)
        )
    }

    /// Puts the effect "on" at a small value a fit can move from (an effect exactly at
    /// "off" may sit on its bound, and `spool_wn = 0` is no spool at all), unless the
    /// rig already has it on. The values are about a tenth to a half of what rigs show:
    /// `air_fraction` 2e-4, `spool_tau` 2 ms, `spool_wn` 350 rad/s with `spool_zeta` 0.7
    /// (a 4 ms lag), `sensor_delay` 0.5 ms, `f_s` 10 N above `f_c`, `g_leak` 1e-14,
    /// `spool_overlap` 0.5 %, `supply_droop` 2 kPa.
    pub fn start(self, rig: &mut Rig) {
        match self {
            Effect::Air if rig.air_fraction == 0.0 => rig.air_fraction = 2e-4,
            Effect::Spool if rig.spool_tau == 0.0 => {
                rig.spool_tau = 2e-3;
                rig.spool_wn = 0.0;
            }
            Effect::Spool2 if rig.spool_wn == 0.0 => {
                rig.spool_wn = 350.0;
                rig.spool_zeta = 0.7;
                rig.spool_tau = 0.0;
            }
            Effect::Delay if rig.sensor_delay == 0.0 => rig.sensor_delay = 5e-4,
            Effect::Stribeck if rig.is_off("f_s") => rig.f_s = Some(rig.f_c + 10.0),
            Effect::Leak if rig.g_leak == 0.0 => rig.g_leak = 1e-14,
            Effect::Overlap if rig.spool_overlap == 0.0 => rig.spool_overlap = 5e-3,
            Effect::Supply if rig.supply_droop == 0.0 => rig.supply_droop = 2e3,
            Effect::Thermal if rig.thermal_k_eta == 0.0 => rig.thermal_k_eta = 2e-3,
            _ => {}
        }
    }

    /// Puts the effect on at a value where it barely acts (within its default bounds),
    /// so that the structure starts at the cost of the one without it: the second start
    /// of a candidate whose first search ended above its parent (see the module docs).
    pub fn start_nearly_off(self, rig: &mut Rig) {
        match self {
            Effect::Air => rig.air_fraction = 1e-7,
            Effect::Spool => {
                rig.spool_tau = 1e-5;
                rig.spool_wn = 0.0;
            }
            Effect::Spool2 => {
                rig.spool_wn = 5e3;
                rig.spool_zeta = 0.9;
                rig.spool_tau = 0.0;
            }
            Effect::Delay => rig.sensor_delay = 1e-6,
            Effect::Stribeck => {
                rig.f_s = Some(rig.f_c + 1e-3);
                rig.v_st = rig.v_st.clamp(1e-3, 1.0);
            }
            Effect::Leak => rig.g_leak = 1e-17,
            Effect::Overlap => rig.spool_overlap = 1e-6,
            Effect::Supply => rig.supply_droop = 1.0,
            Effect::Drift => {}
            Effect::Thermal => rig.thermal_k_eta = 1e-6,
        }
    }

    /// Bounds for its parameters when the user gives none: wide, but keeping
    /// `spool_wn` off 0 (no spool at all, a different model) and `spool_zeta` sane.
    pub fn default_bounds(self) -> &'static [(&'static str, f64, f64)] {
        match self {
            Effect::Air => &[("air_fraction", 0.0, 0.05)],
            Effect::Spool => &[("spool_tau", 0.0, 0.1)],
            Effect::Spool2 => &[("spool_wn", 20.0, 1e4), ("spool_zeta", 0.1, 5.0)],
            Effect::Delay => &[("sensor_delay", 0.0, 0.05)],
            Effect::Stribeck => &[("f_s", 0.0, 2e3), ("v_st", 1e-4, 1.0)],
            Effect::Leak => &[("g_leak", 0.0, 1e-11)],
            Effect::Overlap => &[("spool_overlap", 0.0, 0.3)],
            Effect::Supply => &[("supply_droop", 0.0, 2e5)],
            Effect::Drift => &[],
            Effect::Thermal => &[("thermal_k_eta", 0.0, 0.1)],
        }
    }
}

/// Parses `--select` names, with a suggestion for a misspelt one.
pub fn parse_effects(names: &[String]) -> Result<Vec<Effect>, InputError> {
    let mut out = vec![];
    for n in names {
        let n = n.trim();
        let e = Effect::ALL
            .into_iter()
            .find(|e| e.name() == n)
            .ok_or_else(|| {
                InputError::new(format!(
                    "`select`: unknown effect '{n}'{} ({})",
                    suggest(n, Effect::ALL.iter().map(|e| e.name())),
                    Effect::ALL.map(|e| e.name()).join(", ")
                ))
            })?;
        if !out.contains(&e) {
            out.push(e);
        }
    }
    Ok(out)
}
