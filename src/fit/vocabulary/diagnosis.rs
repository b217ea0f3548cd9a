//! FIT.json's `diagnosis`: where a fit that does not explain its traces misses (the
//! trace, channel and phase of the motion with the largest structured residual) and the
//! effect closest to it. The records and their one line; the fit's selection stage
//! computes them (`crate::fit::selection::diagnose`).

/// A phase of the motion of a replayed run (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// The chambers swing to supply and exhaust against the locked load.
    ValveSwitch,
    /// The throttle open, the load speeding up (or slowing to a smaller opening).
    Acceleration,
    /// The throttle open at a steady speed.
    Creep,
    /// The command falling towards shut.
    Braking,
    /// The throttle shut: the oil column holds the load.
    Lock,
}

impl Phase {
    /// The phase's name as FIT.json and stdout spell it.
    pub fn name(self) -> &'static str {
        match self {
            Phase::ValveSwitch => "valve switch",
            Phase::Acceleration => "acceleration",
            Phase::Creep => "creep",
            Phase::Braking => "braking",
            Phase::Lock => "lock",
        }
    }
}

/// Where the largest structured residual of a fit sits (module doc).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Worst {
    /// The trace (its source).
    pub trace: String,
    /// The channel (`position`, `p_h1`, ...).
    pub channel: String,
    /// The phase of the motion.
    pub phase: Phase,
    /// Start and end of that phase's stretch with the most structure, s from the trace's
    /// first sample.
    pub t0: f64,
    /// End, s.
    pub t1: f64,
    /// The structure statistic there: 1 for white noise at the noise level.
    pub structure: f64,
}

/// A candidate effect's score test at the fit's optimum (see [`crate::fit::intervals::score`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Candidate {
    /// The effect's `--select` name.
    pub effect: String,
    /// Its score statistic (the predicted drop of `‖r‖²`).
    pub score: f64,
    /// Its 1 % critical value.
    pub crit: f64,
}

/// FIT.json `diagnosis`: where a fit that does not explain its traces misses, and the
/// effect closest to the miss.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Diagnosis {
    /// The largest structured residual.
    pub worst: Worst,
    /// Every effect of the table that is off, with its score, highest over its critical
    /// value first.
    pub candidates: Vec<Candidate>,
    /// The effect with the highest score above its critical value (`None`: none passes).
    pub closest: Option<String>,
}

impl Diagnosis {
    /// The one line stdout prints: where, and what to try (the setting in backquotes, as
    /// the library names settings: the command line says `--select`).
    pub fn line(&self) -> String {
        let w = &self.worst;
        let what = match (&self.closest, self.candidates.first()) {
            (Some(e), Some(c)) => format!(
                "; closest effect: {e} (score test {:.1}, 1 % critical {:.2}): try `select` {e} (docs/effects.md)",
                c.score, c.crit
            ),
            _ => "; no effect of the table scores above its critical value".to_string(),
        };
        format!(
            "diagnosis: the largest structured residual is {} {} in the {} phase ({:.3} s to {:.3} s, {:.1} times white noise's){what}",
            w.trace,
            w.channel,
            w.phase.name(),
            w.t0,
            w.t1,
            w.structure
        )
    }
}
