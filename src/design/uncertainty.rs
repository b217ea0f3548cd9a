//! What the design must be robust to: scenarios of the rig parameters, either from a
//! relative spread (`--spread c_eta=0.15,s_nh=0.05`) or from a fit's covariance
//! (`--robust FIT.json`), and Monte-Carlo draws from the same uncertainty to check a
//! design against rigs between the scenarios.
//!
//! # Spread
//! `NAME=REL` means the parameter lies somewhere in `value (1 ± REL)`, independently of
//! the others. The scenarios are the corners of that box (all `2^n` sign combinations,
//! `n <= 5`): the final error and the pressures depend monotonically on each of these
//! parameters over a few per cent, so the corners are the worst cases. With more than
//! five parameters only the `2n` one-at-a-time points are used (interactions are then
//! not covered; the report says how many scenarios were used).
//!
//! # Fit covariance (our reading of FIT.json)
//! A fit reports, per free parameter, `value`, `stderr` and `ci95`, and the correlation
//! matrix of the estimates. Fits work in log space for positive parameters (those with
//! `log_scale` in [`crate::params::PARAMS`]), so for those we take
//! `θ = ln(p)`, `σ_θ = stderr / value` (first-order propagation: `stderr ≈ value σ_θ`)
//! and the reported correlation as that of the log-parameters (equal to first order).
//! Parameters that can be zero or negative (`f_r`, `f_c`, `chi`, `z_lam`) stay linear:
//! `θ = p`, `σ_θ = stderr`. A missing or null `stderr` is recovered from `ci95`
//! (`ln(hi/lo) / 3.92` in log space, `(hi - lo) / 3.92` linearly). Parameters absent from
//! the correlation block are uncorrelated. The covariance is `Σ = D R D`, `D =
//! diag(σ_θ)`; we factor it by eigen-decomposition `Σ = L Lᵀ`, `L = V Λ^½` (robust to a
//! rank-deficient fit: directions with no variance are dropped; a clearly indefinite
//! matrix is an input error).
//!
//! The nominal rig takes the fitted values. The scenarios are the "sigma points" `θ̂ +
//! L w` with `w` at the corners of the cube `{±2}^k` (`k <= 5` directions): the cube
//! contains the ball of radius 2 in whitened coordinates, so for an error that is close
//! to linear in `θ` a design that meets the tolerance at the corners meets it for at
//! least 95.4 % of the rigs the fit allows. With more than five directions the `2k`
//! points `±2 sqrt(k)` along the axes are used (their convex hull also contains the
//! radius-2 ball). Monte-Carlo draws are `θ̂ + L ξ`, `ξ ~ N(0, I)`.

use crate::error::InputError;
use crate::fit::{Correlation, FitOutcome};
use crate::params::Rig;
use nalgebra::{DMatrix, DVector};
use std::path::Path;

/// One rig the design must work on.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RigScenario {
    /// Short name for reports ("nominal", "c_eta-15% s_nh+5%", ...).
    pub name: String,
    /// The rig.
    pub rig: Rig,
    /// Values of the uncertain parameters in this scenario.
    pub params: Vec<(String, f64)>,
}

/// A fit's parameter as the designer uses it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitParam {
    /// Rig parameter name.
    pub name: String,
    /// Fitted value.
    pub value: f64,
    /// Standard deviation in the working space (log or linear), see the module docs.
    pub sigma: f64,
    /// Whether the parameter is handled in log space.
    pub log: bool,
}

/// The uncertainty a fit leaves: values, working-space standard deviations and the
/// covariance factor.
#[derive(Debug, Clone, PartialEq)]
pub struct FitCovariance {
    /// The fitted parameters.
    pub params: Vec<FitParam>,
    /// Correlation matrix in the order of `params`.
    pub correlation: DMatrix<f64>,
    /// Parameters the fit does not determine: uncertain over an interval instead.
    pub intervals: Vec<IntervalParam>,
    /// What the designer made of the fit (one line each, for the report).
    pub notes: Vec<String>,
}

/// Reads a FIT.json for a design (through the fitter's one typed reader), with a message
/// that says which file could not be read.
pub fn read_fit_file(path: &Path) -> Result<FitOutcome, InputError> {
    let text = crate::input_file::read_input(path, "fit file")?;
    crate::fit::json::parse_fit_json(&text).map_err(|e| e.in_file(path))
}

/// A fitted parameter the data do not determine (see [`undetermined`]): the design takes
/// it anywhere in `[lo, hi]` (its ci95, else its bounds, within its physical domain), with
/// both ends as scenarios, instead of a Gaussian of a standard error that means nothing.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IntervalParam {
    /// Rig parameter name.
    pub name: String,
    /// Fitted value (the nominal rig's), inside `[lo, hi]`.
    pub value: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// Why a fitted parameter is not determined, or `None` when it is: no standard error,
/// a relative error above 1 in log space (the Gaussian would put sigma points at a few
/// per cent or many times the value), or a 95 % interval that reaches a bound of the fit
/// (the likelihood does not close there, so the interval is not a Gaussian's).
pub fn undetermined(
    value: f64,
    sigma: Option<f64>,
    log: bool,
    ci: Option<(f64, f64)>,
    bounds: [f64; 2],
) -> Option<String> {
    let at = |c: f64, b: f64| b.is_finite() && (c - b).abs() <= 1e-9 * b.abs().max(1e-300);
    match (sigma, ci) {
        (None, _) => Some("no standard error".into()),
        (Some(s), _) if log && s > 1.0 => Some(format!(
            "its standard error {} is more than the value itself",
            crate::numfmt::sig(s * value, 2)
        )),
        (_, Some((lo, hi))) if at(lo, bounds[0]) || at(hi, bounds[1]) => Some(format!(
            "its 95 % interval [{}, {}] reaches a bound of the fit",
            crate::numfmt::interval(lo, hi, 4)[0],
            crate::numfmt::interval(lo, hi, 4)[1]
        )),
        _ => None,
    }
}

/// The interval an undetermined parameter is taken over: its ci95 (clipped to its bounds)
/// when finite and not a point, else its bounds, always within its physical domain.
fn interval_of(
    name: &str,
    value: f64,
    ci: Option<(f64, f64)>,
    bounds: [f64; 2],
) -> Option<(f64, f64)> {
    let b = (bounds[0].is_finite() && bounds[1].is_finite() && bounds[1] > bounds[0])
        .then_some((bounds[0], bounds[1]));
    let (lo, hi) = match (ci.filter(|(lo, hi)| hi > lo), b) {
        (Some((lo, hi)), Some((bl, bh))) => (lo.max(bl), hi.min(bh)),
        (Some(c), None) => c,
        (None, Some(b)) => b,
        (None, None) => return None,
    };
    let (lo, hi) = (
        clamp_to_domain(name, lo.min(value)),
        clamp_to_domain(name, hi.max(value)),
    );
    (hi > lo).then_some((lo, hi))
}

/// `v` moved into the parameter's physical domain (its [`crate::params::Rule`]): a sigma
/// point or an interval end beyond a physical limit (a friction below zero, a spool lag
/// below zero) is held at the limit, where the rig is still a rig.
pub fn clamp_to_domain(name: &str, v: f64) -> f64 {
    use crate::params::Rule;
    let Ok(info) = Rig::info(name) else { return v };
    match info.rule {
        Rule::Finite => v,
        Rule::NonNegative => v.max(0.0),
        Rule::Positive => v.max(f64::MIN_POSITIVE),
        Rule::Between(lo, hi) => {
            let e = 1e-9 * (hi - lo);
            v.clamp(lo + e, hi - e)
        }
        Rule::FromBelow(lo, hi) => v.clamp(lo, hi - 1e-9 * (hi - lo)),
    }
}

/// Where the scenarios come from.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Uncertainty {
    /// Only the nominal rig.
    #[default]
    None,
    /// Independent relative spreads `(name, rel)`.
    Spread(Vec<(String, f64)>),
    /// A fit's covariance.
    Fit(FitCovariance),
    /// A fit's covariance and, on top of its values, relative spreads (the rig may drift
    /// from what was fitted: a spool that wears, air that comes and goes).
    FitSpread(FitCovariance, Vec<(String, f64)>),
}

/// Sigma-point radius in whitened coordinates (see the module docs).
pub const SIGMA_RADIUS: f64 = 2.0;
/// Largest number of directions whose cube corners are all used.
pub const MAX_CORNER_DIMS: usize = 5;

/// Parses `NAME=REL,NAME=REL,...`.
pub fn parse_spread(spec: &str) -> Result<Vec<(String, f64)>, InputError> {
    let mut out: Vec<(String, f64)> = vec![];
    for part in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, rel) = part.split_once('=').ok_or_else(|| {
            InputError::new(format!(
                "`spread` '{part}': expected NAME=REL (for example c_eta=0.15)"
            ))
        })?;
        let name = name.trim();
        let info = Rig::info(name).map_err(|e| e.context("`spread`"))?;
        let rel: f64 = rel.trim().parse().map_err(|_| {
            InputError::new(format!("`spread` {name}: '{}' is not a number", rel.trim()))
        })?;
        if !(rel.is_finite() && rel >= 0.0) {
            return Err(InputError::new(format!(
                "`spread` {name}={rel}: the relative spread must be a finite number >= 0"
            )));
        }
        if info.log_scale && rel >= 1.0 {
            return Err(InputError::new(format!(
                "`spread` {name}={rel}: a relative spread of 1 or more would make the positive parameter '{name}' zero or negative"
            )));
        }
        if out.iter().any(|(n, _)| n == name) {
            return Err(InputError::new(format!(
                "`spread`: '{name}' is given twice"
            )));
        }
        out.push((name.to_string(), rel));
    }
    if out.is_empty() {
        return Err(InputError::new(
            "`spread`: expected NAME=REL,... (for example c_eta=0.15,s_nh=0.05)",
        ));
    }
    Ok(out)
}

impl FitCovariance {
    /// Reads a FIT.json file (see the module docs for the interpretation).
    pub fn from_json_file(path: &Path) -> Result<FitCovariance, InputError> {
        FitCovariance::from_fit(&read_fit_file(path)?).map_err(|e| e.in_file(path))
    }

    /// Parses FIT.json text (through the fitter's one typed reader).
    pub fn from_json_str(text: &str) -> Result<FitCovariance, InputError> {
        let fit = crate::fit::json::parse_fit_json(text)?;
        FitCovariance::from_fit(&fit)
    }

    /// The covariance of a fit's parameters: each parameter's standard error (or, without
    /// one, its ci95 read as ±1.96 σ), in log space where the parameter is log-scaled, and
    /// the correlation matrix (identity when the fit has none). A parameter the fit does
    /// not determine (see [`undetermined`]), or that the fit's own warnings name (on a
    /// bound, not determined: [`super::trust::warned_parameters`]), goes to
    /// [`FitCovariance::intervals`] instead, with a note.
    pub fn from_fit(fit: &FitOutcome) -> Result<FitCovariance, InputError> {
        if fit.params.is_empty() {
            return Err(InputError::new(
                "'params' is missing or empty (NAME: {value, stderr, ci95}): the fit has no free parameter",
            ));
        }
        let finite = |x: f64| Some(x).filter(|x| x.is_finite());
        let warned = super::trust::warned_parameters(fit);
        let mut all = vec![];
        let mut intervals = vec![];
        let mut notes = vec![];
        for (name, entry) in &fit.params {
            let info = Rig::info(name).map_err(|e| e.context("params"))?;
            let what = format!("params.{name}");
            let value = finite(entry.value).ok_or_else(|| {
                InputError::new(format!("{what}: missing or non-numeric 'value'"))
            })?;
            let log = info.log_scale && value > 0.0;
            if info.log_scale && value <= 0.0 {
                return Err(InputError::new(format!(
                    "{what}: value {value} must be > 0 for this parameter"
                )));
            }
            let stderr = finite(entry.stderr);
            let ci = match (finite(entry.ci95[0]), finite(entry.ci95[1])) {
                (Some(lo), Some(hi)) if hi >= lo => Some((lo, hi)),
                _ => None,
            };
            if let Some(s) = stderr.filter(|s| *s < 0.0) {
                return Err(InputError::new(format!("{what}: stderr {s} must be >= 0")));
            }
            let sigma = match (stderr, ci) {
                (Some(s), _) => Some(if log { s / value } else { s }),
                (None, Some((lo, hi))) if log && lo <= 0.0 => {
                    return Err(InputError::new(format!(
                        "{what}: no stderr, and ci95 [{lo}, {hi}] does not stay positive"
                    )))
                }
                (None, Some((lo, hi))) if log => Some((hi / lo).ln() / 3.92),
                (None, Some((lo, hi))) => Some((hi - lo) / 3.92),
                (None, None) => None,
            };
            let why = undetermined(value, sigma, log, ci, entry.bounds).or_else(|| {
                warned.contains(name).then(|| {
                    "the fit's own warnings name it: on a bound of its search or not determined"
                        .to_string()
                })
            });
            if let Some(why) = why {
                let (lo, hi) = interval_of(name, value, ci, entry.bounds).ok_or_else(|| {
                    InputError::new(format!(
                        "{what}: the fit does not determine '{name}' ({why}) and gives neither a finite ci95 nor bounds to treat it as uncertain over"
                    ))
                })?;
                notes.push(format!(
                    "the fit does not determine '{name}' ({why}): the design treats it as uncertain over [{}, {}] (the ends are scenarios)",
                    crate::numfmt::interval(lo, hi, 4)[0],
                    crate::numfmt::interval(lo, hi, 4)[1]
                ));
                intervals.push(IntervalParam {
                    name: name.clone(),
                    value: value.clamp(lo, hi),
                    lo,
                    hi,
                });
                continue;
            }
            all.push(FitParam {
                name: name.clone(),
                value,
                sigma: sigma.unwrap_or(0.0),
                log,
            });
        }
        let corr = correlation_of(&fit.correlation, &all, &intervals)?;
        let fit = FitCovariance {
            params: all,
            correlation: corr,
            intervals,
            notes,
        };
        fit.factor()?;
        Ok(fit)
    }

    /// Covariance of the working-space parameters.
    pub fn covariance(&self) -> DMatrix<f64> {
        let s = DVector::from_iterator(self.params.len(), self.params.iter().map(|p| p.sigma));
        let d = DMatrix::from_diagonal(&s);
        &d * &self.correlation * &d
    }

    /// Factor `L` with `Σ = L Lᵀ`, one column per direction with variance.
    pub fn factor(&self) -> Result<DMatrix<f64>, InputError> {
        let cov = self.covariance();
        let n = cov.nrows();
        let eig = nalgebra::linalg::SymmetricEigen::new(cov);
        let lmax = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
        let mut cols = vec![];
        for k in 0..n {
            let l = eig.eigenvalues[k];
            if l < -1e-8 * lmax.max(1e-300) {
                return Err(InputError::new(
                    "correlation: the matrix is not positive semidefinite (not a correlation matrix)",
                ));
            }
            if l > 1e-12 * lmax && l > 0.0 {
                cols.push(eig.eigenvectors.column(k) * l.sqrt());
            }
        }
        Ok(if cols.is_empty() {
            DMatrix::zeros(n, 0)
        } else {
            DMatrix::from_columns(&cols)
        })
    }

    /// A rig with the working-space point `theta` (deviation from the fitted values).
    fn rig_at(
        &self,
        base: &Rig,
        theta: &DVector<f64>,
    ) -> Result<(Rig, Vec<(String, f64)>), InputError> {
        let mut rig = *base;
        let mut vals = vec![];
        for p in &self.intervals {
            rig.set(&p.name, p.value)
                .map_err(|e| InputError::new(format!("robust scenario: {e}")))?;
        }
        for (p, th) in self.params.iter().zip(theta.iter()) {
            let v = if p.log {
                p.value * th.exp()
            } else {
                clamp_to_domain(&p.name, p.value + th)
            };
            rig.set(&p.name, v)
                .map_err(|e| InputError::new(format!("robust scenario: {e}")))?;
            vals.push((p.name.clone(), v));
        }
        rig.validate()
            .map_err(|e| InputError::new(format!("robust scenario: {e}")))?;
        Ok((rig, vals))
    }
}

/// Corners of `{-1, 1}^k` in a fixed order (none for `k = 0`: no uncertain direction).
/// The correlation matrix of `params` (in their order) from a fit's correlation record:
/// checked to be square, within [-1, 1] and symmetric; identity when the record is empty.
/// Names of parameters taken over an interval (`skip`) may appear in the record; their
/// rows and columns are dropped.
fn correlation_of(
    c: &Correlation,
    params: &[FitParam],
    skip: &[IntervalParam],
) -> Result<DMatrix<f64>, InputError> {
    let n = params.len();
    let mut corr = DMatrix::<f64>::identity(n, n);
    if c.names.is_empty() && c.matrix.is_empty() {
        return Ok(corr);
    }
    let m = c.names.len();
    if c.matrix.len() != m {
        return Err(InputError::new(format!(
            "correlation: 'matrix' has {} rows for {m} names",
            c.matrix.len()
        )));
    }
    let mut idx = vec![];
    for nm in &c.names {
        let i = params.iter().position(|p| &p.name == nm);
        if i.is_none() && !skip.iter().any(|p| &p.name == nm) {
            return Err(InputError::new(format!(
                "correlation: '{nm}' is not among the fitted params"
            )));
        }
        idx.push(i);
    }
    for (r, row) in c.matrix.iter().enumerate() {
        if row.len() != m {
            return Err(InputError::new(format!(
                "correlation: matrix row {} must have {m} numbers",
                r + 1
            )));
        }
        for (col, &v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(InputError::new(format!(
                    "correlation: matrix[{}][{}] is not a number",
                    r + 1,
                    col + 1
                )));
            }
            if v.abs() > 1.0 + 1e-9 {
                return Err(InputError::new(format!(
                    "correlation: matrix[{}][{}] = {v} lies outside [-1, 1]",
                    r + 1,
                    col + 1
                )));
            }
            if let (true, Some(i), Some(j)) = (r != col, idx[r], idx[col]) {
                corr[(i, j)] = v;
            }
        }
    }
    for i in 0..n {
        for j in 0..i {
            if (corr[(i, j)] - corr[(j, i)]).abs() > 1e-6 {
                return Err(InputError::new(format!(
                    "correlation: matrix is not symmetric ({} / {})",
                    params[i].name, params[j].name
                )));
            }
            let a = 0.5 * (corr[(i, j)] + corr[(j, i)]);
            corr[(i, j)] = a;
            corr[(j, i)] = a;
        }
    }
    Ok(corr)
}

fn corners(k: usize) -> Vec<Vec<f64>> {
    if k == 0 {
        return vec![];
    }
    (0..1usize << k)
        .map(|m| {
            (0..k)
                .map(|i| if m >> i & 1 == 1 { 1.0 } else { -1.0 })
                .collect()
        })
        .collect()
}

fn pct(rel: f64) -> String {
    let p = rel * 100.0;
    if (p - p.round()).abs() < 1e-9 {
        format!("{:+}%", p.round() as i64)
    } else {
        format!("{p:+.3}%")
    }
}

/// One box dimension of the scenarios: a spread `value (1 ± rel)` or the interval of a
/// parameter the fit does not determine.
#[derive(Debug, Clone)]
struct BoxDim {
    name: String,
    kind: BoxKind,
}

#[derive(Debug, Clone, Copy)]
enum BoxKind {
    /// `v0 (1 ± rel)`.
    Rel { v0: f64, rel: f64 },
    /// `[lo, hi]`.
    Abs { lo: f64, hi: f64 },
}

impl BoxDim {
    /// The value and its label at side `s` (`-1` low end, `1` high end).
    fn at(&self, s: f64) -> (f64, String) {
        match self.kind {
            BoxKind::Rel { v0, rel } => (
                v0 * (1.0 + s * rel),
                format!("{}{}", self.name, pct(s * rel)),
            ),
            BoxKind::Abs { lo, hi } => {
                let v = if s < 0.0 { lo } else { hi };
                (v, format!("{}={v:.3e}", self.name))
            }
        }
    }

    /// A uniform draw from `u` in [0, 1).
    fn draw(&self, u: f64) -> f64 {
        match self.kind {
            BoxKind::Rel { v0, rel } => v0 * (1.0 + rel * (2.0 * u - 1.0)),
            BoxKind::Abs { lo, hi } => lo + (hi - lo) * u,
        }
    }
}

/// The spread's box dimensions around `nominal` (zero spreads left out).
fn spread_dims(spread: &[(String, f64)], nominal: &Rig) -> Result<Vec<BoxDim>, InputError> {
    let mut out = vec![];
    for (name, rel) in spread.iter().filter(|(_, r)| *r > 0.0) {
        let v0 = nominal.get(name).unwrap_or(0.0);
        if v0 == 0.0 {
            return Err(InputError::new(format!(
                "`spread` {name}: the nominal value is 0, a relative spread cannot move it"
            )));
        }
        out.push(BoxDim {
            name: name.clone(),
            kind: BoxKind::Rel { v0, rel: *rel },
        });
    }
    Ok(out)
}

/// The intervals of a fit's undetermined parameters as box dimensions.
fn interval_dims(fit: &FitCovariance) -> Vec<BoxDim> {
    fit.intervals
        .iter()
        .map(|p| BoxDim {
            name: p.name.clone(),
            kind: BoxKind::Abs { lo: p.lo, hi: p.hi },
        })
        .collect()
}

/// The box's scenarios: its corners (at most [`MAX_CORNER_DIMS`] dimensions), else the
/// `2n` one-at-a-time ends.
fn box_scenarios(
    dims: &[BoxDim],
    nominal: &Rig,
    what: &str,
) -> Result<Vec<RigScenario>, InputError> {
    let k = dims.len();
    let points: Vec<Vec<f64>> = if k <= MAX_CORNER_DIMS {
        corners(k)
    } else {
        (0..2 * k)
            .map(|j| {
                let mut w = vec![0.0; k];
                w[j / 2] = if j % 2 == 0 { -1.0 } else { 1.0 };
                w
            })
            .collect()
    };
    let mut out = vec![];
    for w in points {
        let mut rig = *nominal;
        let mut name = vec![];
        let mut vals = vec![];
        for (dim, s) in dims.iter().zip(&w) {
            if *s == 0.0 {
                continue;
            }
            let (v, label) = dim.at(*s);
            rig.set(&dim.name, v).map_err(|e| e.context(what))?;
            name.push(label);
            vals.push((dim.name.clone(), v));
        }
        rig.validate().map_err(|e| e.context(what))?;
        out.push(RigScenario {
            name: name.join(" "),
            rig,
            params: vals,
        });
    }
    Ok(out)
}

/// The sigma points of a fit's Gaussian part (see the module docs).
fn sigma_scenarios(fit: &FitCovariance, nominal: &Rig) -> Result<Vec<RigScenario>, InputError> {
    let l = fit.factor()?;
    let k = l.ncols();
    let points: Vec<Vec<f64>> = if k <= MAX_CORNER_DIMS {
        corners(k)
            .into_iter()
            .map(|c| c.into_iter().map(|s| s * SIGMA_RADIUS).collect())
            .collect()
    } else {
        let a = SIGMA_RADIUS * (k as f64).sqrt();
        (0..2 * k)
            .map(|j| {
                let mut w = vec![0.0; k];
                w[j / 2] = if j % 2 == 0 { -a } else { a };
                w
            })
            .collect()
    };
    let mut out = vec![];
    for w in points {
        let wv = DVector::from_vec(w.clone());
        let theta = &l * wv;
        let (rig, vals) = fit.rig_at(nominal, &theta)?;
        let name = format!(
            "sigma({})",
            w.iter()
                .map(|x| format!("{x:+.3}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string())
                .collect::<Vec<_>>()
                .join(",")
        );
        out.push(RigScenario {
            name,
            rig,
            params: vals,
        });
    }
    Ok(out)
}

impl Uncertainty {
    /// The fit, if the uncertainty has one.
    pub fn fit(&self) -> Option<&FitCovariance> {
        match self {
            Uncertainty::Fit(f) | Uncertainty::FitSpread(f, _) => Some(f),
            _ => None,
        }
    }

    /// Short name of the kind for reports: `none`, `spread`, `fit`, `fit+spread`.
    pub fn kind(&self) -> &'static str {
        match self {
            Uncertainty::None => "none",
            Uncertainty::Spread(_) => "spread",
            Uncertainty::Fit(_) => "fit",
            Uncertainty::FitSpread(..) => "fit+spread",
        }
    }

    /// The nominal rig: `base`, with a fit's values when the uncertainty has a fit.
    pub fn nominal(&self, base: &Rig) -> Result<Rig, InputError> {
        match self.fit() {
            Some(f) => Ok(f.rig_at(base, &DVector::zeros(f.params.len()))?.0),
            None => Ok(*base),
        }
    }

    /// The box dimensions: the fit's undetermined parameters, then the spread.
    fn box_dims(&self, nominal: &Rig) -> Result<Vec<BoxDim>, InputError> {
        let mut dims = self.fit().map(interval_dims).unwrap_or_default();
        match self {
            Uncertainty::Spread(s) | Uncertainty::FitSpread(_, s) => {
                dims.extend(spread_dims(s, nominal)?)
            }
            _ => {}
        }
        Ok(dims)
    }

    /// The scenarios: the nominal rig first, then a fit's sigma points, then the corners
    /// (or one-at-a-time ends) of the box of the spread and of the parameters the fit
    /// does not determine (see the module docs).
    pub fn scenarios(&self, base: &Rig) -> Result<Vec<RigScenario>, InputError> {
        let nominal = self.nominal(base)?;
        let mut out = vec![RigScenario {
            name: "nominal".into(),
            rig: nominal,
            params: vec![],
        }];
        if let Some(fit) = self.fit() {
            out.extend(sigma_scenarios(fit, &nominal)?);
        }
        let what = if matches!(self, Uncertainty::Fit(_)) {
            "`robust`"
        } else {
            "`spread`"
        };
        out.extend(box_scenarios(&self.box_dims(&nominal)?, &nominal, what)?);
        Ok(out)
    }

    /// `n` rigs drawn from the uncertainty with a fixed seed: Gaussian in the working
    /// space for a fit, uniform in the box for a spread and for the parameters a fit does
    /// not determine, the nominal rig otherwise. Draws that violate a parameter's rule
    /// are redrawn (at most 100 times each).
    pub fn sample(&self, base: &Rig, n: usize, seed: u64) -> Result<Vec<Rig>, InputError> {
        let nominal = self.nominal(base)?;
        let factor = self.fit().map(|f| f.factor()).transpose()?;
        let mut dims = self.fit().map(interval_dims).unwrap_or_default();
        if let Uncertainty::FitSpread(_, s) = self {
            dims.extend(spread_dims(s, &nominal)?);
        }
        let mut rng = SplitMix64(seed);
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let mut tries = 0;
            loop {
                tries += 1;
                let drawn = match self {
                    Uncertainty::None => Ok(nominal),
                    Uncertainty::Spread(spread) => {
                        let mut rig = nominal;
                        let mut ok = Ok(());
                        for (pname, rel) in spread {
                            let v0 = nominal.get(pname).unwrap_or(0.0);
                            let v = v0 * (1.0 + rel * (2.0 * rng.uniform() - 1.0));
                            if let Err(e) = rig.set(pname, v) {
                                ok = Err(e);
                            }
                        }
                        ok.and_then(|_| rig.validate()).map(|_| rig)
                    }
                    Uncertainty::Fit(fit) | Uncertainty::FitSpread(fit, _) => {
                        let l = factor.as_ref().expect("factor of a fit");
                        let xi =
                            DVector::from_iterator(l.ncols(), (0..l.ncols()).map(|_| rng.normal()));
                        let theta = l * xi;
                        fit.rig_at(&nominal, &theta).and_then(|(mut rig, _)| {
                            for d in &dims {
                                rig.set(&d.name, d.draw(rng.uniform()))?;
                            }
                            rig.validate()?;
                            Ok(rig)
                        })
                    }
                };
                match drawn {
                    Ok(r) => {
                        out.push(r);
                        break;
                    }
                    Err(e) if tries >= 100 => return Err(e),
                    Err(_) => continue,
                }
            }
        }
        Ok(out)
    }

    /// Names of the uncertain parameters.
    pub fn names(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .fit()
            .map(|f| {
                f.params
                    .iter()
                    .map(|p| p.name.clone())
                    .chain(f.intervals.iter().map(|p| p.name.clone()))
                    .collect()
            })
            .unwrap_or_default();
        if let Uncertainty::Spread(s) | Uncertainty::FitSpread(_, s) = self {
            out.extend(
                s.iter()
                    .map(|(n, _)| n.clone())
                    .filter(|n| !out.contains(n))
                    .collect::<Vec<_>>(),
            );
        }
        out
    }

    /// What the designer made of the uncertainty (notes for the report).
    pub fn notes(&self) -> Vec<String> {
        self.fit().map(|f| f.notes.clone()).unwrap_or_default()
    }
}

pub use crate::random::SplitMix64;

#[cfg(test)]
mod tests {
    use super::*;

    const FIT: &str = r#"{"params": {"c_eta": {"value": 250.0, "stderr": 25.0, "ci95": [205, 305]},
        "s_nh": {"value": 4.0e-6, "stderr": 8.0e-8, "ci95": [3.84e-6, 4.16e-6]}},
        "correlation": {"names": ["c_eta", "s_nh"], "matrix": [[1, 0.5], [0.5, 1]]},
        "rmse_position_m": 1e-5, "converged": true}"#;

    #[test]
    fn spread_corners_and_names() {
        let u = Uncertainty::Spread(parse_spread("c_eta=0.15, s_nh=0.05").unwrap());
        let sc = u.scenarios(&Rig::reference()).unwrap();
        assert_eq!(sc.len(), 5);
        assert_eq!(sc[0].name, "nominal");
        assert!(
            sc.iter().any(|s| s.name == "c_eta-15% s_nh+5%"),
            "{:?}",
            sc.iter().map(|s| &s.name).collect::<Vec<_>>()
        );
        let lo = sc.iter().find(|s| s.name == "c_eta-15% s_nh-5%").unwrap();
        assert!(
            (lo.rig.c_eta - 255.0).abs() < 1e-9 && (lo.rig.s_nh - 3.93e-6 * 0.95).abs() < 1e-18
        );
    }

    #[test]
    fn no_uncertain_direction_means_nominal_only() {
        let u = Uncertainty::Spread(parse_spread("c_eta=0").unwrap());
        assert_eq!(u.scenarios(&Rig::reference()).unwrap().len(), 1);
        let f = FitCovariance::from_json_str(
            &FIT.replace("\"stderr\": 25.0", "\"stderr\": 0.0")
                .replace("\"stderr\": 8.0e-8", "\"stderr\": 0.0"),
        )
        .unwrap();
        assert_eq!(
            Uncertainty::Fit(f)
                .scenarios(&Rig::reference())
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn spread_errors_name_the_problem() {
        assert!(parse_spread("c_etta=0.1")
            .unwrap_err()
            .to_string()
            .contains("did you mean 'c_eta'"));
        assert!(parse_spread("c_eta=1.5")
            .unwrap_err()
            .to_string()
            .contains("zero or negative"));
        assert!(parse_spread("c_eta")
            .unwrap_err()
            .to_string()
            .contains("NAME=REL"));
        let u = Uncertainty::Spread(parse_spread("f_r=0.1").unwrap());
        assert!(u
            .scenarios(&Rig::reference())
            .unwrap_err()
            .to_string()
            .contains("nominal value is 0"));
    }

    #[test]
    fn fit_covariance_in_log_space() {
        let f = FitCovariance::from_json_str(FIT).unwrap();
        assert_eq!(f.params.len(), 2);
        let c = f.params.iter().find(|p| p.name == "c_eta").unwrap();
        assert!(c.log && (c.sigma - 0.1).abs() < 1e-12);
        let cov = f.covariance();
        assert!((cov[(0, 1)] - 0.5 * 0.1 * 0.02).abs() < 1e-12);
        let l = f.factor().unwrap();
        assert!((&l * l.transpose() - &cov).abs().max() < 1e-14);
        let u = Uncertainty::Fit(f);
        let nominal = u.nominal(&Rig::reference()).unwrap();
        assert_eq!(nominal.c_eta, 250.0);
        let sc = u.scenarios(&Rig::reference()).unwrap();
        assert_eq!(sc.len(), 5);
        // Monte-Carlo draws: log-mean and log-spread of c_eta close to the fit's.
        let draws = u.sample(&Rig::reference(), 4000, 7).unwrap();
        let logs: Vec<f64> = draws.iter().map(|r| (r.c_eta / 250.0).ln()).collect();
        let mean = logs.iter().sum::<f64>() / logs.len() as f64;
        let sd = (logs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / logs.len() as f64).sqrt();
        assert!(mean.abs() < 0.01 && (sd - 0.1).abs() < 0.01, "{mean} {sd}");
    }

    #[test]
    fn fit_errors_name_the_place() {
        let bad = FIT.replace(
            "\"c_eta\": {\"value\": 250.0, \"stderr\": 25.0,",
            "\"c_eta\": {\"value\": 250.0,",
        );
        // stderr falls back on ci95
        let f = FitCovariance::from_json_str(&bad).unwrap();
        assert!((f.params[0].sigma - (305.0f64 / 205.0).ln() / 3.92).abs() < 1e-12);
        let bad = FIT.replace("[[1, 0.5], [0.5, 1]]", "[[1, 0.5], [0.2, 1]]");
        assert!(FitCovariance::from_json_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("not symmetric"));
        let bad = FIT.replace("[[1, 0.5], [0.5, 1]]", "[[1, 1.5], [1.5, 1]]");
        assert!(FitCovariance::from_json_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("outside [-1, 1]"));
        let bad = FIT.replace(
            "\"names\": [\"c_eta\", \"s_nh\"]",
            "\"names\": [\"c_eta\", \"e_oil\"]",
        );
        assert!(FitCovariance::from_json_str(&bad)
            .unwrap_err()
            .to_string()
            .contains("'e_oil' is not among"));
        assert!(FitCovariance::from_json_str("{")
            .unwrap_err()
            .to_string()
            .contains("malformed JSON"));
    }

    #[test]
    fn an_undetermined_parameter_is_taken_over_its_interval() {
        // f_c at its physical limit 0 with an interval that reaches the bound there, and a
        // log-scaled v_h0 with a relative error above 1: neither is fatal.
        let text = r#"{"params": {"c_eta": {"value": 250.0, "stderr": 25.0, "ci95": [205, 305]},
            "f_c": {"value": 0.0, "stderr": 0.002, "ci95": [0, 0.004], "bounds": [0, 1000]},
            "v_h0": {"value": 4e-5, "stderr": 8e-5, "ci95": [1e-6, 1e-3], "bounds": [1e-6, 4e-4]}},
            "correlation": {"names": ["c_eta", "f_c", "v_h0"], "matrix": [[1, 0.3, 0.1], [0.3, 1, 0], [0.1, 0, 1]]}}"#;
        let f = FitCovariance::from_json_str(text).unwrap();
        assert_eq!(f.params.len(), 1);
        let names: Vec<_> = f.intervals.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["f_c", "v_h0"]);
        assert_eq!((f.intervals[0].lo, f.intervals[0].hi), (0.0, 0.004));
        assert_eq!((f.intervals[1].lo, f.intervals[1].hi), (1e-6, 4e-4));
        assert!(f
            .notes
            .iter()
            .any(|n| n.contains("does not determine 'v_h0'")));
        let u = Uncertainty::Fit(f);
        let sc = u.scenarios(&Rig::reference()).unwrap();
        // nominal, 2 sigma points of c_eta, 4 corners of the two intervals.
        assert_eq!(sc.len(), 7);
        assert!(sc
            .iter()
            .all(|s| s.rig.f_c >= 0.0 && s.rig.validate().is_ok()));
        assert!(sc.iter().any(|s| s.rig.v_h0 == 4e-4) && sc.iter().any(|s| s.rig.v_h0 == 1e-6));
        for r in u.sample(&Rig::reference(), 200, 3).unwrap() {
            assert!((0.0..=0.004).contains(&r.f_c) && (1e-6..=4e-4).contains(&r.v_h0));
        }
    }

    #[test]
    fn a_spread_of_effects_on_top_of_a_fit() {
        let mut rig = Rig::reference();
        rig.spool_wn = 220.0;
        rig.air_fraction = 0.0015;
        let f = FitCovariance::from_json_str(FIT).unwrap();
        let u = Uncertainty::FitSpread(f, parse_spread("spool_wn=0.2,air_fraction=1").unwrap());
        let sc = u.scenarios(&rig).unwrap();
        // nominal, 4 sigma corners, 4 spread corners around the fitted values.
        assert_eq!(sc.len(), 9);
        let corner = sc
            .iter()
            .find(|s| s.name == "spool_wn-20% air_fraction+100%")
            .unwrap();
        assert!(
            (corner.rig.spool_wn - 176.0).abs() < 1e-9
                && (corner.rig.air_fraction - 0.003).abs() < 1e-15
        );
        assert_eq!(corner.rig.c_eta, 250.0);
        assert!(sc.iter().any(|s| s.rig.air_fraction == 0.0));
        assert_eq!(u.kind(), "fit+spread");
    }
}
