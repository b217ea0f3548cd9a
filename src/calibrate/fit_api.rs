// STAND-IN until src/fit lands.
//
// This module re-declares the contract of the single-rig fitter (`pneuhyd::fit`) that is
// being written elsewhere, so that batch calibration can be built and tested now. At the
// merge the whole file becomes `pub use crate::fit::*;` — the calibrate code therefore uses
// these names only through `super::fit_api::`.
//
// What the stand-in does (deterministic, cheap, and clearly not a fit):
// - `fit` returns the start values (clamped into their bounds) with zero standard errors
//   and an identity correlation, replays every trace once with the start rig to report
//   real per-channel RMSEs, estimates the measurement noise from second differences, and
//   says in its warnings that it is a stand-in;
// - it reports `converged = false` for a group if any of its traces carries the metadata
//   line `# stand_in.converged = false` (the only way to exercise the non-convergence path
//   before the real fitter exists), and panics if one carries `# stand_in.panic = true`
//   (to exercise the batch's per-group panic containment);
// - `replay` is what the real one does: the recorded throttle as a piecewise-linear profile
//   from the trace's first sample, simulated with the default options.

use crate::error::{Error, InputError, SimError};
use crate::law::{merge_collinear, Law};
use crate::model::{PH1, PH2, PP1, PP2, Y};
use crate::params::Rig;
use crate::simulate::{simulate, SimOptions, SimResult, Start};
use crate::trace::{Channel, Trace};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Optimisation method.
pub enum Method {
    /// Bounded Levenberg–Marquardt.
    LevenbergMarquardt,
    /// Nelder–Mead simplex.
    NelderMead,
}

/// What to fit and how.
pub struct FitSettings {
    /// Names of the free parameters.
    pub free: Vec<String>,
    /// Bounds `(name, lo, hi)`.
    pub bounds: Vec<(String, f64, f64)>,
    /// Optimisation method.
    pub method: Method,
    /// Number of starts.
    pub multistart: usize,
    /// Relative tolerance.
    pub rtol: f64,
    /// Iteration limit.
    pub max_iters: usize,
    /// Parameters to profile.
    pub profile: Vec<String>,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            free: Vec::new(),
            bounds: Vec::new(),
            method: Method::LevenbergMarquardt,
            multistart: 1,
            rtol: 1e-6,
            max_iters: 100,
            profile: Vec::new(),
        }
    }
}

/// One fitted parameter.
#[derive(Serialize, Deserialize)]
pub struct ParamEstimate {
    /// Estimate, SI.
    pub value: f64,
    /// Standard error.
    pub stderr: f64,
    /// 95 % confidence interval.
    pub ci95: [f64; 2],
    /// SI unit.
    pub unit: String,
    /// Start value.
    pub start: f64,
    /// Whether the fit worked in log space.
    pub log_space: bool,
}

/// Correlation matrix of the free parameters.
#[derive(Serialize, Deserialize)]
pub struct Correlation {
    /// Parameter names, in matrix order.
    pub names: Vec<String>,
    /// Row-major matrix.
    pub matrix: Vec<Vec<f64>>,
}

/// Per-trace figures of a fit.
#[derive(Serialize, Deserialize)]
pub struct TraceFit {
    /// The trace's source.
    pub source: String,
    /// Initial position used, m.
    pub y0: f64,
    /// Number of samples.
    pub n_samples: usize,
    /// Channel name -> RMSE in SI.
    pub rmse: BTreeMap<String, f64>,
    /// Channel name -> estimated noise level in SI.
    pub noise: BTreeMap<String, f64>,
}

/// The result of a fit.
#[derive(Serialize, Deserialize)]
pub struct FitOutcome {
    /// Free parameters.
    pub params: BTreeMap<String, ParamEstimate>,
    /// Their correlation.
    pub correlation: Correlation,
    /// Pooled position RMSE, m.
    pub rmse_position_m: f64,
    /// Whether the optimiser converged.
    pub converged: bool,
    /// Why it stopped.
    pub reason: String,
    /// Fitted traces.
    pub traces: Vec<TraceFit>,
    /// Validation traces.
    pub validation: Vec<TraceFit>,
    /// Plain-words warnings.
    pub warnings: Vec<String>,
    /// Iterations.
    pub iterations: u64,
    /// Simulations run.
    pub simulations: u64,
    /// The settings used.
    pub settings: serde_json::Value,
    /// Fitter version.
    pub version: String,
    /// The full fitted rig.
    pub rig: BTreeMap<String, f64>,
}

/// The stand-in fit (see the head of this file): start values, real replay RMSEs.
pub fn fit(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    let mut params = BTreeMap::new();
    for name in &settings.free {
        let info = Rig::info(name)?;
        let mut v = rig.get(name).expect("name from table");
        for (_, lo, hi) in settings.bounds.iter().filter(|b| &b.0 == name) {
            v = v.clamp(*lo, *hi);
        }
        params.insert(
            name.clone(),
            ParamEstimate {
                value: v,
                stderr: 0.0,
                ci95: [v, v],
                unit: info.unit.to_string(),
                start: v,
                log_space: info.log_scale,
            },
        );
    }
    if traces.is_empty() {
        return Err(InputError::new("no traces to fit").into());
    }
    if traces
        .iter()
        .any(|t| t.meta("stand_in.panic") == Some("true"))
    {
        panic!("stand-in: panic requested by metadata 'stand_in.panic = true'");
    }
    if let Some(pb) = progress {
        pb.set_length(traces.len() as u64);
    }
    let mut fits = Vec::new();
    let (mut sse, mut count) = (0.0, 0usize);
    for tr in traces {
        let y0 = tr.meta_f64("y0")?.unwrap_or(tr.position[0]);
        let res = replay(rig, tr, y0)?;
        let mut rmse = BTreeMap::new();
        let mut noise = BTreeMap::new();
        for (c, k) in [
            (Channel::Position, Y),
            (Channel::PH1, PH1),
            (Channel::PH2, PH2),
            (Channel::PP1, PP1),
            (Channel::PP2, PP2),
        ] {
            if !tr.has(c) {
                continue;
            }
            let (mut s, mut n) = (0.0, 0usize);
            let mut meas = Vec::new();
            for (i, x) in res.samples.x.iter().enumerate() {
                if let Some(m) = tr.value(c, i) {
                    s += (m - x[k]).powi(2);
                    n += 1;
                    meas.push(m);
                }
            }
            if n == 0 {
                continue;
            }
            if c == Channel::Position {
                sse += s;
                count += n;
            }
            rmse.insert(c.name().to_string(), (s / n as f64).sqrt());
            noise.insert(c.name().to_string(), second_difference_noise(&meas));
        }
        fits.push(TraceFit {
            source: tr.source.clone(),
            y0,
            n_samples: tr.len(),
            rmse,
            noise,
        });
        if let Some(pb) = progress {
            pb.inc(1);
        }
    }
    let forced = traces
        .iter()
        .any(|t| t.meta("stand_in.converged") == Some("false"));
    let names: Vec<String> = settings.free.clone();
    let matrix = (0..names.len())
        .map(|i| {
            (0..names.len())
                .map(|j| if i == j { 1.0 } else { 0.0 })
                .collect()
        })
        .collect();
    let mut rig_map = BTreeMap::new();
    for p in crate::params::PARAMS {
        rig_map.insert(
            p.name.to_string(),
            rig.get(p.name).expect("name from table"),
        );
    }
    Ok(FitOutcome {
        params,
        correlation: Correlation { names, matrix },
        rmse_position_m: if count > 0 {
            (sse / count as f64).sqrt()
        } else {
            f64::NAN
        },
        converged: !forced,
        reason: if forced {
            "stand-in: non-convergence forced by metadata 'stand_in.converged = false'".into()
        } else {
            "stand-in: start values returned unchanged".into()
        },
        traces: fits,
        validation: Vec::new(),
        warnings: vec!["stand-in fitter: the values are the start values, not a fit".into()],
        iterations: 0,
        simulations: traces.len() as u64,
        settings: serde_json::json!({
            "free": settings.free,
            "multistart": settings.multistart,
            "rtol": settings.rtol,
            "max_iters": settings.max_iters,
        }),
        version: env!("CARGO_PKG_VERSION").to_string(),
        rig: rig_map,
    })
}

/// Noise level of a sampled signal from its second differences (exact for white noise
/// on a signal that is locally linear).
fn second_difference_noise(x: &[f64]) -> f64 {
    if x.len() < 3 {
        return f64::NAN;
    }
    let s: f64 = x
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum();
    (s / (6.0 * (x.len() - 2) as f64)).sqrt()
}

/// Simulates the trace's run under its recorded throttle, from its first sample.
pub fn replay(rig: &Rig, trace: &Trace, y0: f64) -> Result<SimResult, SimError> {
    let t0 = trace.time.first().copied().unwrap_or(0.0);
    let times: Vec<f64> = trace.time.iter().map(|t| t - t0).collect();
    let mut knots: Vec<(f64, f64)> = match trace.channel(Channel::Throttle) {
        Some(u) => times
            .iter()
            .zip(u)
            .filter_map(|(t, u)| u.map(|u| (*t, u)))
            .collect(),
        None => Vec::new(),
    };
    if knots.is_empty() {
        knots.push((0.0, 0.0));
    }
    let law = Law::Profile {
        knots: merge_collinear(&knots, 1e-12),
        stop: None,
    };
    let start = Start {
        y0,
        valve: trace.valve().unwrap_or(1),
    };
    simulate(rig, &law, start, &times, &SimOptions::default())
}

/// Writes FIT.json atomically.
pub fn write_fit_json(path: &Path, out: &FitOutcome) -> Result<(), InputError> {
    let mut text = serde_json::to_string_pretty(out)
        .map_err(|e| InputError::new(format!("{}: cannot encode: {e}", path.display())))?;
    text.push('\n');
    super::io::write_atomic(path, text.as_bytes())
}
