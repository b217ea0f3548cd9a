//! `pneuhyd fit TRACE.csv... --free NAME,NAME,... --out FIT.json` (SPEC §5).

use super::{CmdResult, RigArgs};
use crate::error::{Error, InputError};
use crate::fit::{self, FitSettings, Method};
use crate::trace::{read_trace, ColumnMap, ReadOptions, Trace};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum MethodArg {
    /// Bounded Levenberg–Marquardt least squares (fast, the default).
    Lm,
    /// Nelder–Mead simplex on the same cost (derivative-free, slower).
    NelderMead,
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Measured traces (CSV, SPEC §4), fitted jointly: one rig, each trace replayed from
    /// its recorded throttle_u and its own fitted initial position. Metadata read:
    /// `# valve` (1 or -1, default 1) and `# chambers` (settled, the default; reversed: the
    /// log starts at the valve switch; exhausted: both chambers start at p_0).
    #[arg(value_name = "TRACE.csv", required = true)]
    traces: Vec<PathBuf>,
    /// Parameters to identify, comma-separated names of SPEC §3 (e.g. c_eta,v_h0,e_oil).
    /// Strictly positive ones are fitted in log space.
    #[arg(
        long,
        value_name = "NAME,NAME,...",
        value_delimiter = ',',
        required = true
    )]
    free: Vec<String>,
    /// Output FIT.json (parameters with stderr and 95% intervals, correlation, RMSE per
    /// trace and channel, warnings, settings); written atomically, deterministic.
    #[arg(long, value_name = "FIT.json")]
    out: PathBuf,
    /// Bounds of a free parameter in its unit, e.g. `--bounds e_oil=1e8:5e9` (repeatable).
    /// Default: start/100 .. start*100 (log-space parameters), start ± 100·scale otherwise.
    #[arg(long, value_name = "NAME=LO:HI")]
    bounds: Vec<String>,
    /// Solver: Levenberg–Marquardt (lm) or Nelder–Mead; the uncertainty comes from the
    /// Jacobian at the optimum either way.
    #[arg(long, value_enum, default_value = "lm")]
    method: MethodArg,
    /// Number of start points: the given start plus N-1 Halton points in a box of a
    /// decade (or one scale) around it, within the bounds. Each gets a short probe run,
    /// the two best continue to convergence, the lowest cost is kept.
    #[arg(long, value_name = "N", default_value_t = 1)]
    multistart: usize,
    /// Seed of the multi-start points.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Trust the pressure sensors' absolute readings: do not eliminate an unknown
    /// constant offset per pressure channel and trace (by default each is eliminated,
    /// since real transducers read with offsets of the order of a kPa).
    #[arg(long)]
    absolute_pressures: bool,
    /// Traces to check the fitted rig on (not fitted; only their initial position is).
    #[arg(long, value_name = "TRACE.csv", num_args = 1..)]
    validate: Vec<PathBuf>,
    /// Write an SVG of measured vs model position and pressures, with residuals, per
    /// trace (written atomically).
    #[arg(long, value_name = "FIT.svg")]
    plot: Option<PathBuf>,
    /// Profile-likelihood 95% interval of a free parameter (repeatable): the others are
    /// refitted on a grid of its values. Stored under "profiles" in FIT.json.
    #[arg(long, value_name = "NAME")]
    profile: Vec<String>,
    /// Noise level of a channel in SI (position in m, pressures in Pa), e.g.
    /// `--noise position=1e-5` (repeatable); channels not given are estimated from each
    /// trace (robust second differences, floored at the quantisation step).
    #[arg(long, value_name = "CHANNEL=SIGMA")]
    noise: Vec<String>,
    /// Relative tolerance of the simulations during the search.
    #[arg(long, default_value_t = fit::DEFAULT_FIT_RTOL)]
    rtol: f64,
    /// Iteration limit of the solver (0: LM 200, Nelder–Mead 4000).
    #[arg(long, default_value_t = 0)]
    max_iters: usize,
    /// Column map for foreign exports: CHANNEL=COLUMN[:UNIT],... (see SPEC §4 units).
    #[arg(long, value_name = "MAP")]
    map: Option<String>,
    /// Choose the model structure: effects of a physical rig to consider on top of the
    /// --free base, comma-separated: air (air_fraction), spool (first-order, spool_tau),
    /// spool2 (second-order, spool_wn, spool_zeta; excludes spool), delay (sensor_delay),
    /// stribeck (f_s, v_st), leak (g_leak). Forward selection, candidates fitted in
    /// parallel; an effect is kept when it lowers the BIC and its likelihood ratio is
    /// significant at 1 %. The table (cost, residual variance, AICc, BIC, parameters) is
    /// printed and stored under "selection" in FIT.json; the chosen effects' parameters
    /// are fitted like the others. See docs/effects.md.
    #[arg(long, value_name = "EFFECT,...", value_delimiter = ',')]
    select: Vec<String>,
    #[command(flatten)]
    rig: RigArgs,
}

fn parse_bounds(s: &str) -> Result<(String, f64, f64), InputError> {
    let bad = || {
        InputError::new(format!(
            "--bounds '{s}': expected NAME=LO:HI, e.g. e_oil=1e8:5e9"
        ))
    };
    let (name, range) = s.split_once('=').ok_or_else(bad)?;
    let (lo, hi) = range.split_once(':').ok_or_else(bad)?;
    let num = |v: &str| -> Result<f64, InputError> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| !x.is_nan())
            .ok_or_else(|| {
                InputError::new(format!("--bounds '{s}': '{}' is not a number", v.trim()))
            })
    };
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo >= hi {
        return Err(InputError::new(format!(
            "--bounds '{s}': the lower bound {lo} must be below the upper bound {hi}"
        )));
    }
    Ok((name.trim().to_string(), lo, hi))
}

fn parse_noise(s: &str) -> Result<(String, f64), InputError> {
    let (name, v) = s.split_once('=').ok_or_else(|| {
        InputError::new(format!(
            "--noise '{s}': expected CHANNEL=SIGMA, e.g. position=1e-5"
        ))
    })?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| InputError::new(format!("--noise '{s}': '{}' is not a number", v.trim())))?;
    Ok((name.trim().to_string(), v))
}

fn read_all(paths: &[PathBuf], opts: &ReadOptions) -> Result<Vec<Trace>, InputError> {
    paths.iter().map(|p| read_trace(p, opts)).collect()
}

pub fn run(a: FitArgs) -> CmdResult {
    let t0 = Instant::now();
    let rig = a.rig.load()?;
    let settings = FitSettings {
        free: a.free.iter().map(|s| s.trim().to_string()).collect(),
        bounds: a
            .bounds
            .iter()
            .map(|s| parse_bounds(s))
            .collect::<Result<_, _>>()?,
        method: match a.method {
            MethodArg::Lm => Method::LevenbergMarquardt,
            MethodArg::NelderMead => Method::NelderMead,
        },
        multistart: a.multistart,
        rtol: a.rtol,
        max_iters: a.max_iters,
        profile: a.profile.clone(),
        noise: a
            .noise
            .iter()
            .map(|s| parse_noise(s))
            .collect::<Result<_, _>>()?,
        seed: a.seed,
        sensor_offsets: !a.absolute_pressures,
    };
    let read_opts = ReadOptions {
        p_0: rig.p_0,
        map: match &a.map {
            Some(m) => ColumnMap::parse(m).map_err(|e| e.context("--map"))?,
            None => ColumnMap::empty(),
        },
    };
    let effects = fit::select::parse_effects(&a.select)?;
    let traces = read_all(&a.traces, &read_opts)?;
    let validation = read_all(&a.validate, &read_opts)?;
    for tr in validation.iter() {
        fit::replay_law(tr)?;
    }
    let pb =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} fit: {pos} simulations, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    let result = if effects.is_empty() {
        fit::fit(&rig, &traces, &settings, Some(&pb))
    } else {
        fit::select::select(&rig, &traces, &settings, &effects, Some(&pb))
    };
    let mut out = match result {
        Ok(o) => o,
        Err(e) => {
            pb.finish_and_clear();
            return Err(e);
        }
    };
    if !validation.is_empty() {
        pb.set_message("validation");
        let fitted = fitted_rig(&rig, &out)?;
        out.validation = fit::validate_traces(&fitted, &validation, &settings)?;
    }
    pb.finish_and_clear();
    fit::write_fit_json(&a.out, &out)?;
    if let Some(p) = &a.plot {
        let fitted = fitted_rig(&rig, &out)?;
        let mut all = traces.clone();
        all.extend(validation.iter().cloned());
        let mut fits = out.traces.clone();
        fits.extend(out.validation.iter().cloned());
        fit::report::plot_fit(p, &fitted, &all, &fits)?;
    }
    print!("{}", fit::select::table(&out.selection));
    print!(
        "{}",
        fit::report::text(&out, Some(t0.elapsed().as_secs_f64()))
    );
    Ok(0)
}

fn fitted_rig(
    start: &crate::params::Rig,
    out: &fit::FitOutcome,
) -> Result<crate::params::Rig, Error> {
    let mut r = *start;
    for (k, v) in &out.rig {
        r.set(k, *v)?;
    }
    Ok(r)
}
