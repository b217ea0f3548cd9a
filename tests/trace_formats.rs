//! Trace files written by third-party tools (tests/data/formats/make_fixtures.py: NI TDMS
//! by `nptdms`, ASAM MDF4 by `asammdf`, MATLAB by `scipy.io.savemat`) load to the same
//! trace as their CSV twin, fit to the same parameters, and bad ones are refused with one
//! line naming the file and the channel.

use pneuhyd::fit::{self, FitSettings};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, Channel, ColumnMap, ReadOptions, Trace};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/formats")
        .join(name)
}

fn opts(map: &str) -> ReadOptions {
    ReadOptions {
        map: ColumnMap::parse(map).expect("valid map"),
        ..ReadOptions::default()
    }
}

/// Each fixture and the map a user would give for it.
const FIXTURES: [(&str, &str); 5] = [
    (
        "twin_waveform.tdms",
        "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar,\
         p_h2=Rig T/P_H2:bar,p_p1=Rig T/P_P1:bar,p_p2=Rig T/P_P2:bar",
    ),
    (
        "twin_timechannel.tdms",
        "time=Log/t,position=Log/y,throttle=Log/u,p_h1=Log/p_h1,p_h2=Log/p_h2,p_p1=Log/p_p1,p_p2=Log/p_p2",
    ),
    (
        "twin.mf4",
        "position=slow/pos,throttle=cmd,p_h1=P_H1,p_h2=P_H2,p_p1=P_P1,p_p2=P_P2",
    ),
    (
        "twin_struct.mat",
        "time=run/t,position=run/pos_mm:mm,throttle=run/u,p_h1=run/p_h1:bar,p_h2=run/p_h2:bar,\
         p_p1=run/p_p1:bar,p_p2=run/p_p2:bar",
    ),
    // The standard column names (docs/model.md, "Trace files") as variable names: no map needed.
    ("twin_flat.mat", ""),
];

fn twin() -> Trace {
    read_trace(&data("twin.csv"), &ReadOptions::default()).expect("the CSV twin reads")
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / a.abs().max(b.abs())
    }
}

/// The file's metadata without the reader's provenance (`source.*`), sorted.
fn file_meta(t: &Trace) -> Vec<(String, String)> {
    let mut m: Vec<(String, String)> = t
        .meta
        .iter()
        .filter(|(k, _)| !k.starts_with("source."))
        .cloned()
        .collect();
    m.sort();
    m
}

#[test]
fn every_fixture_loads_to_its_csv_twin() {
    let csv = twin();
    assert_eq!(csv.len(), 401);
    for (name, map) in FIXTURES {
        let t = read_trace(&data(name), &opts(map)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.len(), csv.len(), "{name}: samples");
        for i in 0..csv.len() {
            // Times: waveform timing computes k * 0.002 where the CSV parses "0.006".
            assert!(
                (t.time[i] - csv.time[i]).abs() <= 1e-15,
                "{name}: time[{i}] {} vs {}",
                t.time[i],
                csv.time[i]
            );
        }
        for c in Channel::ALL {
            if c == Channel::Time {
                continue;
            }
            assert_eq!(t.has(c), csv.has(c), "{name}: channel {c}");
            if !csv.has(c) {
                continue;
            }
            for i in 0..csv.len() {
                let (a, b) = (t.value(c, i), csv.value(c, i));
                let (Some(a), Some(b)) = (a, b) else {
                    panic!("{name}: {c}[{i}] {a:?} vs {b:?}");
                };
                // mm and bar scale by 1e-3 / 1e5 and back; MDF4's linear conversion of
                // integer counts: a few units of rounding at most.
                assert!(rel(a, b) <= 1e-14, "{name}: {c}[{i}] {a} vs {b}");
            }
        }
        // The metadata travels too (TDMS properties, MDF4 header properties, MAT
        // variables), so calibrate groups the file by its rig.
        let got = file_meta(&t);
        for kv in file_meta(&csv) {
            assert!(
                got.contains(&kv),
                "{name}: metadata {kv:?} missing from {got:?}"
            );
        }
        assert!(t.meta("source.format").is_some(), "{name}");
    }
}

#[test]
fn provenance_says_where_time_came_from_and_what_was_resampled() {
    let wf = read_trace(&data("twin_waveform.tdms"), &opts(FIXTURES[0].1)).unwrap();
    assert_eq!(wf.meta("source.format"), Some("tdms"));
    assert!(
        wf.meta("source.time").unwrap().contains("waveform timing"),
        "{:?}",
        wf.meta
    );
    assert_eq!(wf.meta("source.resampled"), None);
    let mf = read_trace(&data("twin.mf4"), &opts(FIXTURES[2].1)).unwrap();
    assert_eq!(mf.meta("source.time"), Some("master channel 'slow/time'"));
    let r = mf
        .meta("source.resampled")
        .expect("the pressures were resampled");
    for p in ["p_h1 ('fast/P_H1')", "p_p2 ('fast/P_P2')"] {
        assert!(r.contains(p), "{r}");
    }
    assert!(!r.contains("throttle"), "{r}");
}

#[test]
fn units_are_checked_against_the_files_own() {
    // The TDMS file says the position is in mm; a map that says m is refused.
    let e = read_trace(
        &data("twin_waveform.tdms"),
        &opts("position=Rig T/Position:m,throttle=Rig T/Command"),
    )
    .unwrap_err();
    assert_eq!(e.key(), Some("position"), "{e}");
    let m = e.to_string();
    assert!(
        m.contains("twin_waveform.tdms: channel 'position' ('Rig T/Position')"),
        "{m}"
    );
    assert!(m.contains("'mm'"), "{m}");
    // A pressure that the file gives in bar is read as bar without ':bar' in the map.
    let t = read_trace(
        &data("twin.mf4"),
        &opts("position=slow/pos,throttle=cmd,p_h1=P_H1"),
    )
    .unwrap();
    let csv = twin();
    assert!(
        rel(
            t.value(Channel::PH1, 7).unwrap(),
            csv.value(Channel::PH1, 7).unwrap()
        ) < 1e-14
    );
    // An ambiguous short name (both groups have a 'time' channel) asks for group/channel.
    let e = read_trace(&data("twin.mf4"), &opts("position=slow/pos,time=time")).unwrap_err();
    assert!(e.to_string().contains("name it as group/channel"), "{e}");
    assert_eq!(e.key(), Some("time"), "{e}");
}

/// The CSV twin that holds the values each fixture stores, in its units (mm, bar): the
/// SI twin.csv differs from a file in mm in the last bit of each sample, and a fit, which
/// stops at its tolerance, can then differ by a few 1e-9 (measured: 2.6e-9 in e_oil).
const FIT_TWINS: [&str; 5] = [
    "twin_mm_bar.csv",
    "twin.csv",
    "twin_mf4.csv",
    "twin_mm_bar.csv",
    "twin.csv",
];

/// Acceptance 1: equal fits, to 1e-9 relative, from every format and its CSV twin.
#[test]
fn every_fixture_fits_like_its_csv_twin() {
    let s = FitSettings {
        free: vec!["c_eta".into(), "e_oil".into()],
        ..Default::default()
    };
    let rig = Rig::reference();
    for ((name, map), twin) in FIXTURES.into_iter().zip(FIT_TWINS) {
        let csv = read_trace(&data(twin), &ReadOptions::default()).expect("the twin reads");
        let base = fit::fit(&rig, &[csv], &s, None).expect("the twin fits");
        assert!(base.converged, "{twin}: {}", base.reason);
        let t = read_trace(&data(name), &opts(map)).unwrap();
        let out = fit::fit(&rig, &[t], &s, None).expect("fits");
        assert!(out.converged, "{name}: {}", out.reason);
        for (p, est) in &base.params {
            let got = &out.params[p];
            println!(
                "{name} vs {twin}: {p} {:.3e} relative",
                rel(got.value, est.value)
            );
            assert!(
                rel(got.value, est.value) <= 1e-9,
                "{name}: {p} {} vs {}",
                got.value,
                est.value
            );
            assert!(rel(got.stderr, est.stderr) <= 1e-6, "{name}: {p} stderr");
        }
        assert!(rel(out.cost, base.cost) <= 1e-9, "{name}: cost");
    }
}

/// Acceptance 4 at the reader: one line naming the file and the channel.
#[test]
fn bad_files_name_the_file_and_the_channel() {
    let cases = [
        (
            "bad_truncated.tdms",
            FIXTURES[0].1,
            "channel 'Rig T/Position'",
            "truncated",
        ),
        (
            "bad_missing_channel.mf4",
            FIXTURES[2].1,
            "channel 'position'",
            "'slow/pos'",
        ),
        (
            "bad_string.mat",
            FIXTURES[3].1,
            "channel 'position' ('run/pos_mm')",
            "is a string ('not recorded')",
        ),
    ];
    for (name, map, channel, why) in cases {
        let e = read_trace(&data(name), &opts(map)).unwrap_err();
        let m = &e.to_string();
        assert!(!m.contains('\n'), "{m}");
        // The place is the file (binary formats have no lines) and, where the reader
        // got as far as binding channels, the channel.
        let file = data(name).display().to_string();
        assert_eq!((e.file(), e.line()), (Some(file.as_str()), None), "{m}");
        assert_eq!(*m, format!("{file}: {}", e.what));
        if channel.starts_with("channel 'position'") {
            assert_eq!(e.key(), Some("position"), "{m}");
        }
        assert!(m.contains(&format!("{name}: ")), "{m}");
        assert!(m.contains(channel), "{m}");
        assert!(m.contains(why), "{m}");
    }
}

/// A file cut at any byte, or with any byte flipped, is read or refused, never a panic:
/// loggers that stop mid-write and damaged copies are what a batch meets.
#[test]
fn damaged_copies_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, map) in FIXTURES {
        let bytes = std::fs::read(data(name)).unwrap();
        let ext = name.rsplit('.').next().unwrap();
        let p = tmp.path().join(format!("cut.{ext}"));
        let n = bytes.len();
        // Every cut in the first 400 bytes (headers, metadata), then every 211th.
        let cuts = (0..n.min(400)).chain((400..n).step_by(211));
        for cut in cuts {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            if std::env::var("SWEEP_TRACE").is_ok() {
                eprintln!("{name} cut {cut}");
            }
            let r = std::panic::catch_unwind(|| read_trace(&p, &opts(map)));
            let r = r.unwrap_or_else(|_| panic!("{name} cut at {cut}: panic"));
            if let Err(e) = r {
                assert!(!e.to_string().contains('\n'), "{name} cut at {cut}: {e}");
            }
        }
        let mut seed = 0x5eed_u64;
        for k in 0..200 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let mut b = bytes.clone();
            let at = (seed >> 17) as usize % n;
            b[at] ^= 1 << ((seed >> 7) % 8);
            std::fs::write(&p, &b).unwrap();
            if std::env::var("SWEEP_TRACE").is_ok() {
                eprintln!("{name} flip {k} at {at}");
            }
            let r = std::panic::catch_unwind(|| read_trace(&p, &opts(map)));
            assert!(r.is_ok(), "{name}: flip {k} at byte {at}: panic");
        }
    }
}

/// A run of rig E that logs its supply pressure and records its oil temperature
/// (`supply_twin.csv`), as each third-party writer stores it: the supply a channel in bar
/// like the chamber pressures, the temperature a number (a TDMS group property, an MDF4
/// header property, a MAT scalar). With the map a user would give.
const SUPPLY_FIXTURES: [(&str, &str); 3] = [
    (
        "supply.tdms",
        "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar,\
         p_h2=Rig T/P_H2:bar,p_p1=Rig T/P_P1:bar,p_p2=Rig T/P_P2:bar,p_s=Rig T/P_S:bar",
    ),
    (
        "supply.mf4",
        "position=Position:mm,throttle=Command,p_h1=P_H1:bar,p_h2=P_H2:bar,p_p1=P_P1:bar,\
         p_p2=P_P2:bar,p_s=P_S:bar",
    ),
    (
        "supply.mat",
        "time=run/t,position=run/position:mm,throttle=run/command,p_h1=run/p_h1:bar,\
         p_h2=run/p_h2:bar,p_p1=run/p_p1:bar,p_p2=run/p_p2:bar,p_s=run/p_s:bar",
    ),
];

/// Each supply fixture loads to its CSV twin in the stored units (the supply channel to
/// the last bit but the unit's scaling, the oil temperature as 27.5 °C) and fits on rig E
/// as the twin does: the same c_eta and e_oil to 1e-9, the supply read the same way, the
/// same run temperature.
#[test]
fn a_logged_supply_and_an_oil_temperature_read_from_every_format() {
    let twin = read_trace(&data("supply_twin_mm_bar.csv"), &ReadOptions::default())
        .expect("the supply twin reads");
    assert!(twin.has(Channel::Supply));
    assert_eq!(pneuhyd::thermal::trace_oil_temp(&twin).unwrap(), Some(27.5));
    let rig =
        Rig::from_toml_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/rigs/E.toml"))
            .unwrap();
    let s = FitSettings {
        free: vec!["c_eta".into(), "e_oil".into()],
        ..Default::default()
    };
    let base = fit::fit(&rig, std::slice::from_ref(&twin), &s, None).expect("the twin fits");
    assert!(base.converged, "{}", base.reason);
    for (name, map) in SUPPLY_FIXTURES {
        let t = read_trace(&data(name), &opts(map)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.len(), twin.len(), "{name}: samples");
        for c in Channel::ALL {
            assert_eq!(t.has(c), twin.has(c), "{name}: channel {c}");
            for i in 0..twin.len() {
                match (t.value(c, i), twin.value(c, i)) {
                    (Some(a), Some(b)) => assert!(
                        (a - b).abs() <= 1e-14 * b.abs() + 1e-15,
                        "{name}: {c}[{i}] {a} vs {b}"
                    ),
                    (None, None) => {}
                    (a, b) => panic!("{name}: {c}[{i}] {a:?} vs {b:?}"),
                }
            }
        }
        assert_eq!(
            pneuhyd::thermal::trace_oil_temp(&t).unwrap(),
            Some(27.5),
            "{name}: {:?}",
            t.meta
        );
        assert_eq!(t.meta("rig"), Some("T"), "{name}");
        let out = fit::fit(&rig, &[t], &s, None).expect("fits");
        assert!(out.converged, "{name}: {}", out.reason);
        assert_eq!(
            out.traces[0].supply_replay, base.traces[0].supply_replay,
            "{name}"
        );
        for (p, est) in &base.params {
            let got = &out.params[p];
            assert!(
                rel(got.value, est.value) <= 1e-9,
                "{name}: {p} {} vs {}",
                got.value,
                est.value
            );
        }
    }
}
