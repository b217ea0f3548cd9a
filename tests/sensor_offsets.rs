//! FIT.json records each pressure sensor's eliminated offset (docs/fit.md, FIT.json): on
//! exact-model traces with known constant offsets added per trace and channel, the
//! recorded `sensor_offset` (measured − model at the optimum) equals the added offset
//! within a few times its noise σ/√n; a fit told the sensors have no offset records none;
//! a FIT.json written before the field existed still reads.

use crate::common;

use common::{free4, traces, truth};
use pneuhyd::fit::{self, FitSettings};
use pneuhyd::params::Rig;
use pneuhyd::trace::Channel;

const PRESSURES: [Channel; 4] = [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2];

/// The offset added to channel `j` of trace `k`: −6 … +6 kPa, different per trace and
/// channel, so a mix-up of traces or channels cannot pass.
fn known_offset(k: usize, j: usize) -> f64 {
    3000.0 * (((k * 4 + j) % 5) as f64 - 2.0) + 250.0 * j as f64
}

/// The traces of `common::traces` with `known_offset` added to every pressure sample.
fn traces_with_offsets() -> Vec<pneuhyd::trace::Trace> {
    let mut tr = traces(&truth(), 1);
    for (k, t) in tr.iter_mut().enumerate() {
        for (j, c) in PRESSURES.into_iter().enumerate() {
            if let Some(Some(col)) = t.channel_slot_mut(c) {
                col.iter_mut()
                    .flatten()
                    .for_each(|p| *p += known_offset(k, j));
            }
        }
    }
    tr
}

/// Fits `free` from `start` and checks every recorded offset against the added one:
/// `|recorded − added| < 4σ/√n + extra` (σ the channel's noise level, n its samples).
/// Returns the largest deviation in units of σ/√n.
fn check(start: &Rig, free: &[String], extra: f64) -> f64 {
    let tr = traces_with_offsets();
    let s = FitSettings {
        free: free.to_vec(),
        ..Default::default()
    };
    let out = fit::fit(start, &tr, &s, None).unwrap();
    assert!(out.converged, "{}", out.reason);
    let (mut checked, mut worst) = (0, 0.0f64);
    for (k, (t, f)) in tr.iter().zip(&out.traces).enumerate() {
        for (j, c) in PRESSURES.into_iter().enumerate() {
            let n = (0..t.len()).filter(|&i| t.value(c, i).is_some()).count();
            if n == 0 {
                assert!(!f.sensor_offset.contains_key(c.name()), "{}", f.source);
                continue;
            }
            let est = f.sensor_offset[c.name()];
            let added = known_offset(k, j);
            let se = f.noise[c.name()] / (n as f64).sqrt();
            assert!(
                (est - added).abs() < 4.0 * se + extra,
                "{} {c}: recorded offset {est:.1} Pa, added {added:.1} Pa (σ/√n {se:.1} Pa, \
                 extra {extra} Pa)",
                f.source
            );
            worst = worst.max((est - added).abs() / se);
            checked += 1;
        }
    }
    assert!(checked >= 8, "only {checked} channels carried an offset");
    // The field is in FIT.json and survives a round trip; the text report lists it.
    let json = fit::to_json_string(&out).unwrap();
    assert!(json.contains("\"sensor_offset\""));
    let back = fit::json::parse_fit_json(&json).unwrap();
    assert_eq!(back.traces[0].sensor_offset, out.traces[0].sensor_offset);
    assert!(fit::report::text(&out, None).contains("offsets"));
    worst
}

/// At the true rig (only `c_eta` refitted, from its true value) the model's pressures are
/// the noise-free ones, so the recorded offset is the added one plus the mean of the
/// channel's noise: within 4σ/√n (about 180 Pa here), with nothing extra allowed.
#[test]
fn recorded_offsets_equal_the_added_ones_within_their_noise() {
    let worst = check(&truth(), &["c_eta".to_string()], 0.0);
    eprintln!("largest deviation {worst:.2} σ/√n");
}

/// Fitted from the reference rig with the four parameters free, the estimated parameters'
/// own error shifts the model's mean pressures a little (the offsets and the dead volumes
/// share the pressure level): seen up to 0.26 σ (520 Pa) on the hydraulic side, so 0.3 σ
/// (600 Pa) is allowed on top of 4σ/√n — still far below the 3 kPa steps between the
/// added offsets, so a sign error or a mix-up of traces or channels fails.
#[test]
fn recorded_offsets_follow_the_added_ones_after_a_full_fit() {
    check(&Rig::reference(), &free4(), 0.3 * common::SIGMA_P);
}

#[test]
fn no_offset_is_recorded_when_none_is_eliminated_and_old_files_still_read() {
    let truth = truth();
    let tr = traces(&truth, 2);
    let s = FitSettings {
        free: vec!["c_eta".into()],
        sensor_offsets: false,
        ..Default::default()
    };
    let out = fit::fit(&Rig::reference(), &tr[..1], &s, None).unwrap();
    assert!(out.traces.iter().all(|t| t.sensor_offset.is_empty()));
    // A per-trace entry as FIT.json had it before `sensor_offset`.
    let old = r#"{"params": {}, "traces": [{"source": "a.csv", "y0": 0.02, "n_samples": 10,
        "rmse": {"position": 1e-5}, "noise": {"position": 1e-5}, "y0_stderr": 1e-7}]}"#;
    let f = fit::json::parse_fit_json(old).unwrap();
    assert_eq!(f.traces[0].source, "a.csv");
    assert!(f.traces[0].sensor_offset.is_empty());
}

/// The report's trace table shows each trace's eliminated offsets as the group's FIT.json
/// records them (the committed `fits/`, which `calibrate_datasets::` checks is the main
/// job's output byte for byte): each recorded channel within half the largest standard
/// error σ/√n of the trace's offsets (to whose first digit the report rounds), and no other channel (the traces recorded without some pressure sensors show
/// only the others).
#[test]
fn the_report_lists_the_offsets_fit_json_records() {
    let fits = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let html = std::fs::read_to_string(fits.join("report.html")).unwrap();
    let mut rows = 0;
    for rig in ["A", "B", "C", "D"] {
        let path = fits.join("groups").join(rig).join("FIT.json");
        let out = fit::read_fit_json(&path).unwrap();
        for t in &out.traces {
            let start = format!("<tr><td><code>{}</code>", t.source);
            let row = html
                .split('\n')
                .find(|l| l.starts_with(&start))
                .unwrap_or_else(|| panic!("no report row for {}", t.source));
            for c in PRESSURES {
                assert_eq!(
                    row.contains(&format!("{c} ")),
                    t.sensor_offset.contains_key(c.name()),
                    "{}: {c} in {row}",
                    t.source
                );
            }
            // "p_h1 -1.64, p_h2 -1.33, p_p1 -0.14, p_p2 0.23 kPa", rounded to the decimal
            // place of the first digit of σ/√n.
            let n = t.n_samples as f64;
            let se = t
                .sensor_offset
                .keys()
                .map(|c| t.noise[c.as_str()] / n.sqrt())
                .fold(0.0, f64::max);
            for (c, v) in &t.sensor_offset {
                let at = row.find(&format!("{c} ")).unwrap();
                let number = row[at + c.len() + 1..].split([' ', ',']).next().unwrap();
                let shown: f64 = number.parse::<f64>().unwrap() * 1e3;
                assert!(
                    (shown - v).abs() <= 0.5 * se,
                    "{} {c}: report {shown} Pa, FIT.json {v} Pa (largest σ/√n {se:.1} Pa)",
                    t.source
                );
                assert!(se > 1.0, "{}: σ/√n {se}", t.source);
            }
            assert_eq!(row.contains(" kPa</td>"), !t.sensor_offset.is_empty());
            rows += usize::from(!t.sensor_offset.is_empty());
        }
    }
    assert!(
        rows >= 24,
        "only {rows} traces with offsets in the four rigs"
    );
}
