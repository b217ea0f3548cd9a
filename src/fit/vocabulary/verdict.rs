//! What a fit's numbers mean, as values a program can act on: structured [`Warning`]s
//! (kind, parameter, trace, channel, the number behind it, and the text a person reads),
//! the [`Verdict`] of a fit or a trace, the [`Gate`]s of `--fail-on`, and the [`Hint`]s
//! a warning gives (each names a setting the user can change).
//!
//! A verdict is derived from the warnings' kinds only, never from their text, through one
//! table ([`WarningKind::verdict`]), so the report, summary.csv, FIT.json, the exit
//! status, `design --robust`'s gate and the Python package agree by construction.

use std::fmt;

/// RMSE / noise ratio of a channel above which the model does not explain a trace: the
/// residuals are far above the measurement noise, so no values of the free parameters
/// reproduce it (an unmodelled effect, wrong units, a wrong valve sign, ...).
pub const MISMATCH_RATIO: f64 = 3.0;

/// Residual variance (in units of the noise variance) above which the fit warns that the
/// model does not explain the data. A right model gives 1 within the accuracy of the
/// noise estimates: each robust σ is good to about 3% (2000 samples), so the variance
/// pooled over a fit's channels to about 1.5%.
pub const MISFIT_VARIANCE: f64 = 1.1;

/// RMSE floor of a channel, SI (1 µm for the position, 100 Pa for a pressure): below it
/// no sensor resolves, so a perfect fit of noise-free data is not a mismatch.
pub fn mismatch_floor(channel: &str) -> f64 {
    if channel == crate::trace::Channel::Position.name() {
        1e-6
    } else {
        100.0
    }
}

/// Whether a channel's residuals are a mismatch: RMSE above [`MISMATCH_RATIO`] times the
/// larger of its noise level and [`mismatch_floor`].
pub fn is_mismatch(channel: &str, rmse: f64, noise: Option<f64>) -> bool {
    rmse > MISMATCH_RATIO * noise.unwrap_or(0.0).max(mismatch_floor(channel))
}

/// What a warning is about. Which [`Verdict`] each kind implies is the table of
/// [`WarningKind::verdict`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WarningKind {
    /// A trace the model does not explain (RMSE ≫ noise, see [`is_mismatch`]).
    Mismatch,
    /// A channel of a trace fitted above its noise level, but not far above.
    ChannelMisfit,
    /// Residual variance above the noise level over the whole fit.
    Misfit,
    /// A parameter on a bound of its search box.
    Bound,
    /// A parameter at a limit of its physical domain (a friction of zero, no air): the
    /// rig shows none of the effect, and the interval is one-sided there. Not a flaw.
    Limit,
    /// A parameter the data do not determine (no finite or a very wide interval, a
    /// singular Jacobian, no degrees of freedom).
    Undetermined,
    /// Two parameters strongly correlated.
    Correlated,
    /// An ill-conditioned problem.
    IllConditioned,
    /// The solver did not converge.
    NotConverged,
    /// Residuals that are not white; intervals widened.
    Coloured,
    /// A linearised interval replaced by the likelihood one.
    Interval,
    /// Several minima, or start points that failed.
    Multistart,
    /// A start value moved into its bounds.
    Start,
    /// A profile that does not close.
    Profile,
    /// A note of the structure selection.
    Selection,
    /// A fixed parameter the data say should be freed.
    Fixed,
    /// A finding of the checks before a fit that can be legitimate (a throttle that
    /// never opens, a constant channel).
    Plausibility,
    /// A fit that failed.
    Failed,
    /// A rig whose value stands out among the rigs of a batch.
    Outlier,
    /// What the other traces say without the one that carries a misfit (a refit).
    WithoutTrace,
    /// How a trace's logged supply was read (replayed or left for the modelled supply),
    /// chosen by likelihood.
    Supply,
    /// Anything else (and the plain strings of older records).
    #[serde(other)]
    Other,
}

/// A change of settings a warning advises. Its text names the setting in backquotes
/// (`` `bounds` ``), as the library names every setting; a front end says it as its flag
/// or keyword, and the command line's arguments that carry a hint out are the CLI's (its
/// test walks [`Hint::EXAMPLES`] through the parsers of `fit` and `calibrate`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "do", rename_all = "kebab-case")]
pub enum Hint {
    /// Widen the bounds of a parameter: `bounds` NAME=LO:HI.
    WidenBounds {
        /// The parameter.
        parameter: String,
    },
    /// Free a fixed parameter: add it to `free`.
    Free {
        /// The parameter.
        parameter: String,
    },
}

impl Hint {
    /// One of each hint, for the test that every hint parses on the commands printing it.
    pub const EXAMPLES: &'static [fn() -> Hint] = &[
        || Hint::WidenBounds {
            parameter: "f_c".into(),
        },
        || Hint::Free {
            parameter: "v_p0".into(),
        },
    ];

    /// The setting the hint changes (a field of the fit settings).
    pub fn setting(&self) -> &'static str {
        match self {
            Hint::WidenBounds { .. } => "bounds",
            Hint::Free { .. } => "free",
        }
    }

    /// The parameter the hint is about.
    pub fn parameter(&self) -> &str {
        match self {
            Hint::WidenBounds { parameter } | Hint::Free { parameter } => parameter,
        }
    }
}

impl fmt::Display for Hint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Hint::WidenBounds { parameter } => write!(f, "widen `bounds` {parameter}"),
            Hint::Free { parameter } => write!(f, "free it (add {parameter} to `free`)"),
        }
    }
}

/// A warning about a fit: what it is about, where, and the text a person reads
/// ([`fmt::Display`]). Stored in FIT.json and the batch records as an object
/// `{kind, parameter?, trace?, channel?, value?, hint?, text}`; a plain string (older
/// records) reads as kind `other`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Warning {
    /// What it is about.
    pub kind: WarningKind,
    /// The parameter concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parameter: Option<String>,
    /// The trace concerned (its source, as in the per-trace records).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trace: Option<String>,
    /// The channel concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    /// The number behind it (the ratio, the value on the bound, the correlation, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// What to do about it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hint: Option<Hint>,
    /// The words.
    pub text: String,
}

impl Warning {
    /// A warning of `kind` with `text` and nothing else named.
    pub fn new(kind: WarningKind, text: impl Into<String>) -> Warning {
        Warning {
            kind,
            parameter: None,
            trace: None,
            channel: None,
            value: None,
            hint: None,
            text: text.into(),
        }
    }

    /// The same, about `parameter`.
    pub fn parameter(mut self, parameter: impl Into<String>) -> Warning {
        self.parameter = Some(parameter.into());
        self
    }

    /// The same, about `trace`.
    pub fn trace(mut self, trace: impl Into<String>) -> Warning {
        self.trace = Some(trace.into());
        self
    }

    /// The same, about `channel`.
    pub fn channel(mut self, channel: impl Into<String>) -> Warning {
        self.channel = Some(channel.into());
        self
    }

    /// The same, with its number (kept only when finite: JSON has no infinity).
    pub fn value(mut self, value: f64) -> Warning {
        self.value = value.is_finite().then_some(value);
        self
    }

    /// The same, with a hint.
    pub fn hint(mut self, hint: Hint) -> Warning {
        self.hint = Some(hint);
        self
    }

    /// Whether the text contains `pat` (for tests and quick filters by people).
    pub fn contains(&self, pat: &str) -> bool {
        self.text.contains(pat)
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl<'de> serde::Deserialize<'de> for Warning {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Warning, D::Error> {
        #[derive(serde::Deserialize)]
        struct Record {
            #[serde(default = "other")]
            kind: WarningKind,
            #[serde(default)]
            parameter: Option<String>,
            #[serde(default)]
            trace: Option<String>,
            #[serde(default)]
            channel: Option<String>,
            #[serde(default)]
            value: Option<f64>,
            #[serde(default)]
            hint: Option<Hint>,
            #[serde(default)]
            text: String,
        }
        fn other() -> WarningKind {
            WarningKind::Other
        }
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Stored {
            Text(String),
            Record(Record),
        }
        Ok(match Stored::deserialize(d)? {
            Stored::Text(t) => Warning::new(WarningKind::Other, t),
            Stored::Record(r) => Warning {
                kind: r.kind,
                parameter: r.parameter,
                trace: r.trace,
                channel: r.channel,
                value: r.value,
                hint: r.hint,
                text: r.text,
            },
        })
    }
}

/// The verdict on a fit, a rig or a trace, worst first in [`Verdict::ALL`]'s reverse.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Fitted, converged, explained to the noise, every parameter determined inside its
    /// bounds.
    Ok,
    /// Fitted and converged, but a parameter sits on a bound or is not determined, or the
    /// residuals are above the noise or not white, or a fixed parameter should be freed
    /// ([`WarningKind::verdict`]).
    FittedWithWarnings,
    /// Fitted and converged, but the model does not explain the data (RMSE ≫ noise): the
    /// values are a best fit of the wrong model.
    Mismatch,
    /// The solver did not converge: do not trust the values.
    #[serde(alias = "not_converged")]
    NotConverged,
    /// No fit: the traces could not be used or the fit failed.
    #[serde(alias = "error")]
    Failed,
}

impl WarningKind {
    /// Every kind, in the order of the type (for front ends that list them, such as the
    /// Python package's `WarningKind` enum). The test below checks it against the
    /// exhaustive table of [`WarningKind::verdict`].
    pub const ALL: [WarningKind; 22] = [
        WarningKind::Mismatch,
        WarningKind::ChannelMisfit,
        WarningKind::Misfit,
        WarningKind::Bound,
        WarningKind::Limit,
        WarningKind::Undetermined,
        WarningKind::Correlated,
        WarningKind::IllConditioned,
        WarningKind::NotConverged,
        WarningKind::Coloured,
        WarningKind::Interval,
        WarningKind::Multistart,
        WarningKind::Start,
        WarningKind::Profile,
        WarningKind::Selection,
        WarningKind::Fixed,
        WarningKind::Plausibility,
        WarningKind::Failed,
        WarningKind::Outlier,
        WarningKind::WithoutTrace,
        WarningKind::Supply,
        WarningKind::Other,
    ];

    /// The word FIT.json stores for this kind (`channel-misfit`, ...).
    pub fn word(self) -> &'static str {
        use WarningKind as K;
        match self {
            K::Mismatch => "mismatch",
            K::ChannelMisfit => "channel-misfit",
            K::Misfit => "misfit",
            K::Bound => "bound",
            K::Limit => "limit",
            K::Undetermined => "undetermined",
            K::Correlated => "correlated",
            K::IllConditioned => "ill-conditioned",
            K::NotConverged => "not-converged",
            K::Coloured => "coloured",
            K::Interval => "interval",
            K::Multistart => "multistart",
            K::Start => "start",
            K::Profile => "profile",
            K::Selection => "selection",
            K::Fixed => "fixed",
            K::Plausibility => "plausibility",
            K::Failed => "failed",
            K::Outlier => "outlier",
            K::WithoutTrace => "without-trace",
            K::Supply => "supply",
            K::Other => "other",
        }
    }

    /// The verdict a warning of this kind implies on its own: the one table every front
    /// end reads (see [`Verdict::of`]).
    ///
    /// - `failed`, `not-converged`, `mismatch`: the values are not the rig's.
    /// - `fitted-with-warnings`: the values are a fit of the data, but something in them
    ///   is not sound: a parameter on a bound of the search or not determined, residuals
    ///   above the noise over the whole fit (`misfit`, residual variance above 1.1), or
    ///   a fixed parameter the data contradict (`fixed`, the score test).
    /// - everything else informs and leaves the verdict `ok`: correlations, intervals
    ///   that follow the likelihood, notes of the selection, of the start or of the checks
    ///   before the fit, a parameter at its physical limit, and one channel of one trace a
    ///   little above its noise (`channel-misfit`, below the 3× of a mismatch: with a few
    ///   dozen channels one of them lies there by chance; the fit's residual variance
    ///   says whether the misfit matters as a whole), and residuals that are not white
    ///   (`coloured`: the intervals are then the coloured-residual ones, wider where they
    ///   must be, so the numbers stay honest; a few non-white channels of a short trace
    ///   are common on a right model).
    pub fn verdict(self) -> Verdict {
        use WarningKind as K;
        match self {
            K::Failed => Verdict::Failed,
            K::NotConverged => Verdict::NotConverged,
            K::Mismatch => Verdict::Mismatch,
            K::Bound | K::Undetermined | K::Misfit | K::Fixed => Verdict::FittedWithWarnings,
            K::ChannelMisfit
            | K::Coloured
            | K::Limit
            | K::Correlated
            | K::IllConditioned
            | K::Interval
            | K::Multistart
            | K::Start
            | K::Profile
            | K::Selection
            | K::Plausibility
            | K::Outlier
            | K::WithoutTrace
            | K::Supply
            | K::Other => Verdict::Ok,
        }
    }
}

impl Verdict {
    /// Every verdict, best first.
    pub const ALL: [Verdict; 5] = [
        Verdict::Ok,
        Verdict::FittedWithWarnings,
        Verdict::Mismatch,
        Verdict::NotConverged,
        Verdict::Failed,
    ];

    /// The word in the report, summary.csv and FIT.json.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::FittedWithWarnings => "fitted-with-warnings",
            Verdict::Mismatch => "mismatch",
            Verdict::NotConverged => "not-converged",
            Verdict::Failed => "failed",
        }
    }

    /// The verdict of a fit that ran (converged or not) with these warnings: the worst
    /// of what its warnings' kinds imply ([`WarningKind::verdict`]).
    pub fn of(converged: bool, warnings: &[Warning]) -> Verdict {
        let worst = warnings
            .iter()
            .map(|w| w.kind.verdict())
            .max()
            .unwrap_or(Verdict::Ok);
        if converged {
            worst
        } else {
            worst.max(Verdict::NotConverged)
        }
    }

    /// The warnings that make a fit's verdict what it is (those whose kind implies more
    /// than `ok`), for a message that says why.
    pub fn reasons(warnings: &[Warning]) -> impl Iterator<Item = &Warning> {
        warnings.iter().filter(|w| w.kind.verdict() > Verdict::Ok)
    }

    /// Whether a design may rest on a fit of this verdict without being forced: `ok`, and
    /// `fitted-with-warnings` (the design then says so first and treats the warned
    /// parameters as uncertain over their intervals). A mismatch, a fit that did not
    /// converge and a failed one describe no rig.
    pub fn designable(self) -> bool {
        self <= Verdict::FittedWithWarnings
    }
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// What makes `--fail-on` exit with status 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Gate {
    /// A trace or rig the model does not explain.
    Mismatch,
    /// A parameter on a bound.
    Bound,
    /// A parameter the data do not determine.
    Undetermined,
    /// A fit that did not converge.
    NotConverged,
    /// A rig off its fleet's population (`calibrate --population`, docs/fleet.md): no
    /// single fit trips it; the population step does.
    Outlier,
}

impl Gate {
    /// Every gate, in the order of the help text.
    pub const ALL: [Gate; 5] = [
        Gate::Mismatch,
        Gate::Bound,
        Gate::Undetermined,
        Gate::NotConverged,
        Gate::Outlier,
    ];

    /// The default of `--fail-on` (fit and calibrate): mismatch and not-converged.
    pub const DEFAULT: [Gate; 2] = [Gate::Mismatch, Gate::NotConverged];

    /// The name in `--fail-on`.
    pub fn name(self) -> &'static str {
        match self {
            Gate::Mismatch => "mismatch",
            Gate::Bound => "bound",
            Gate::Undetermined => "undetermined",
            Gate::NotConverged => "not-converged",
            Gate::Outlier => "outlier",
        }
    }

    /// The gate of a name.
    pub fn from_name(name: &str) -> Option<Gate> {
        Gate::ALL.into_iter().find(|g| g.name() == name.trim())
    }

    /// Whether a fit with this convergence and these warnings trips the gate.
    pub fn trips(self, converged: bool, warnings: &[Warning]) -> bool {
        let has = |k: WarningKind| warnings.iter().any(|w| w.kind == k);
        match self {
            Gate::Mismatch => has(WarningKind::Mismatch),
            Gate::Bound => has(WarningKind::Bound),
            Gate::Undetermined => has(WarningKind::Undetermined),
            Gate::NotConverged => !converged || has(WarningKind::NotConverged),
            Gate::Outlier => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_is_listed_once_under_the_word_fit_json_stores() {
        let mut words = std::collections::BTreeSet::new();
        for k in WarningKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.word(), "{k:?}");
            let back: WarningKind = serde_json::from_value(k.word().into()).unwrap();
            assert_eq!(back, k);
            assert!(words.insert(k.word()), "{k:?} listed twice");
        }
        // A new kind must be listed: this match has no wildcard, so adding a variant
        // stops it compiling until the variant has a place here, and the place must be
        // in `ALL`.
        fn place(k: WarningKind) -> usize {
            use WarningKind as K;
            match k {
                K::Mismatch => 0,
                K::ChannelMisfit => 1,
                K::Misfit => 2,
                K::Bound => 3,
                K::Limit => 4,
                K::Undetermined => 5,
                K::Correlated => 6,
                K::IllConditioned => 7,
                K::NotConverged => 8,
                K::Coloured => 9,
                K::Interval => 10,
                K::Multistart => 11,
                K::Start => 12,
                K::Profile => 13,
                K::Selection => 14,
                K::Fixed => 15,
                K::Plausibility => 16,
                K::Failed => 17,
                K::Outlier => 18,
                K::WithoutTrace => 19,
                K::Supply => 20,
                K::Other => 21,
            }
        }
        let mut listed: Vec<usize> = WarningKind::ALL.iter().map(|&k| place(k)).collect();
        listed.sort_unstable();
        assert_eq!(listed, (0..=21).collect::<Vec<_>>());
    }

    #[test]
    fn verdicts_follow_the_kinds_not_the_words() {
        let w = |k| vec![Warning::new(k, "anything at all")];
        assert_eq!(Verdict::of(true, &[]), Verdict::Ok);
        assert_eq!(Verdict::of(true, &w(WarningKind::Correlated)), Verdict::Ok);
        assert_eq!(
            Verdict::of(true, &w(WarningKind::Bound)),
            Verdict::FittedWithWarnings
        );
        assert_eq!(
            Verdict::of(true, &w(WarningKind::Mismatch)),
            Verdict::Mismatch
        );
        assert_eq!(
            Verdict::of(false, &w(WarningKind::Mismatch)),
            Verdict::NotConverged
        );
        assert_eq!(
            Verdict::of(true, &w(WarningKind::ChannelMisfit)),
            Verdict::Ok
        );
        assert_eq!(Verdict::of(true, &w(WarningKind::Coloured)), Verdict::Ok);
        for k in [
            WarningKind::Misfit,
            WarningKind::Fixed,
            WarningKind::Undetermined,
        ] {
            assert_eq!(
                Verdict::of(true, &w(k)),
                Verdict::FittedWithWarnings,
                "{k:?}"
            );
        }
        assert_eq!(Verdict::of(true, &w(WarningKind::Limit)), Verdict::Ok);
        let mixed = [
            Warning::new(WarningKind::Bound, "b"),
            Warning::new(WarningKind::Mismatch, "m"),
            Warning::new(WarningKind::Correlated, "c"),
        ];
        assert_eq!(Verdict::of(true, &mixed), Verdict::Mismatch);
        let why: Vec<_> = Verdict::reasons(&mixed).map(|w| w.text.as_str()).collect();
        assert_eq!(why, ["b", "m"]);
        assert!(Verdict::FittedWithWarnings.designable() && !Verdict::Mismatch.designable());
        assert!(Gate::Mismatch.trips(true, &w(WarningKind::Mismatch)));
        assert!(!Gate::Bound.trips(true, &w(WarningKind::Mismatch)));
        assert!(Gate::NotConverged.trips(false, &[]));
    }

    #[test]
    fn warnings_read_back_and_older_strings_load() {
        let w = Warning::new(WarningKind::Bound, "f_c sits at its lower bound")
            .parameter("f_c")
            .value(f64::INFINITY)
            .hint(Hint::WidenBounds {
                parameter: "f_c".into(),
            });
        let j = serde_json::to_string(&w).unwrap();
        assert!(!j.contains("value"), "{j}");
        assert_eq!(serde_json::from_str::<Warning>(&j).unwrap(), w);
        let old: Warning = serde_json::from_str("\"an old warning\"").unwrap();
        assert_eq!(
            (old.kind, old.to_string().as_str()),
            (WarningKind::Other, "an old warning")
        );
    }

    #[test]
    fn mismatch_needs_ratio_and_floor() {
        assert!(!is_mismatch("position", 2e-6, Some(1e-6)));
        assert!(!is_mismatch("position", 2e-7, Some(1e-9)));
        assert!(is_mismatch("position", 5e-5, Some(2e-6)));
        assert!(is_mismatch("p_h1", 5e3, Some(1e3)));
    }
}
