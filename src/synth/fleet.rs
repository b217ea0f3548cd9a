//! A fleet of emulated rigs (`synth --fleet N`, docs/fleet.md): each rig drawn from a
//! log-normal population around a base rig, some with a planted defect, each measured
//! with the same experiments; one folder of traces per rig and a truth file
//! (`truth.json`) with every rig's parameters and the population in the coordinates the
//! population step reports.
//!
//! The draws: for `NAME=REL`, `value = base · exp(REL · z)` with `z` standard normal, so
//! the base value is the population's median and `REL` the standard deviation of
//! `ln value` (about the relative spread). The truth file gives the population in the
//! coordinates the population step models it in (`crate::population::coords`: log-normal
//! for every parameter bounded at zero, since every drawn rig has it above zero) and,
//! for a step that falls back to normal, the log-normal's mean `base · exp(REL²/2)` and
//! standard deviation `mean · √(exp(REL²) − 1)`.

use super::{synthesize, SynthOptions};
use crate::error::{Error, InputError};
use crate::experiment::Experiment;
use crate::params::Rig;
use crate::random::{splitmix64, SplitMix64};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A planted defect: one rig's parameter multiplied or set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Defect {
    /// 1-based rig number.
    pub rig: usize,
    /// Parameter name.
    pub name: String,
    /// `Some(f)`: multiplied by `f`; `None`: set to `value`.
    pub times: Option<f64>,
    /// The value set (with `times = None`).
    pub value: f64,
}

impl Defect {
    /// `K:NAME*F` (multiply) or `K:NAME=V` (set), `K` the 1-based rig number.
    pub fn parse(s: &str, n: usize) -> Result<Defect, InputError> {
        let bad = |why: &str| {
            InputError::new(format!(
                "`defect` '{s}': {why} (expected K:NAME*FACTOR or K:NAME=VALUE, K in 1..={n})"
            ))
        };
        let (k, rest) = s.split_once(':').ok_or_else(|| bad("no ':'"))?;
        let rig: usize = k.trim().parse().map_err(|_| bad("K is not a rig number"))?;
        if rig == 0 || rig > n {
            return Err(bad("no such rig"));
        }
        let (name, times, value) = if let Some((name, f)) = rest.split_once('*') {
            let f: f64 = f
                .trim()
                .parse()
                .map_err(|_| bad("FACTOR is not a number"))?;
            (name.trim(), Some(f), f64::NAN)
        } else if let Some((name, v)) = rest.split_once('=') {
            let v: f64 = v.trim().parse().map_err(|_| bad("VALUE is not a number"))?;
            (name.trim(), None, v)
        } else {
            return Err(bad("no '*' or '='"));
        };
        Rig::info(name).map_err(|e| InputError::new(format!("`defect` '{s}': {e}")))?;
        Ok(Defect {
            rig,
            name: name.to_string(),
            times,
            value,
        })
    }
}

/// What a fleet is.
#[derive(Debug, Clone)]
pub struct FleetSpec {
    /// Number of rigs.
    pub n: usize,
    /// `(NAME, REL)`: the log-normal spreads.
    pub spread: Vec<(String, f64)>,
    /// Seed of every draw and every trace.
    pub seed: u64,
    /// Planted defects.
    pub defects: Vec<Defect>,
    /// The base rig (the population's median).
    pub base: Rig,
    /// The experiments each rig runs, with the file stem each trace is named after.
    pub experiments: Vec<(String, Experiment)>,
    /// The sensors (the seed and rig name are set per trace).
    pub sensors: SynthOptions,
}

/// Most rigs of one fleet.
pub const MAX_FLEET: usize = 10_000;

impl FleetSpec {
    /// The fleet `synth --fleet N --spread ... --defect ...` describes, from the flags'
    /// texts and the experiment files (each trace is named after its file's stem), every
    /// input checked and nothing written: shared by the CLI and the Python package, so
    /// that both refuse the same input with the same line.
    pub fn from_files(
        n: usize,
        spread: &[String],
        defects: &[String],
        base: &Rig,
        experiments: &[PathBuf],
        out: &Path,
        sensors: &SynthOptions,
    ) -> Result<FleetSpec, Error> {
        if n == 0 {
            return Err(InputError::new("`fleet`: must be at least 1").into());
        }
        crate::limits::count("`fleet`", n, MAX_FLEET)?;
        let spread = parse_spread(spread)?;
        let defects = defects
            .iter()
            .map(|d| Defect::parse(d, n))
            .collect::<Result<Vec<_>, _>>()?;
        let mut exps: Vec<(String, Experiment)> = vec![];
        for p in experiments {
            let e = Experiment::from_file(p)?;
            e.validate(base).map_err(|e| e.in_file(p))?;
            crate::limits::samples("`rate`", e.run.t_end, sensors.rate_for(&e))?;
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "run".into());
            if exps.iter().any(|(s, _)| *s == stem) {
                return Err(InputError::new(format!(
                    "`experiment`: two experiments named {stem}: each rig's trace is named after its experiment's file"
                ))
                .into());
            }
            exps.push((stem, e));
        }
        if out.is_file() {
            return Err(InputError::new(format!(
                "`out` {}: with `fleet`, a directory (this is a file)",
                out.display()
            ))
            .into());
        }
        check_out(out, n, &exps)?;
        let spec = FleetSpec {
            n,
            spread,
            seed: sensors.seed,
            defects,
            base: *base,
            experiments: exps,
            sensors: sensors.clone(),
        };
        // every draw checked before anything is written
        draw(&spec)?;
        Ok(spec)
    }
}

/// Refuses an `out` that holds something this fleet would not rewrite (a rig folder of
/// a bigger fleet, a trace of another experiment, any other file): a stale rig left
/// beside the new ones would join the next `calibrate` of the directory as if it were
/// one of them. Nothing is deleted: what is there may be someone's data.
fn check_out(out: &Path, n: usize, exps: &[(String, Experiment)]) -> Result<(), InputError> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    let rigs: std::collections::BTreeSet<String> = (0..n).map(|i| rig_name(i, n)).collect();
    let traces: std::collections::BTreeSet<String> =
        exps.iter().map(|(stem, _)| format!("{stem}.csv")).collect();
    let mut stale: Vec<String> = vec![];
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if name == "truth.json" && !is_dir {
            continue;
        }
        if !(is_dir && rigs.contains(&name)) {
            stale.push(name);
            continue;
        }
        if let Ok(inner) = std::fs::read_dir(e.path()) {
            for f in inner.flatten() {
                let file = f.file_name().to_string_lossy().into_owned();
                if !traces.contains(&file) {
                    stale.push(format!("{name}/{file}"));
                }
            }
        }
    }
    if stale.is_empty() {
        return Ok(());
    }
    stale.sort();
    let more = match stale.len() {
        1 => String::new(),
        k => format!(" and {} more", k - 1),
    };
    Err(InputError::new(format!(
        "`out` {}: holds {}{more}, which this fleet of {n} rigs would not rewrite (a stale rig would join the next calibrate of it); give a new or empty directory, or remove them (synth deletes nothing)",
        out.display(),
        stale[0]
    )))
}

/// One parameter of the true population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthParam {
    /// `REL`: standard deviation of `ln value`.
    pub sd_log: f64,
    /// Median (the base value).
    pub median: f64,
    /// Mean `median · exp(REL²/2)`.
    pub mean_linear: f64,
    /// Standard deviation `mean · √(exp(REL²) − 1)`.
    pub sd_linear: f64,
    /// Whether the population step models it log-normal.
    pub log_space: bool,
    /// The centre the population step reports: `median` if `log_space`, else the mean.
    pub mean: f64,
    /// The spread it reports: `sd_log` if `log_space`, else `sd_linear`.
    pub sd: f64,
}

/// One rig of the truth file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthRig {
    /// Its folder.
    pub dir: String,
    /// The drawn (and defected) values of the spread and defect parameters.
    pub params: BTreeMap<String, f64>,
    /// Its planted defects, in words (empty: a rig of the population).
    pub defects: Vec<String>,
}

/// `truth.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Seed.
    pub seed: u64,
    /// The population.
    pub population: BTreeMap<String, TruthParam>,
    /// Every rig, by name.
    pub rigs: BTreeMap<String, TruthRig>,
    /// The rigs with a planted defect.
    pub outliers: Vec<String>,
    /// The base rig, every parameter.
    pub base: BTreeMap<String, f64>,
}

/// The rig names: `R01`..`RNN`, zero-padded to the width of `n`.
pub fn rig_name(i: usize, n: usize) -> String {
    let w = n.to_string().len().max(2);
    format!("R{:0w$}", i + 1)
}

/// Draws the fleet's rigs (defects applied) and its truth, no traces.
pub fn draw(spec: &FleetSpec) -> Result<(Vec<Rig>, Truth), InputError> {
    for (name, rel) in &spec.spread {
        Rig::info(name).map_err(|e| InputError::new(format!("`spread`: {e}")))?;
        if !(rel.is_finite() && *rel >= 0.0) {
            return Err(InputError::new(format!(
                "`spread` {name}={rel}: REL must be a finite number >= 0"
            )));
        }
        if spec.base.get(name).is_none_or(|v| v <= 0.0) {
            return Err(InputError::new(format!(
                "`spread` {name}: the base rig's value must be > 0 for a log-normal spread around it (set it with `set` {name}=VALUE)"
            )));
        }
    }
    let mut population = BTreeMap::new();
    for (name, rel) in &spec.spread {
        let median = spec.base.get(name).unwrap_or(0.0);
        let mean_linear = median * (0.5 * rel * rel).exp();
        let sd_linear = mean_linear * ((rel * rel).exp() - 1.0).sqrt();
        // the rigs all have it, above zero: log-normal wherever it can be
        let log_space = crate::population::coords::log_capable(name)?;
        population.insert(
            name.clone(),
            TruthParam {
                sd_log: *rel,
                median,
                mean_linear,
                sd_linear,
                log_space,
                mean: if log_space { median } else { mean_linear },
                sd: if log_space { *rel } else { sd_linear },
            },
        );
    }
    let mut rigs = vec![];
    let mut truth_rigs = BTreeMap::new();
    let mut outliers = vec![];
    let mut state = spec.seed ^ 0x6a09_e667_f3bc_c908;
    for i in 0..spec.n {
        let mut g = SplitMix64(splitmix64(&mut state));
        let mut rig = spec.base;
        let mut params = BTreeMap::new();
        for (name, rel) in &spec.spread {
            let z = g.normal();
            let v = spec.base.get(name).unwrap_or(0.0) * (rel * z).exp();
            rig.set(name, v)?;
            params.insert(name.clone(), v);
        }
        let mut words = vec![];
        for d in spec.defects.iter().filter(|d| d.rig == i + 1) {
            let old = rig.get(&d.name).unwrap_or(0.0);
            let v = match d.times {
                Some(f) => old * f,
                None => d.value,
            };
            rig.set(&d.name, v)
                .map_err(|e| InputError::new(format!("`defect` {}:{}: {e}", d.rig, d.name)))?;
            params.insert(d.name.clone(), v);
            words.push(match d.times {
                Some(f) => format!("{} ×{f}", d.name),
                None => format!("{} = {v}", d.name),
            });
        }
        rig.validate()?;
        let name = rig_name(i, spec.n);
        if !words.is_empty() {
            outliers.push(name.clone());
        }
        truth_rigs.insert(
            name.clone(),
            TruthRig {
                dir: name.clone(),
                params,
                defects: words,
            },
        );
        rigs.push(rig);
    }
    let base = spec
        .base
        .listed()
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    Ok((
        rigs,
        Truth {
            seed: spec.seed,
            population,
            rigs: truth_rigs,
            outliers,
            base,
        },
    ))
}

/// Writes the fleet under `out`: `out/<rig>/<experiment>.csv` for every rig and
/// experiment (each trace with its own seed from the fleet's, `# rig = <rig>`), and
/// `out/truth.json`. In parallel over the traces; the bytes do not depend on the
/// thread count.
pub fn write_fleet(spec: &FleetSpec, out: &Path) -> Result<Truth, Error> {
    let (rigs, truth) = draw(spec)?;
    let mut jobs: Vec<(usize, usize, PathBuf, u64)> = vec![];
    let mut state = spec.seed ^ 0xbb67_ae85_84ca_a73b;
    for i in 0..spec.n {
        for (j, (stem, _)) in spec.experiments.iter().enumerate() {
            let path = out.join(rig_name(i, spec.n)).join(format!("{stem}.csv"));
            jobs.push((i, j, path, splitmix64(&mut state)));
        }
    }
    // no experiment: the truth file alone (the rigs, for a check of a law on them)
    std::fs::create_dir_all(out)
        .map_err(|e| InputError::new(format!("{}: cannot create: {e}", out.display())))?;
    for i in (0..spec.n).filter(|_| !spec.experiments.is_empty()) {
        let d = out.join(rig_name(i, spec.n));
        std::fs::create_dir_all(&d)
            .map_err(|e| InputError::new(format!("{}: cannot create: {e}", d.display())))?;
    }
    jobs.par_iter()
        .map(|(i, j, path, seed)| -> Result<(), Error> {
            let opts = SynthOptions {
                seed: *seed,
                rig_name: Some(rig_name(*i, spec.n)),
                ..spec.sensors.clone()
            };
            let mut trace = synthesize(&rigs[*i], &spec.experiments[*j].1, &opts).map_err(|e| {
                Error::from(InputError::new(format!(
                    "rig {}, experiment {}: {e}",
                    rig_name(*i, spec.n),
                    spec.experiments[*j].0
                )))
            })?;
            trace.source = path.display().to_string();
            crate::trace::write_trace(path, &trace)?;
            Ok(())
        })
        .collect::<Result<Vec<()>, Error>>()?;
    let mut text = serde_json::to_string_pretty(&truth)
        .map_err(|e| InputError::new(format!("cannot serialise the truth file: {e}")))?;
    text.push('\n');
    crate::trace::write_atomic(&out.join("truth.json"), text.as_bytes())?;
    Ok(truth)
}

/// Parses `NAME=REL,...`.
pub fn parse_spread(items: &[String]) -> Result<Vec<(String, f64)>, InputError> {
    let mut v: Vec<(String, f64)> = vec![];
    for s in items.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        let (name, rel) = s
            .split_once('=')
            .ok_or_else(|| InputError::new(format!("`spread` '{s}': expected NAME=REL")))?;
        let rel: f64 = rel
            .trim()
            .parse()
            .map_err(|_| InputError::new(format!("`spread` '{s}': REL is not a number")))?;
        if v.iter().any(|(n, _)| n == name.trim()) {
            return Err(InputError::new(format!(
                "`spread`: {} given twice",
                name.trim()
            )));
        }
        v.push((name.trim().to_string(), rel));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_log_normal_around_the_base_and_defects_land_on_their_rig() {
        let spec = FleetSpec {
            n: 2000,
            spread: vec![("c_eta".into(), 0.1), ("air_fraction".into(), 0.2)],
            seed: 3,
            defects: vec![Defect::parse("7:c_eta*2", 2000).unwrap()],
            base: {
                let mut r = Rig::reference();
                r.air_fraction = 1e-3;
                r
            },
            experiments: vec![],
            sensors: SynthOptions::default(),
        };
        let (rigs, truth) = draw(&spec).unwrap();
        let ln: Vec<f64> = rigs
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 6)
            .map(|(_, r)| (r.c_eta / 300.0).ln())
            .collect();
        let m = ln.iter().sum::<f64>() / ln.len() as f64;
        let s = (ln.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (ln.len() - 1) as f64).sqrt();
        // sampling errors of 2000 draws: sd/√n = 0.0022 for the mean, 1.6 % for the sd
        assert!(m.abs() < 0.008 && (s / 0.1 - 1.0).abs() < 0.06, "{m} {s}");
        let air: Vec<f64> = rigs.iter().map(|r| r.air_fraction).collect();
        let am = air.iter().sum::<f64>() / air.len() as f64;
        let t = &truth.population["air_fraction"];
        assert!(
            t.log_space && t.mean == 1e-3 && (am / t.mean_linear - 1.0).abs() < 0.02,
            "{am} {}",
            t.mean_linear
        );
        assert_eq!(truth.outliers, vec!["R0007".to_string()]);
        // the defect doubles the drawn value: 2·exp(0.1 z) > 1.3 for z > −4.3
        assert_eq!(truth.rigs["R0007"].params["c_eta"], rigs[6].c_eta);
        assert!(rigs[6].c_eta / 300.0 > 1.3 && truth.rigs["R0007"].defects.len() == 1);
        assert!(Defect::parse("0:c_eta*2", 5).is_err() && Defect::parse("2:c_et*2", 5).is_err());
    }
}
