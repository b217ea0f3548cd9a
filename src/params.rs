//! Rig parameters (docs/model.md): the typed struct, the reference rig, TOML files and
//! `--set NAME=VALUE` overrides, and validation that names the parameter and the rule.
//!
//! Parameters are addressed by name everywhere (files, command line, the fitter's
//! `--free` list), so the table [`PARAMS`] is the single source of names, units and rules.

use crate::error::InputError;
use std::path::Path;

/// Physical parameters of one rig. SI units, pressures absolute.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rig {
    /// Mass of the mobile assembly piston–rod–load, kg.
    pub m_r: f64,
    /// Viscous damping factor, N s/m.
    pub c_eta: f64,
    /// External force opposing `y` growth, N.
    pub f_r: f64,
    /// Coulomb friction (extension), N.
    pub f_c: f64,
    /// Velocity scale of the Coulomb term, m/s.
    pub v_s: f64,
    /// Maximum travel of the rods, m.
    pub stroke: f64,
    /// Pneumatic piston area, m².
    pub s_p: f64,
    /// Hydraulic annulus area, m².
    pub s_h: f64,
    /// Pneumatic dead volume of each chamber, m³.
    pub v_p0: f64,
    /// Hydraulic dead volume of each chamber, m³.
    pub v_h0: f64,
    /// Effective oil bulk modulus, Pa.
    pub e_oil: f64,
    /// Oil density, kg/m³.
    pub rho: f64,
    /// Supply pressure (absolute), Pa.
    pub p_a: f64,
    /// Atmospheric pressure, Pa.
    pub p_0: f64,
    /// Air temperature, K.
    pub t_a_k: f64,
    /// Specific gas constant of air, J/(kg K).
    pub r_gas: f64,
    /// Adiabatic exponent.
    pub chi: f64,
    /// Effective flow area of the directional valve with its tubing, m².
    pub s_np: f64,
    /// Effective throttle area at nominal opening, m².
    pub s_nh: f64,
    /// Hydraulic precharge (absolute), Pa.
    pub p_hc: f64,
    /// Laminar pressure scale of the throttle law, Pa.
    pub dp_lam: f64,
    /// Pressure ratio above which the valve flow is linear.
    pub z_lam: f64,
    // Effects of a physical rig (docs/effects.md); each is off at its default, which leaves the
    // base model bit for bit as it was.
    /// Free air per oil volume at `p_0` (see [`crate::model::EntrainedAir`]); 0 = none.
    pub air_fraction: f64,
    /// First-order spool lag `spool_tau u_s' = u_cmd - u_s`, s; 0 = none.
    pub spool_tau: f64,
    /// Natural frequency of a second-order spool, rad/s; 0 = none (used when > 0).
    pub spool_wn: f64,
    /// Damping ratio of the second-order spool.
    pub spool_zeta: f64,
    /// Delay of every sensor behind the plant, s; position triggers act on the delayed
    /// reading.
    pub sensor_delay: f64,
    /// Static (breakaway) friction force, N; `None` = equal to `f_c` (no Stribeck
    /// effect). An `Option` rather than a number because its default follows `f_c`.
    pub f_s: Option<f64>,
    /// Stribeck velocity, m/s.
    pub v_st: f64,
    /// Laminar leakage conductance between H1 and H2, m³/(s Pa); 0 = none.
    pub g_leak: f64,
    /// Overlap of the throttle spool, as a fraction of its travel: the port opens only
    /// past it, `opening = clamp((u_s - o)/(1 - o), 0, 1)`; 0 = none.
    pub spool_overlap: f64,
    /// Droop of the supply pressure at choked valve flow, Pa: a supply line whose
    /// pressure drop grows with the square of the flow it carries; 0 = a stiff supply.
    pub supply_droop: f64,
    /// Temperature coefficient of the viscous damping, 1/K: a run whose oil is at `T` °C
    /// sees `c_eta · exp(−thermal_k_eta (T − T_ref))` (see [`crate::thermal`]); 0 = none.
    pub thermal_k_eta: f64,
    /// Temperature coefficient of the oil's bulk modulus, 1/K, the same form for
    /// `e_oil`; 0 = none.
    pub thermal_k_oil: f64,
}

/// The rule a parameter value must satisfy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// Any finite value.
    Finite,
    /// Finite and `>= 0`.
    NonNegative,
    /// Finite and `> 0`.
    Positive,
    /// Finite and strictly between the bounds.
    Between(f64, f64),
    /// Finite, at least the first bound and below the second.
    FromBelow(f64, f64),
}

/// The rule of `thermal_k_eta` and `thermal_k_oil`, 1/K: a mineral oil's viscosity falls
/// by 2–6 % per kelvin and its bulk modulus by well under 1 %; |k| ≥ 0.2/K (a factor of
/// more than 7 over 10 K) is no oil.
pub const THERMAL_K_RULE: Rule = Rule::Between(-0.2, 0.2);

impl Rule {
    fn check(self, v: f64) -> Result<(), String> {
        if !v.is_finite() {
            return Err("must be a finite number".into());
        }
        match self {
            Rule::Finite => Ok(()),
            Rule::NonNegative if v >= 0.0 => Ok(()),
            Rule::NonNegative => Err("must be >= 0".into()),
            Rule::Positive if v > 0.0 => Ok(()),
            Rule::Positive => Err("must be > 0".into()),
            Rule::Between(lo, hi) if v > lo && v < hi => Ok(()),
            Rule::Between(lo, hi) => Err(format!("must lie strictly between {lo} and {hi}")),
            Rule::FromBelow(lo, hi) if v >= lo && v < hi => Ok(()),
            Rule::FromBelow(lo, hi) => Err(format!("must be >= {lo} and < {hi}")),
        }
    }

    /// The ends of the physical domain (infinite where there is none). A fitted value on
    /// a search bound that is one of these ends is at a physical limit (a friction of
    /// zero: a rig without friction), not held back by the search box.
    pub fn domain(self) -> (f64, f64) {
        match self {
            Rule::Finite => (f64::NEG_INFINITY, f64::INFINITY),
            Rule::NonNegative | Rule::Positive => (0.0, f64::INFINITY),
            Rule::Between(lo, hi) | Rule::FromBelow(lo, hi) => (lo, hi),
        }
    }
}

/// Description of one named parameter.
#[derive(Debug, Clone, Copy)]
pub struct ParamInfo {
    /// Name in files and on the command line.
    pub name: &'static str,
    /// SI unit.
    pub unit: &'static str,
    /// Meaning, for help texts and reports.
    pub meaning: &'static str,
    /// Validation rule.
    pub rule: Rule,
    /// Typical magnitude, used to scale the parameter in fits and designs.
    pub scale: f64,
    /// Whether the value is strictly positive so that a fit works in log space.
    pub log_scale: bool,
    /// Whether this is an effect of a physical rig (docs/effects.md): written to files only when
    /// it differs from its "off" value, so outputs of rigs without effects keep their bytes.
    pub effect: bool,
}

macro_rules! param_table {
    ($( $field:ident, $unit:expr, $rule:expr, $scale:expr, $log:expr, $effect:expr, $meaning:expr; )*) => {
        /// Every rig parameter, in the order of the table in docs/model.md.
        pub const PARAMS: &[ParamInfo] = &[
            $( ParamInfo { name: stringify!($field), unit: $unit, meaning: $meaning, rule: $rule, scale: $scale, log_scale: $log, effect: $effect }, )*
            ParamInfo { name: "f_s", unit: "N", meaning: "static (breakaway) friction of the Stribeck curve (default: = f_c)", rule: Rule::NonNegative, scale: 10.0, log_scale: false, effect: true },
            ParamInfo { name: "v_st", unit: "m/s", meaning: "Stribeck velocity", rule: Rule::Positive, scale: 0.01, log_scale: true, effect: true },
            ParamInfo { name: "g_leak", unit: "m^3/(s Pa)", meaning: "laminar leakage conductance between H1 and H2", rule: Rule::NonNegative, scale: 1e-14, log_scale: false, effect: true },
            ParamInfo { name: "spool_overlap", unit: "-", meaning: "spool overlap: the port opens past this fraction of the spool's travel", rule: Rule::FromBelow(0.0, 0.5), scale: 0.01, log_scale: false, effect: true },
            ParamInfo { name: "supply_droop", unit: "Pa", meaning: "droop of the supply pressure at choked valve flow", rule: Rule::NonNegative, scale: 1e4, log_scale: false, effect: true },
            ParamInfo { name: "thermal_k_eta", unit: "1/K", meaning: "temperature coefficient of c_eta: c_eta(T) = c_eta exp(-k (T - 40 C))", rule: THERMAL_K_RULE, scale: 0.01, log_scale: false, effect: true },
            ParamInfo { name: "thermal_k_oil", unit: "1/K", meaning: "temperature coefficient of e_oil: e_oil(T) = e_oil exp(-k (T - 40 C))", rule: THERMAL_K_RULE, scale: 0.01, log_scale: false, effect: true },
        ];

        impl Rig {
            /// Value of a parameter by name (`f_s` reads `f_c` while it follows it).
            pub fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($field) => Some(self.$field), )*
                    "f_s" => Some(self.static_friction()),
                    "v_st" => Some(self.v_st),
                    "g_leak" => Some(self.g_leak),
                    "spool_overlap" => Some(self.spool_overlap),
                    "supply_droop" => Some(self.supply_droop),
                    "thermal_k_eta" => Some(self.thermal_k_eta),
                    "thermal_k_oil" => Some(self.thermal_k_oil),
                    _ => None,
                }
            }

            /// Mutable reference to a parameter by name (`f_s` stops following `f_c`).
            pub fn get_mut(&mut self, name: &str) -> Option<&mut f64> {
                match name {
                    $( stringify!($field) => Some(&mut self.$field), )*
                    "f_s" => {
                        let f_c = self.f_c;
                        Some(self.f_s.get_or_insert(f_c))
                    }
                    "v_st" => Some(&mut self.v_st),
                    "g_leak" => Some(&mut self.g_leak),
                    "spool_overlap" => Some(&mut self.spool_overlap),
                    "supply_droop" => Some(&mut self.supply_droop),
                    "thermal_k_eta" => Some(&mut self.thermal_k_eta),
                    "thermal_k_oil" => Some(&mut self.thermal_k_oil),
                    _ => None,
                }
            }
        }
    };
}

param_table! {
    m_r, "kg", Rule::Positive, 5.0, true, false, "mass of the mobile assembly piston-rod-load";
    c_eta, "N s/m", Rule::NonNegative, 300.0, true, false, "viscous damping factor";
    f_r, "N", Rule::Finite, 10.0, false, false, "external force (opposes y growth)";
    f_c, "N", Rule::NonNegative, 10.0, false, false, "Coulomb friction";
    v_s, "m/s", Rule::Positive, 0.005, true, false, "velocity scale of the Coulomb term";
    stroke, "m", Rule::Positive, 0.5, true, false, "maximum travel of the rods";
    s_p, "m^2", Rule::Positive, 4.9e-4, true, false, "pneumatic piston area";
    s_h, "m^2", Rule::Positive, 8.8e-4, true, false, "hydraulic annulus area";
    v_p0, "m^3", Rule::Positive, 2.0e-5, true, false, "pneumatic dead volume, each chamber";
    v_h0, "m^3", Rule::Positive, 4.0e-5, true, false, "hydraulic dead volume, each chamber";
    e_oil, "Pa", Rule::Positive, 7.0e8, true, false, "effective oil bulk modulus";
    rho, "kg/m^3", Rule::Positive, 870.0, true, false, "oil density";
    p_a, "Pa", Rule::Positive, 7.0e5, true, false, "supply pressure (absolute)";
    p_0, "Pa", Rule::Positive, 1.013e5, true, false, "atmospheric pressure";
    t_a_k, "K", Rule::Positive, 293.15, true, false, "air temperature";
    r_gas, "J/(kg K)", Rule::Positive, 287.05, true, false, "specific gas constant of air";
    chi, "-", Rule::Between(1.0, 2.0), 1.4, false, false, "adiabatic exponent";
    s_np, "m^2", Rule::Positive, 1.0e-5, true, false, "effective flow area of the valve DPa with its tubing";
    s_nh, "m^2", Rule::Positive, 3.93e-6, true, false, "effective throttle area at nominal opening";
    p_hc, "Pa", Rule::Positive, 5.0e5, true, false, "hydraulic precharge (absolute)";
    dp_lam, "Pa", Rule::Positive, 1.0e3, true, false, "laminar pressure scale of the throttle law";
    z_lam, "-", Rule::Between(0.0, 1.0), 0.999, false, false, "pressure ratio above which the valve flow is linear";
    air_fraction, "-", Rule::FromBelow(0.0, 0.5), 1e-3, false, true, "free air per oil volume at p_0 (entrained air)";
    spool_tau, "s", Rule::NonNegative, 5e-3, false, true, "first-order throttle spool lag";
    spool_wn, "rad/s", Rule::NonNegative, 500.0, false, true, "natural frequency of a second-order spool (0 = none)";
    spool_zeta, "-", Rule::Positive, 0.7, true, true, "damping ratio of the second-order spool";
    sensor_delay, "s", Rule::NonNegative, 1e-3, false, true, "delay of every sensor behind the plant";
}

/// The "off" value of each effect parameter (docs/effects.md), `None` for `f_s` (off when equal
/// to `f_c`) and for the base parameters.
fn effect_off(name: &str) -> Option<f64> {
    Some(match name {
        "air_fraction" | "spool_tau" | "spool_wn" | "sensor_delay" | "g_leak" | "spool_overlap"
        | "supply_droop" | "thermal_k_eta" | "thermal_k_oil" => 0.0,
        "spool_zeta" => 0.7,
        "v_st" => 0.01,
        _ => return None,
    })
}

/// What a parameter that a fit should not move is, where it is one: the rig's drawn
/// geometry (`s_h`, `s_p`, `stroke`: measured off the drawing, not identified) or a
/// numerical constant of the model (`v_s`, the regularisation of the Coulomb sign;
/// `z_lam`, the valve law's linear threshold). A score test that contradicts one of these
/// points at something the model lacks, not at its value (docs/effects.md).
pub fn not_fitted_kind(name: &str) -> Option<&'static str> {
    match name {
        "s_h" | "s_p" | "stroke" => Some("fixed geometry"),
        "v_s" | "z_lam" => Some("a numerical constant of the model"),
        _ => None,
    }
}

impl Default for Rig {
    fn default() -> Self {
        Rig::reference()
    }
}

impl Rig {
    /// The reference rig (docs/model.md).
    pub fn reference() -> Rig {
        Rig {
            m_r: 5.0,
            c_eta: 300.0,
            f_r: 0.0,
            f_c: 0.0,
            v_s: 0.005,
            stroke: 0.5,
            s_p: 4.908738521e-4,
            s_h: 8.765043503e-4,
            v_p0: 2.0e-5,
            v_h0: 4.0e-5,
            e_oil: 7.0e8,
            rho: 870.0,
            p_a: 7.0e5,
            p_0: 1.013e5,
            t_a_k: 293.15,
            r_gas: 287.05,
            chi: 1.4,
            s_np: 1.0e-5,
            s_nh: 3.93e-6,
            p_hc: 5.0e5,
            dp_lam: 1.0e3,
            z_lam: 0.999,
            air_fraction: 0.0,
            spool_tau: 0.0,
            spool_wn: 0.0,
            spool_zeta: 0.7,
            sensor_delay: 0.0,
            f_s: None,
            v_st: 0.01,
            g_leak: 0.0,
            spool_overlap: 0.0,
            supply_droop: 0.0,
            thermal_k_eta: 0.0,
            thermal_k_oil: 0.0,
        }
    }

    /// The breakaway force of the Stribeck curve: `f_s`, or `f_c` while `f_s` follows it.
    pub fn static_friction(&self) -> f64 {
        self.f_s.unwrap_or(self.f_c)
    }

    /// Whether a parameter is at its "off" value: an effect (docs/effects.md) that is not there.
    /// Base parameters are never "off".
    pub fn is_off(&self, name: &str) -> bool {
        match name {
            "f_s" => self.f_s.is_none_or(|f| f == self.f_c),
            _ => effect_off(name).is_some_and(|off| self.get(name) == Some(off)),
        }
    }

    /// The parameters a file of this rig lists, by name, in table order: every one of
    /// every base parameter, and the effects only where they are on (so the outputs of a rig
    /// without effects keep the bytes they had before the effects existed).
    pub fn listed(&self) -> Vec<(&'static str, f64)> {
        PARAMS
            .iter()
            .filter(|p| !(p.effect && self.is_off(p.name)))
            .map(|p| (p.name, self.get(p.name).expect("name from table")))
            .collect()
    }

    /// Information about a parameter, or an error that suggests the nearest valid name.
    pub fn info(name: &str) -> Result<&'static ParamInfo, InputError> {
        PARAMS.iter().find(|p| p.name == name).ok_or_else(|| {
            InputError::at_key(
                name,
                format!(
                    "unknown parameter '{name}'{}",
                    suggest(name, PARAMS.iter().map(|p| p.name))
                ),
            )
        })
    }

    /// Sets a parameter by name after checking its rule.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), InputError> {
        let info = Rig::info(name)?;
        info.rule.check(value).map_err(|why| {
            InputError::at_key(name, format!("parameter '{name}' = {value}: {why}"))
        })?;
        *self.get_mut(name).expect("name from table") = value;
        Ok(())
    }

    /// Checks every parameter and the relations between them.
    pub fn validate(&self) -> Result<(), InputError> {
        for p in PARAMS {
            let v = self.get(p.name).expect("name from table");
            p.rule.check(v).map_err(|why| {
                InputError::at_key(p.name, format!("parameter '{}' = {v}: {why}", p.name))
            })?;
        }
        if self.spool_tau > 0.0 && self.spool_wn > 0.0 {
            return Err(InputError::at_key(
                "spool_wn",
                format!(
                    "parameters 'spool_tau' = {} and 'spool_wn' = {}: a spool is first-order \
                     (spool_tau) or second-order (spool_wn, spool_zeta), not both",
                    self.spool_tau, self.spool_wn
                ),
            ));
        }
        if self.p_a <= self.p_0 {
            return Err(InputError::at_key(
                "p_a",
                format!(
                    "parameter 'p_a' = {} must exceed 'p_0' = {} (the supply drives the load)",
                    self.p_a, self.p_0
                ),
            ));
        }
        if self.supply_droop >= self.p_a - self.p_0 {
            return Err(InputError::at_key(
                "supply_droop",
                format!(
                    "parameter 'supply_droop' = {} must be below 'p_a' - 'p_0' = {} (the \
                     drooped supply must still drive the load at choked flow)",
                    self.supply_droop,
                    self.p_a - self.p_0
                ),
            ));
        }
        Ok(())
    }

    /// Loads a rig TOML file (rig parameter names at the top level or under `[rig]`);
    /// names it does not give keep the reference values.
    pub fn from_toml_file(path: &Path) -> Result<Rig, InputError> {
        let text = crate::input_file::read_input(path, "rig file")?;
        Rig::from_toml_str(&text).map_err(|e| e.in_file(path))
    }

    /// Parses a rig from TOML text, see [`Rig::from_toml_file`].
    pub fn from_toml_str(text: &str) -> Result<Rig, InputError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            InputError::new(format!("malformed TOML: {}", one_line(&e.to_string())))
        })?;
        let table = match table.get("rig") {
            Some(toml::Value::Table(t)) => t.clone(),
            _ => table,
        };
        let mut rig = Rig::reference();
        for (key, value) in &table {
            let v = match value {
                toml::Value::Float(f) => *f,
                toml::Value::Integer(i) => *i as f64,
                other => {
                    // Validate the name first so an unknown key is reported as such.
                    Rig::info(key)?;
                    return Err(InputError::at_key(
                        key.as_str(),
                        format!(
                            "parameter '{key}': expected a number, found {}",
                            other.type_str()
                        ),
                    ));
                }
            };
            rig.set(key, v)?;
        }
        rig.validate()?;
        Ok(rig)
    }

    /// Applies `NAME=VALUE` overrides in order.
    pub fn apply_overrides<S: AsRef<str>>(&mut self, sets: &[S]) -> Result<(), InputError> {
        for s in sets {
            let s = s.as_ref();
            let (name, value) = s
                .split_once('=')
                .ok_or_else(|| InputError::new(format!("--set '{s}': expected NAME=VALUE")))?;
            let name = name.trim();
            Rig::info(name).map_err(|e| e.context("--set"))?;
            let v: f64 = value.trim().parse().map_err(|_| {
                InputError::at_key(
                    name,
                    format!("--set {name}: '{}' is not a number", value.trim()),
                )
            })?;
            self.set(name, v).map_err(|e| e.context("--set"))?;
        }
        self.validate()
    }

    /// The TOML text of this rig (every parameter of [`Rig::listed`], in table order).
    pub fn to_toml(&self) -> String {
        let mut out = String::new();
        for (name, value) in self.listed() {
            out.push_str(&format!("{name} = {value:?}\n"));
        }
        out
    }
}

/// Collapses a multi-line message (toml's errors quote the source) into one line.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// `" (did you mean 'x'?)"` for the nearest candidate within a small edit distance.
pub fn suggest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> String {
    let best = candidates
        .map(|c| (edit_distance(name, c), c))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((d, c)) if d <= 3.max(name.len() / 3) => format!(" (did you mean '{c}'?)"),
        _ => String::new(),
    }
}

fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for i in 1..=a.len() {
        let mut cur = vec![i; b.len() + 1];
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            cur[j] = (prev[j] + 1).min(cur[j - 1] + 1).min(prev[j - 1] + cost);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_rig_is_valid_and_matches_table_order() {
        let rig = Rig::reference();
        rig.validate().unwrap();
        assert_eq!(PARAMS.len(), 34);
        for p in PARAMS {
            assert!(rig.get(p.name).is_some(), "{}", p.name);
        }
    }

    #[test]
    fn unknown_name_suggests_nearest() {
        let e = Rig::reference().set("c_etta", 1.0).unwrap_err();
        assert_eq!(e.key(), Some("c_etta"));
        let e = e.to_string();
        assert!(
            e.contains("unknown parameter 'c_etta'") && e.contains("did you mean 'c_eta'"),
            "{e}"
        );
    }

    #[test]
    fn rules_are_enforced() {
        let mut rig = Rig::reference();
        assert!(rig
            .set("v_h0", 0.0)
            .unwrap_err()
            .to_string()
            .contains("must be > 0"));
        assert!(rig
            .set("z_lam", 1.0)
            .unwrap_err()
            .to_string()
            .contains("strictly between"));
        assert!(rig
            .set("e_oil", f64::NAN)
            .unwrap_err()
            .to_string()
            .contains("finite"));
        rig.set("f_r", -20.0).unwrap();
        assert_eq!(rig.f_r, -20.0);
        assert_eq!(rig.set("v_h0", 0.0).unwrap_err().key(), Some("v_h0"));
    }

    #[test]
    fn a_rig_file_error_names_the_file_and_the_parameter() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rig.toml");
        std::fs::write(
            &path,
            "c_eta = 250
e_oil = -1
",
        )
        .unwrap();
        let e = Rig::from_toml_file(&path).unwrap_err();
        let file = path.display().to_string();
        assert_eq!((e.file(), e.key()), (Some(file.as_str()), Some("e_oil")));
        assert!(
            e.to_string()
                .starts_with(&format!("{file}: parameter 'e_oil' = -1: ")),
            "{e}"
        );
        std::fs::write(
            &path,
            "[rig]
c_eta = true
",
        )
        .unwrap();
        let e = Rig::from_toml_file(&path).unwrap_err();
        assert_eq!((e.file(), e.key()), (Some(file.as_str()), Some("c_eta")));
        let e = Rig::from_toml_file(&dir.path().join("none.toml")).unwrap_err();
        assert!(e.file().is_some_and(|f| f.ends_with("none.toml")), "{e}");
        assert!(e.what.starts_with("cannot read rig file: "), "{e}");
    }

    #[test]
    fn toml_round_trip_and_partial_files() {
        let mut rig = Rig::reference();
        rig.c_eta = 412.5;
        let back = Rig::from_toml_str(&rig.to_toml()).unwrap();
        assert_eq!(back, rig);
        let partial = Rig::from_toml_str("[rig]\nc_eta = 250\n").unwrap();
        assert_eq!(partial.c_eta, 250.0);
        assert_eq!(partial.e_oil, 7.0e8);
        assert!(Rig::from_toml_str("c_eta = 'x'")
            .unwrap_err()
            .to_string()
            .contains("expected a number"));
        assert!(Rig::from_toml_str("c_eta = = 3")
            .unwrap_err()
            .to_string()
            .contains("malformed TOML"));
    }

    #[test]
    fn overrides_parse_and_validate() {
        let mut rig = Rig::reference();
        rig.apply_overrides(&["c_eta=200", "e_oil = 1e9"]).unwrap();
        assert_eq!((rig.c_eta, rig.e_oil), (200.0, 1e9));
        assert!(rig.apply_overrides(&["c_eta"]).is_err());
        let e = rig.apply_overrides(&["c_eta=abc"]).unwrap_err();
        assert_eq!(e.key(), Some("c_eta"));
        assert_eq!(e.to_string(), "--set c_eta: 'abc' is not a number");
        // A --set name the table does not know: the place is the name, the flag is context.
        let e = rig.apply_overrides(&["c_etx=1"]).unwrap_err();
        assert_eq!(
            (e.key(), e.context.as_slice()),
            (Some("c_etx"), &["--set".to_string()][..])
        );
        assert!(rig
            .apply_overrides(&["p_a=1e4"])
            .unwrap_err()
            .to_string()
            .contains("must exceed"));
    }
}
