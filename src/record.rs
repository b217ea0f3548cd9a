//! Turning a simulation into a trace (docs/model.md): all eight SI channels, and metadata that
//! records the rig, the law, `y0` and `valve`, so a trace says how it was made.

use crate::law::Law;
use crate::model::{PH1, PH2, PP1, PP2, V, Y};
use crate::params::Rig;
use crate::simulate::{Chambers, SimResult, Start};
use crate::trace::Trace;

/// Metadata `(key, value)` pairs describing a law, flat and readable: `law` (the kind),
/// `law.knots` (a profile's knot count), the parameters as `law.NAME` and a sequence's
/// steps as `law.stepN.NAME`.
pub fn law_meta(law: &Law) -> Vec<(String, String)> {
    let mut m = vec![("law".to_string(), law.kind().to_string())];
    let mut push = |k: &str, v: f64| m.push((format!("law.{k}"), format!("{v}")));
    if let Law::Profile { knots, .. } = law {
        push("knots", knots.len() as f64);
    }
    for (k, v) in law.params() {
        push(k, v);
    }
    if let Law::Sequence { steps, .. } = law {
        for (i, s) in steps.iter().enumerate() {
            for (k, v) in s.params() {
                push(&format!("step{}.{k}", i + 1), v);
            }
        }
    }
    m
}

/// The trace of a simulation run, with its provenance in the metadata.
pub fn sim_trace(source: &str, rig: &Rig, law: &Law, start: Start, res: &SimResult) -> Trace {
    let s = &res.samples;
    let mut tr = Trace::new(source, s.t.clone(), s.x.iter().map(|x| x[Y]).collect());
    let col = |i: usize| Some(s.x.iter().map(|x| Some(x[i])).collect());
    tr.throttle = Some(s.u.iter().map(|&u| Some(u)).collect());
    tr.velocity = col(V);
    tr.p_h1 = col(PH1);
    tr.p_h2 = col(PH2);
    tr.p_p1 = col(PP1);
    tr.p_p2 = col(PP2);
    if rig.supply_droop > 0.0 {
        // A drooping supply: the supply at the valve as the model has it (at rest p_a, so
        // a refit reads the droop from it, docs/formats.md "How a fit reads the supply
        // pressure"); a stiff supply is p_a throughout and is not written.
        let model = crate::model::Model::new(*rig, start.valve);
        let fed = if model.valve > 0 { PP1 } else { PP2 };
        tr.p_s = Some(
            s.x.iter()
                .map(|x| Some(model.supply_at(x[fed]).0))
                .collect(),
        );
    }
    tr.set_meta(
        "generator",
        format!("pneuhyd {} simulate", env!("CARGO_PKG_VERSION")),
    );
    tr.set_meta("y0", format!("{}", start.y0));
    tr.set_meta("valve", format!("{}", start.valve));
    if start.chambers != Chambers::Settled {
        tr.set_meta("chambers", start.chambers.name());
    }
    for (k, v) in law_meta(law) {
        tr.set_meta(k, v);
    }
    if let Some(t) = res.t_stop {
        tr.set_meta("t_stop", format!("{t}"));
    }
    for (name, value) in rig.listed() {
        tr.set_meta(format!("rig.{name}"), format!("{value}"));
    }
    tr
}
