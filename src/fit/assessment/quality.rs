//! How well a model run reproduces each trace: RMSE and noise level per channel, the
//! position RMSE over all traces, and a warning for each channel not fitted to its noise.
//! One computation for fitted traces and validation traces, so both report the same
//! statistic.

use crate::fit::evaluation::problem::{Setup, TraceData, Y0_UNIT};
use crate::fit::vocabulary::records::TraceFit;
use crate::fit::vocabulary::verdict::{self, Warning, WarningKind};
use crate::model::State;
use crate::trace::Channel;
use nalgebra::DVector;
use std::collections::BTreeMap;

/// RMSE of a channel, in units of its noise level, above which the fit warns about that
/// trace and channel.
pub const MISFIT_RMSE: f64 = 1.25;

/// RMSE of one channel of one trace.
pub(crate) struct ChannelStat {
    /// The channel.
    pub channel: Channel,
    /// RMSE of model − measured (sensor offset eliminated where it is), SI.
    pub rmse: f64,
    /// Noise level σ used as the channel's weight, SI.
    pub sigma: f64,
    /// Sum of squared raw residuals and their number (for pooled RMSEs).
    pub sum_sq: f64,
    /// Number of samples of the channel.
    pub n: usize,
    /// The channel's estimated sensor offset, measured − model averaged over its samples
    /// (SI), where the fit eliminates one ([`crate::fit::evaluation::problem::has_sensor_offset`]); `None`
    /// where the channel's residuals keep their mean.
    pub offset: Option<f64>,
}

/// The least-squares constant offset of `ch`'s sensor at model states `x`: the mean of
/// measured − model, the same constant [`crate::fit::evaluation::problem::ChannelData::raw_residuals`]
/// removes (with the opposite sign, since residuals there are model − measured).
fn sensor_offset(ch: &crate::fit::evaluation::problem::ChannelData, x: &[State]) -> Option<f64> {
    if !ch.offset_free || ch.idx.is_empty() {
        return None;
    }
    let sum: f64 = ch
        .idx
        .iter()
        .zip(&ch.meas)
        .map(|(&i, &m)| {
            m - crate::fit::evaluation::replay::channel_value(ch.channel, &x[i]).unwrap_or(f64::NAN)
        })
        .sum();
    Some(sum / ch.idx.len() as f64)
}

/// Per-channel statistics of trace `td` against model states `x` at its samples.
pub(crate) fn channel_stats(td: &TraceData, x: &[State]) -> Vec<ChannelStat> {
    td.channels
        .iter()
        .map(|ch| {
            let d = ch.raw_residuals(x);
            let sum_sq: f64 = d.iter().map(|v| v * v).sum();
            ChannelStat {
                channel: ch.channel,
                rmse: (sum_sq / ch.idx.len() as f64).sqrt(),
                sigma: ch.sigma,
                sum_sq,
                n: ch.idx.len(),
                offset: sensor_offset(ch, x),
            }
        })
        .collect()
}

/// The per-trace record of one trace from its channel statistics; `phase` is its fitted
/// command phase with its standard error (`None`: the phase its replay fixes, if any).
pub(crate) fn trace_fit(
    td: &TraceData,
    stats: &[ChannelStat],
    y0: f64,
    y0_stderr: f64,
    phase: Option<(f64, f64)>,
) -> TraceFit {
    let (command_phase, command_phase_stderr) =
        phase.unwrap_or((td.input.phase.unwrap_or(f64::NAN), f64::NAN));
    TraceFit {
        throttle_replay: td.input.replay.name().to_string(),
        command_jumps: td.input.jumps.len(),
        command_phase,
        command_phase_stderr,
        supply_replay: td.input.supply_replay.map_or("", read_as).to_string(),
        source: td.source.clone(),
        y0,
        n_samples: td.n_samples,
        rmse: stats
            .iter()
            .map(|s| (s.channel.name().to_string(), s.rmse))
            .collect::<BTreeMap<_, _>>(),
        noise: stats
            .iter()
            .map(|s| (s.channel.name().to_string(), s.sigma))
            .collect::<BTreeMap<_, _>>(),
        y0_stderr,
        sensor_offset: stats
            .iter()
            .filter_map(|s| Some((s.channel.name().to_string(), s.offset?)))
            .collect::<BTreeMap<_, _>>(),
        // The fit's assessment knows the shares (super::leverage); a validation has none.
        leverage: BTreeMap::new(),
    }
}

/// How a replay read a logged supply, as FIT.json records it: `auto` is replayed
/// ([`crate::fit::evaluation::replay::SupplyReplay`]), so it reads as `logged`.
fn read_as(s: crate::fit::evaluation::replay::SupplyReplay) -> &'static str {
    use crate::fit::evaluation::replay::SupplyReplay as S;
    match s {
        S::Auto | S::Logged => S::Logged.name(),
        S::Modelled => S::Modelled.name(),
    }
}

/// Quality of a fit over its traces.
pub(crate) struct Quality {
    /// One record per trace, in trace order.
    pub traces: Vec<TraceFit>,
    /// RMSE of the position over all traces, m (NaN without a position channel).
    pub rmse_position_m: f64,
    /// A warning for every channel whose RMSE exceeds [`MISFIT_RMSE`] times its noise.
    pub warnings: Vec<Warning>,
}

/// Quality of the fitted traces of `setup` at θ `theta`, from the model `states` of each
/// trace; `stderr` are the θ standard errors (the `y0` ones follow the free parameters).
pub(crate) fn trace_fits(
    setup: &Setup,
    states: &[Vec<State>],
    theta: &DVector<f64>,
    stderr: &DVector<f64>,
) -> Quality {
    let nf = setup.free.len();
    let mut traces = vec![];
    let mut warnings = vec![];
    let (mut pos_sq, mut pos_n) = (0.0, 0usize);
    for (k, td) in setup.traces.iter().enumerate() {
        let stats = channel_stats(td, &states[k]);
        // Where in the trace each misfit channel is worst, and what the run does there.
        let window = |c: Channel| {
            td.channels
                .iter()
                .find(|ch| ch.channel == c)
                .and_then(|ch| {
                    let d = ch.raw_residuals(&states[k]);
                    super::misfit::worst_window(td, &ch.idx, &d, ch.sigma)
                })
                .map_or(String::new(), |w| w.describe())
        };
        for s in &stats {
            if s.channel == Channel::Position {
                pos_sq += s.sum_sq;
                pos_n += s.n;
            }
            if s.rmse > MISFIT_RMSE * s.sigma {
                warnings.push(
                    Warning::new(
                        WarningKind::ChannelMisfit,
                        format!(
                            "{}: the {} residuals (RMSE {:.3e}) are {:.2} times its noise \
                             level ({:.3e}){}: this channel is not fitted to the noise",
                            td.source,
                            s.channel.name(),
                            s.rmse,
                            s.rmse / s.sigma,
                            s.sigma,
                            window(s.channel)
                        ),
                    )
                    .trace(td.source.clone())
                    .channel(s.channel.name())
                    .value(s.rmse / s.sigma),
                );
            }
        }
        let bad: Vec<String> = stats
            .iter()
            .filter(|s| verdict::is_mismatch(s.channel.name(), s.rmse, Some(s.sigma)))
            .map(|s| {
                format!(
                    "{} RMSE {:.3e} is {:.1}× its noise level {:.3e}{}",
                    s.channel.name(),
                    s.rmse,
                    s.rmse / s.sigma,
                    s.sigma,
                    window(s.channel)
                )
            })
            .collect();
        if !bad.is_empty() {
            warnings.push(
                Warning::new(
                    WarningKind::Mismatch,
                    format!(
                        "{}: the model does not explain this trace: {}; look for an \
                         unmodelled effect (fit --select), the units of the columns or the \
                         valve sign",
                        td.source,
                        bad.join(", ")
                    ),
                )
                .trace(td.source.clone()),
            );
        }
        traces.push(trace_fit(
            td,
            &stats,
            setup.y0_at(theta, k),
            stderr[nf + k] * Y0_UNIT,
            setup.phase_index(k).map(|i| (theta[i], stderr[i])),
        ));
    }
    Quality {
        traces,
        rmse_position_m: if pos_n > 0 {
            (pos_sq / pos_n as f64).sqrt()
        } else {
            f64::NAN
        },
        warnings,
    }
}
