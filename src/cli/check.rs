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
    after_help = "With a design made with --hold, also per trace the lock, the time the load \
held ±tol after it and the creep rate it shows, against the design's; a trace that leaves \
the band before the hold is over counts as a failure (exit 3).\n\n\
Exit status: 0 every trace stops within ±tol (and holds, with --hold); 3 some trace stops \
outside the band or leaves it before the hold is over (the rig has drifted from the \
design's plant: refit and redesign); 2 bad input \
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
    if let Some(h) = p.hold {
        say!(
            "hold: asked {} s after the lock; predicted creep {:+.1} µm/s, stop {:+.1} µm at the lock, {:+.1} µm {} s later",
            h.hold,
            um(h.creep_rate),
            um(h.lock_error),
            um(h.end_error),
            h.hold
        );
        say!("trace                                    lock s   at lock     held s      creep        holds");
        for a in &rows {
            if let Some(r) = a.hold {
                say!(
                    "{:<40} {:>7.4} {:>+8.1} µm {:>8.3}{} {:>+8.1} µm/s  {}",
                    a.source,
                    r.lock_time,
                    um(r.lock_error),
                    r.held,
                    if r.to_end { "+" } else { " " },
                    um(r.creep),
                    if r.holds {
                        "yes"
                    } else if r.to_end {
                        "SHORT"
                    } else {
                        "NO"
                    }
                );
            }
        }
    }
    let unheld = rows
        .iter()
        .filter(|a| a.hold.is_some_and(|h| !h.holds && !h.to_end))
        .count();
    let short = rows
        .iter()
        .filter(|a| a.hold.is_some_and(|h| !h.holds && h.to_end))
        .count();
    if short > 0 {
        super::warn(&format!(
            "pneuhyd: warning: {short} trace(s) end before the hold is over and cannot show it: record at least the run of DESIGN.toml (horizon + hold)"
        ));
    }
    if unheld > 0 {
        super::warn(&format!(
            "pneuhyd: warning: {unheld} trace(s) leave ±tol before the hold is over: the leak creeps faster than the design's plant; refit (`pneuhyd fit --select ...,leak`) and redesign"
        ));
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
    if unheld > 0 {
        return Ok(3);
    }
    Ok(0)
}
