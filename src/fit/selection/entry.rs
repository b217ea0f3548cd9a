//! The fit's two entry points, each with the diagnosis of a fit that does not explain
//! its traces ([`super::diagnose`]): a single structure ([`fit`]) and the structure
//! selection ([`select()`]). They sit above both, because the diagnosis scores the
//! effects that are off with the selection's own screen. Both also choose how the traces
//! that log a supply pressure read it (`with_supply_choice`, by likelihood).

use super::{diagnose, select, single};
use crate::error::Error;
use crate::fit::evaluation::problem::Setup;
use crate::fit::evaluation::replay::{SupplyReplay, SUPPLY_REPLAY_KEY};
use crate::fit::output::outcome::FitOutcome;
use crate::fit::output::report::information_criteria;
use crate::fit::vocabulary::effects::Effect;
use crate::fit::vocabulary::settings::FitSettings;
use crate::fit::vocabulary::verdict::{Warning, WarningKind};
use crate::model::State;
use crate::params::Rig;
use crate::trace::Trace;
use nalgebra::DVector;

/// Identifies the free parameters of `rig` from `traces` (see [`single::fit_with`]),
/// with the diagnosis where the fit is flagged.
pub fn fit(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    with_supply_choice(traces, |traces| {
        single::fit_with(rig, traces, settings, progress, Some(&*diagnosis(traces)))
    })
}

/// The structure selection among `effects` (see [`select::select_with`]), its chosen
/// structure's fit with the diagnosis where that fit is flagged.
pub fn select(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    effects: &[Effect],
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    with_supply_choice(traces, |traces| {
        select::select_with(
            rig,
            traces,
            settings,
            effects,
            progress,
            // Called with the chosen structure's own settings (its effects freed), from
            // which the diagnosis scores the effects it left off.
            Some(&*diagnosis(traces)),
        )
    })
}

/// Runs `run` on `traces`, choosing first how the traces that log a supply pressure with
/// `# supply_replay = auto` (the default) read it: `run` goes once with those readings
/// replayed as the supply and once with them left for the rig's modelled supply, and the
/// outcome with the lower BIC is kept (the two have the same residuals, so this is their
/// likelihood with the structures' sizes counted; without a selection the sizes are equal
/// too), a converged one before one that did not converge. A `supply` warning names the traces, the choice and the BIC difference, and each
/// trace's record says `supply_replay`. Where either way fails, the other is kept; where
/// both fail, the replay's error is returned. Traces without the channel, or with a fixed
/// choice, run once as they are.
///
/// Why not always replay: the replay takes the reading as exact, so on a run whose supply
/// droops less than the sensor's noise it adds more error than it removes
/// ([`SupplyReplay`]).
fn with_supply_choice(
    traces: &[Trace],
    run: impl Fn(&[Trace]) -> Result<FitOutcome, Error>,
) -> Result<FitOutcome, Error> {
    let auto: Vec<usize> = (0..traces.len())
        .filter(|&k| matches!(SupplyReplay::of(&traces[k]), Ok(Some(SupplyReplay::Auto))))
        .collect();
    if auto.is_empty() {
        return run(traces);
    }
    let read = |how: SupplyReplay| -> Vec<Trace> {
        let mut t = traces.to_vec();
        for &k in &auto {
            t[k].set_meta(SUPPLY_REPLAY_KEY, how.name());
        }
        t
    };
    let logged = run(&read(SupplyReplay::Logged));
    let modelled = run(&read(SupplyReplay::Modelled));
    let (mut out, how, delta, why) = match (logged, modelled) {
        (Ok(l), Ok(m)) => {
            // `‖r‖² + k ln n`, as the report prints it and the selection compares it.
            let bic = |o: &FitOutcome| information_criteria(o).1;
            let delta = bic(&l) - bic(&m);
            // A converged fit against one that is not: the converged one, whatever its
            // BIC (a stopped search's cost is no likelihood of its model).
            let modelled_wins = match (l.converged, m.converged) {
                (true, false) => false,
                (false, true) => true,
                _ => delta > 0.0,
            };
            let why = if l.converged == m.converged {
                format!("its BIC is lower by {:.1}", delta.abs())
            } else {
                "the other way did not converge".to_string()
            };
            if modelled_wins {
                (m, SupplyReplay::Modelled, delta, why)
            } else {
                (l, SupplyReplay::Logged, -delta, why)
            }
        }
        (Ok(l), Err(e)) => (
            l,
            SupplyReplay::Logged,
            f64::NAN,
            format!("the fit on the modelled supply failed: {e}"),
        ),
        (Err(e), Ok(m)) => (
            m,
            SupplyReplay::Modelled,
            f64::NAN,
            format!("the fit with it replayed failed: {e}"),
        ),
        (Err(e), Err(_)) => return Err(e),
    };
    let names: Vec<&str> = auto.iter().map(|&k| &*traces[k].source).collect();
    let text = match how {
        SupplyReplay::Modelled => format!(
            "supply: the logged supply of {} is not replayed: the fit on the rig's modelled \
             supply explains the traces better ({why}; the metadata `supply_replay = logged` \
             replays it anyway; docs/effects.md, \"A measured supply\")",
            names.join(", ")
        ),
        _ => format!(
            "supply: the logged supply of {} is replayed as the supply: so the fit explains \
             the traces better than on the rig's modelled supply ({why})",
            names.join(", ")
        ),
    };
    let mut w = Warning::new(WarningKind::Supply, text).value(delta);
    if let [one] = names[..] {
        w = w.trace(one).channel(crate::trace::Channel::Supply.name());
    }
    out.warnings.push(w);
    Ok(out)
}

/// The diagnosis of a flagged fit of `traces` that both entry points hand down.
fn diagnosis(traces: &[Trace]) -> Box<single::Diagnose<'_>> {
    Box::new(
        move |setup: &Setup,
              states: &[Vec<State>],
              theta: &DVector<f64>,
              cost: f64,
              s: &FitSettings| {
            diagnose::diagnose(setup, states, theta, cost, traces, s)
        },
    )
}
