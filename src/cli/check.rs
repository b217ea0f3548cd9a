//! `pneuhyd check`: traces recorded with a designed law against the design's prediction
//! ([`crate::design::check`]).

use crate::design::check::{achieved, Prediction, REST_WINDOW, SMOOTH};
use crate::error::{Error, InputError};
use crate::trace::ReadOptions;
use clap::Args;
use std::path::PathBuf;

/// Compare traces recorded on the rig running a designed law with the design.
#[derive(Args, Debug, Clone, PartialEq)]
#[command(
    long_about = "Compare traces recorded on the rig running a designed law (DESIGN.toml of \
`pneuhyd design`) with what the design predicted: per trace the stop error (mean position \
over the last 50 ms minus y_op), the settle time and the overshoot (on a 9-sample centred \
moving mean of the position, band ±tol), next to the design's nominal prediction, and whether \
the stop lies within ±tol. See docs/design.md.",
    after_help = "Exit status: 0 every trace stops within ±tol; 3 some trace stops outside \
the band (the rig has drifted from the design's plant: refit and redesign); 2 bad input \
(one line naming the file, line or key). See docs/exit-status.md."
)]
pub struct CheckArgs {
    /// DESIGN.toml written by `pneuhyd design` (its [design] table holds the target and
    /// the prediction).
    #[arg(value_name = "DESIGN.toml")]
    pub design: PathBuf,
    /// Traces recorded with the law (trace CSV, or any format `fit` reads by extension,
    /// docs/formats.md).
    #[arg(value_name = "TRACE", required = true)]
    pub traces: Vec<PathBuf>,
    #[command(flatten)]
    /// The traces' metadata given on the command line (as `fit`).
    pub meta: super::meta_flags::MetaArgs,
    /// Skip the plausibility checks of the traces (as `fit --no-checks`; docs/formats.md,
    /// "Checks before a fit").
    #[arg(long)]
    pub no_checks: bool,
    #[command(flatten)]
    /// The rig the traces were recorded on (its stroke bounds the position check).
    pub rig: super::RigArgs,
}

/// Runs `pneuhyd check`; returns the exit status (3: a stop outside the band).
pub fn run(args: CheckArgs) -> Result<i32, Error> {
    let p = Prediction::from_file(&args.design)?;
    let meta = args.meta.parse(&args.traces)?;
    let stroke = args.rig.load()?.stroke;
    let traces = super::meta_flags::read_traces(
        &args.traces,
        &ReadOptions::default(),
        &meta,
        !args.no_checks,
        stroke,
    )?;
    let rows = traces
        .iter()
        .map(|tr| achieved(tr, &p))
        .collect::<Result<Vec<_>, InputError>>()?;
    let um = |x: f64| x * 1e6;
    let s = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
    say!(
        "check: target y_op = {} m ± {:.1} µm; predicted stop error {:+.1} µm (worst scenario {:+.1} µm), settle time {} s, overshoot {:.1} µm",
        p.y_op,
        um(p.tol),
        um(p.final_error),
        um(p.worst_final_error),
        s(p.settle_time),
        um(p.overshoot)
    );
    say!("trace                                    stop error    vs pred.   settle s  overshoot  rest noise  in band");
    for a in &rows {
        say!(
            "{:<40} {:>+8.1} µm {:>+8.1} µm {:>10} {:>7.1} µm {:>8.2} µm  {}",
            a.source,
            um(a.stop_error),
            um(a.stop_error - p.final_error),
            s(a.settle_time),
            um(a.overshoot),
            um(a.rest_noise),
            if a.within { "yes" } else { "NO" }
        );
    }
    let outside = rows.iter().filter(|a| !a.within).count();
    say!(
        "check: {} of {} traces stop within ±tol (stop: mean of the last {} ms; settle and overshoot on a {SMOOTH}-sample moving mean)",
        rows.len() - outside,
        rows.len(),
        REST_WINDOW * 1e3
    );
    if outside > 0 {
        super::warn(&format!(
            "pneuhyd: warning: {outside} trace(s) stop outside ±tol: the rig no longer behaves like the design's plant; refit (`pneuhyd fit --select ...`) and redesign"
        ));
        return Ok(3);
    }
    Ok(0)
}
