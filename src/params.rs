//! Rig parameters (SPEC §3): the typed struct, the reference rig, TOML files and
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
}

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
}

macro_rules! param_table {
    ($( $field:ident, $unit:expr, $rule:expr, $scale:expr, $log:expr, $meaning:expr; )*) => {
        /// Every rig parameter, in the order of SPEC §3.
        pub const PARAMS: &[ParamInfo] = &[
            $( ParamInfo { name: stringify!($field), unit: $unit, meaning: $meaning, rule: $rule, scale: $scale, log_scale: $log }, )*
        ];

        impl Rig {
            /// Value of a parameter by name.
            pub fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($field) => Some(self.$field), )*
                    _ => None,
                }
            }

            /// Mutable reference to a parameter by name.
            pub fn get_mut(&mut self, name: &str) -> Option<&mut f64> {
                match name {
                    $( stringify!($field) => Some(&mut self.$field), )*
                    _ => None,
                }
            }
        }
    };
}

param_table! {
    m_r, "kg", Rule::Positive, 5.0, true, "mass of the mobile assembly piston-rod-load";
    c_eta, "N s/m", Rule::NonNegative, 300.0, true, "viscous damping factor";
    f_r, "N", Rule::Finite, 10.0, false, "external force (opposes y growth)";
    f_c, "N", Rule::NonNegative, 10.0, false, "Coulomb friction";
    v_s, "m/s", Rule::Positive, 0.005, true, "velocity scale of the Coulomb term";
    stroke, "m", Rule::Positive, 0.5, true, "maximum travel of the rods";
    s_p, "m^2", Rule::Positive, 4.9e-4, true, "pneumatic piston area";
    s_h, "m^2", Rule::Positive, 8.8e-4, true, "hydraulic annulus area";
    v_p0, "m^3", Rule::Positive, 2.0e-5, true, "pneumatic dead volume, each chamber";
    v_h0, "m^3", Rule::Positive, 4.0e-5, true, "hydraulic dead volume, each chamber";
    e_oil, "Pa", Rule::Positive, 7.0e8, true, "effective oil bulk modulus";
    rho, "kg/m^3", Rule::Positive, 870.0, true, "oil density";
    p_a, "Pa", Rule::Positive, 7.0e5, true, "supply pressure (absolute)";
    p_0, "Pa", Rule::Positive, 1.013e5, true, "atmospheric pressure";
    t_a_k, "K", Rule::Positive, 293.15, true, "air temperature";
    r_gas, "J/(kg K)", Rule::Positive, 287.05, true, "specific gas constant of air";
    chi, "-", Rule::Between(1.0, 2.0), 1.4, false, "adiabatic exponent";
    s_np, "m^2", Rule::Positive, 1.0e-5, true, "effective flow area of the valve DPa with its tubing";
    s_nh, "m^2", Rule::Positive, 3.93e-6, true, "effective throttle area at nominal opening";
    p_hc, "Pa", Rule::Positive, 5.0e5, true, "hydraulic precharge (absolute)";
    dp_lam, "Pa", Rule::Positive, 1.0e3, true, "laminar pressure scale of the throttle law";
    z_lam, "-", Rule::Between(0.0, 1.0), 0.999, false, "pressure ratio above which the valve flow is linear";
}

impl Default for Rig {
    fn default() -> Self {
        Rig::reference()
    }
}

impl Rig {
    /// The reference rig of SPEC §3.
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
        }
    }

    /// Information about a parameter, or an error that suggests the nearest valid name.
    pub fn info(name: &str) -> Result<&'static ParamInfo, InputError> {
        PARAMS.iter().find(|p| p.name == name).ok_or_else(|| {
            InputError::new(format!(
                "unknown parameter '{name}'{}",
                suggest(name, PARAMS.iter().map(|p| p.name))
            ))
        })
    }

    /// Sets a parameter by name after checking its rule.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), InputError> {
        let info = Rig::info(name)?;
        info.rule
            .check(value)
            .map_err(|why| InputError::new(format!("parameter '{name}' = {value}: {why}")))?;
        *self.get_mut(name).expect("name from table") = value;
        Ok(())
    }

    /// Checks every parameter and the relations between them.
    pub fn validate(&self) -> Result<(), InputError> {
        for p in PARAMS {
            let v = self.get(p.name).expect("name from table");
            p.rule
                .check(v)
                .map_err(|why| InputError::new(format!("parameter '{}' = {v}: {why}", p.name)))?;
        }
        if self.p_a <= self.p_0 {
            return Err(InputError::new(format!(
                "parameter 'p_a' = {} must exceed 'p_0' = {} (the supply drives the load)",
                self.p_a, self.p_0
            )));
        }
        Ok(())
    }

    /// Loads a rig TOML file (names of SPEC §3 at the top level or under `[rig]`);
    /// names it does not give keep the reference values.
    pub fn from_toml_file(path: &Path) -> Result<Rig, InputError> {
        let text = crate::input_file::read_text(path).map_err(|e| {
            InputError::new(format!("{}: cannot read rig file: {e}", path.display()))
        })?;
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
                    return Err(InputError::new(format!(
                        "parameter '{key}': expected a number, found {}",
                        other.type_str()
                    )));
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
                InputError::new(format!("--set {name}: '{}' is not a number", value.trim()))
            })?;
            self.set(name, v).map_err(|e| e.context("--set"))?;
        }
        self.validate()
    }

    /// The TOML text of this rig (every parameter, in table order).
    pub fn to_toml(&self) -> String {
        let mut out = String::new();
        for p in PARAMS {
            out.push_str(&format!("{} = {:?}\n", p.name, self.get(p.name).unwrap()));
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
        assert_eq!(PARAMS.len(), 22);
        for p in PARAMS {
            assert!(rig.get(p.name).is_some(), "{}", p.name);
        }
    }

    #[test]
    fn unknown_name_suggests_nearest() {
        let e = Rig::reference().set("c_etta", 1.0).unwrap_err().to_string();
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
        assert!(rig
            .apply_overrides(&["c_eta=abc"])
            .unwrap_err()
            .to_string()
            .contains("not a number"));
        assert!(rig
            .apply_overrides(&["p_a=1e4"])
            .unwrap_err()
            .to_string()
            .contains("must exceed"));
    }
}
