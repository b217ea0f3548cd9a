//! Fuzz harnesses that run in `cargo test` and, longer, in
//! `.ci/fuzz.sh`. `cargo fuzz` needs a nightly toolchain, which this project does not
//! use, so the inputs come from proptest: each case is a seed file (a valid one, or a
//! reproducer of `tests/fuzz/corpus/`) with a few random mutations (bytes flipped,
//! inserted or deleted; lines dropped, repeated or swapped; numbers replaced by hostile
//! tokens such as `nan`, `1e308`, `0.13O`, `笔记`). proptest shrinks a failure to a
//! minimal list of mutations and prints the input.
//!
//! Targets (each runs the release binary in a fresh directory and checks the property of
//! `tests/robust`: exit 0–3, one error line on failure, nothing written on failure, no
//! input modified, nothing left behind, no hang):
//! - `trace` — the trace reader and the whole `fit` entry point on short traces;
//! - `experiment`, `profile`, `rig` — the experiment, profile and rig readers, through
//!   `simulate`;
//! - `fit_json` — FIT.json as `design --robust` reads it (and the in-process readers);
//! - `records` — inputs.json, result.json, curves.json, batch.json and FIT.json of a batch,
//!   as `report` and `calibrate --resume` read them;
//! - `daq` — the TDMS, MDF4 and MAT readers through `fit`, on the files the third-party
//!   writers made (tests/data/formats) and the damaged ones of the corpus, with binary
//!   mutations (bits flipped, bytes cut, 8-byte words overwritten by hostile lengths and
//!   links such as `u64::MAX` and 2^62), and in process;
//! - `job` — calibrate job files (`calibrate --job`);
//! - `plan` — FIT.json as `plan` reads it (the correlation and variance checks);
//! - `check` — DESIGN.toml's `[design]` and `[run]` tables as `check` reads them.
//!
//! Cases per target: `PNEUHYD_FUZZ_CASES` (default 24 in `cargo test`; `.ci/fuzz.sh`
//! runs more, and the campaign of BENCHMARKS.md ran 2,000 per target). Every file of the
//! corpus is also replayed unmutated, every time.

use crate::robust;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use robust::{check, run_in, snapshot, write_trace};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/corpus")
        .join(target);
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

fn cases() -> u32 {
    std::env::var("PNEUHYD_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(24)
}

/// Hostile replacements for numbers and fields.
const TOKENS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "-0",
    "0",
    "-1",
    "1e9",
    "18446744073709551616",
    "0.13O",
    "",
    " ",
    "\"",
    ",",
    ";",
    "\t",
    "\n",
    "\r\n",
    "#",
    "# rig = 笔记",
    "= ",
    "笔记",
    "\u{feff}",
    "time_ms",
    "position_mm",
    "p_h1_bar",
    "p_p2_barg",
    "[law]",
    "[run]",
    "kind = \"sequence\"",
    "t_end = 1e12",
    "rate_hz = 1e12",
    "[[law.step]]",
    "{",
    "}",
    "[",
    "null",
    "true",
    "\"key\": \"\"",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(prop::sample::Index, u8),
    Insert(prop::sample::Index, prop::sample::Index),
    Delete(prop::sample::Index, usize),
    Truncate(prop::sample::Index),
    DropLine(prop::sample::Index),
    RepeatLine(prop::sample::Index),
    SwapLines(prop::sample::Index, prop::sample::Index),
    Number(prop::sample::Index, prop::sample::Index),
    /// A number scaled by a factor (syntax kept, value moved: reaches the physics).
    Nudge(prop::sample::Index, prop::sample::Index),
    RawByte(prop::sample::Index, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let ix = any::<prop::sample::Index>;
    prop_oneof![
        6 => (ix(), ix()).prop_map(|(i, f)| Mutation::Nudge(i, f)),
        2 => (ix(), ix()).prop_map(|(i, t)| Mutation::Number(i, t)),
        1 => (ix(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        1 => (ix(), ix()).prop_map(|(i, t)| Mutation::Insert(i, t)),
        1 => (ix(), 1usize..40).prop_map(|(i, n)| Mutation::Delete(i, n)),
        1 => ix().prop_map(Mutation::Truncate),
        1 => ix().prop_map(Mutation::DropLine),
        1 => ix().prop_map(Mutation::RepeatLine),
        1 => (ix(), ix()).prop_map(|(i, j)| Mutation::SwapLines(i, j)),
        1 => (ix(), 0x80u8..=0xff).prop_map(|(i, b)| Mutation::RawByte(i, b)),
    ]
}

/// Factors for [`Mutation::Nudge`]: small and large moves, sign flips, zero.
const FACTORS: &[f64] = &[
    0.0, -1.0, 0.5, 0.9, 1.1, 2.0, 10.0, 0.1, 1e3, 1e-3, 1e6, -0.5,
];

/// The maximal runs of number characters, as byte ranges.
fn number_runs(b: &[u8]) -> Vec<(usize, usize)> {
    let is_num = |c: u8| c.is_ascii_digit() || b".eE+-".contains(&c);
    let mut runs = vec![];
    let mut k = 0;
    while k < b.len() {
        if b[k].is_ascii_digit() || (b[k] == b'-' && b.get(k + 1).is_some_and(u8::is_ascii_digit)) {
            let s = k;
            while k < b.len() && is_num(b[k]) {
                k += 1;
            }
            runs.push((s, k));
        } else {
            k += 1;
        }
    }
    runs
}

fn lines_of(b: &[u8]) -> Vec<Vec<u8>> {
    b.split_inclusive(|c| *c == b'\n')
        .map(<[u8]>::to_vec)
        .collect()
}

fn apply(seed: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in muts {
        match m {
            Mutation::Flip(i, v) if !b.is_empty() => {
                let k = i.index(b.len());
                b[k] ^= v | 1;
            }
            Mutation::Insert(i, t) => {
                let k = i.index(b.len() + 1);
                let tok = TOKENS[t.index(TOKENS.len())].as_bytes();
                b.splice(k..k, tok.iter().copied());
            }
            Mutation::Delete(i, n) if !b.is_empty() => {
                let k = i.index(b.len());
                let e = (k + n).min(b.len());
                b.drain(k..e);
            }
            Mutation::Truncate(i) => {
                let k = i.index(b.len() + 1);
                b.truncate(k);
            }
            Mutation::DropLine(i) | Mutation::RepeatLine(i) => {
                let mut ls = lines_of(&b);
                if !ls.is_empty() {
                    let k = i.index(ls.len());
                    if matches!(m, Mutation::DropLine(_)) {
                        ls.remove(k);
                    } else {
                        let l = ls[k].clone();
                        ls.insert(k, l);
                    }
                    b = ls.concat();
                }
            }
            Mutation::SwapLines(i, j) => {
                let mut ls = lines_of(&b);
                if !ls.is_empty() {
                    let (x, y) = (i.index(ls.len()), j.index(ls.len()));
                    ls.swap(x, y);
                    b = ls.concat();
                }
            }
            Mutation::Number(i, t) => {
                let runs = number_runs(&b);
                if !runs.is_empty() {
                    let (s, e) = runs[i.index(runs.len())];
                    let tok = TOKENS[t.index(TOKENS.len())].as_bytes();
                    b.splice(s..e, tok.iter().copied());
                }
            }
            Mutation::Nudge(i, f) => {
                let runs = number_runs(&b);
                if !runs.is_empty() {
                    let (s, e) = runs[i.index(runs.len())];
                    let x: f64 = std::str::from_utf8(&b[s..e])
                        .ok()
                        .and_then(|t| t.parse().ok())
                        .unwrap_or(1.0);
                    let y = x * FACTORS[f.index(FACTORS.len())];
                    b.splice(s..e, format!("{y:?}").into_bytes());
                }
            }
            Mutation::RawByte(i, v) => {
                let k = i.index(b.len() + 1);
                b.insert(k, *v);
            }
            _ => {}
        }
    }
    b
}

/// Exit statuses seen, by command: the report of a campaign shows how deep the cases
/// reach (0: the input was accepted and the command ran; 2: refused with a message).
type Codes = std::collections::BTreeMap<(String, String, i32), usize>;
static CODES: std::sync::Mutex<Codes> = std::sync::Mutex::new(Codes::new());

thread_local! {
    /// The target whose campaign runs on this thread.
    static TARGET: std::cell::RefCell<String> = const { std::cell::RefCell::new(String::new()) };
}

/// One case: `files` written into a fresh directory, `args` run there, the property
/// checked with `outputs` allowed on success.
fn one_case(
    files: &[(&str, &[u8])],
    args: &[&str],
    outputs: &[&str],
    timeout_s: u32,
) -> Result<robust::Outcome, String> {
    let d = tempfile::tempdir().unwrap();
    for (name, bytes) in files {
        let p = d.path().join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
    let before = snapshot(d.path());
    let o = run_in(d.path(), args, timeout_s);
    if let Ok(mut c) = CODES.lock() {
        let target = TARGET.with(|t| t.borrow().clone());
        *c.entry((target, args[0].to_string(), o.code)).or_default() += 1;
    }
    let after = snapshot(d.path());
    let outs: Vec<PathBuf> = outputs.iter().map(|p| d.path().join(p)).collect();
    check(&o, &before, &after, &outs).map_err(|e| format!("pneuhyd {}: {e}", args.join(" ")))?;
    Ok(o)
}

/// Runs `cases()` mutated cases over `seeds` through `case`, then every seed unmutated.
fn campaign(
    target: &str,
    seeds: Vec<(String, Vec<u8>)>,
    case: impl Fn(&str, &[u8]) -> Result<(), String>,
) {
    campaign_with(target, seeds, mutation(), apply, cases(), case)
}

/// [`campaign`] with its own mutations (`strategy`, applied by `apply`) and `n` cases.
fn campaign_with<M: std::fmt::Debug + Clone>(
    target: &str,
    seeds: Vec<(String, Vec<u8>)>,
    strategy: impl Strategy<Value = M>,
    apply: fn(&[u8], &[M]) -> Vec<u8>,
    n_cases: u32,
    case: impl Fn(&str, &[u8]) -> Result<(), String>,
) {
    TARGET.with(|t| *t.borrow_mut() = target.to_string());
    for (name, bytes) in &seeds {
        if let Err(e) = case(name, bytes) {
            panic!("{target}: seed {name}: {e}");
        }
    }
    let mut runner = TestRunner::new(Config {
        cases: n_cases,
        failure_persistence: None,
        ..Config::default()
    });
    let n = seeds.len();
    let strategy = (0..n, prop::collection::vec(strategy, 1..4));
    let result = runner.run(&strategy, |(i, muts)| {
        let (name, seed) = &seeds[i];
        let input = apply(seed, &muts);
        case(name, &input).map_err(|e| {
            TestCaseError::fail(format!(
                "{e}\ninput ({name} mutated by {muts:?}):\n{}",
                String::from_utf8_lossy(&input)
            ))
        })
    });
    if let Err(e) = result {
        panic!("{target}: {e}");
    }
    let codes: Vec<String> = CODES
        .lock()
        .map(|c| {
            c.iter()
                .filter(|((t, _, _), _)| t == target)
                .map(|((_, cmd, code), k)| format!("{cmd} exit {code}: {k}"))
                .collect()
        })
        .unwrap_or_default();
    eprintln!(
        "fuzz {target}: {n_cases} mutated cases + {n} seeds, property held; {}",
        codes.join(", ")
    );
}

/// A valid short trace (0.05 s of the speed law, 51 rows) as a seed.
fn short_trace() -> Vec<u8> {
    static T: OnceLock<Vec<u8>> = OnceLock::new();
    T.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let p = write_trace(d.path(), "t.csv", "# rig = A\n");
        let text = std::fs::read_to_string(p).unwrap();
        // Metadata, header and the first 51 data rows.
        let mut out = String::new();
        let mut rows = 0;
        for l in text.lines() {
            let data = !(l.starts_with('#') || l.starts_with("time_s"));
            if data {
                rows += 1;
                if rows > 51 {
                    break;
                }
            }
            out += l;
            out.push('\n');
        }
        out.into_bytes()
    })
    .clone()
}

#[test]
fn fuzz_trace_reader_and_fit_entry_point() {
    let mut seeds = corpus("trace");
    seeds.push(("short.csv".into(), short_trace()));
    campaign("trace", seeds, |name, bytes| {
        let file = if name.ends_with(".tsv") {
            "t.tsv"
        } else {
            "t.csv"
        };
        let mut args = vec!["fit", file, "--free", "c_eta,v_h0", "--out", "f.json"];
        if name.ends_with(".tsv") {
            args.extend(["--map", "time=t:s,throttle=cmd,position=pos:mm"]);
        }
        if name.contains("m_r") {
            args[3] = "m_r";
        }
        one_case(&[(file, bytes)], &args, &["f.json"], 120).map(|_| ())?;
        // The reader in process, on the same bytes: an error or a trace, never a panic.
        let text = String::from_utf8_lossy(bytes);
        let r = std::panic::catch_unwind(|| {
            pneuhyd::trace::parse_trace(&text, file, &Default::default()).map(|_| ())
        });
        match r {
            Ok(Err(e)) if e.to_string().contains('\n') => Err(format!("multi-line: {e}")),
            Ok(_) => Ok(()),
            Err(_) => Err("parse_trace panicked".into()),
        }
    });
}

const PROFILE: &[u8] = b"# t_c = 0.03\ntime_s,throttle_u\n0,0\n0.05,0.6\n0.2,0.6\n0.25,0.2\n";
const PROFILE_EXPERIMENT: &[u8] = b"[law]\nkind = \"profile\"\nprofile = \"prof.csv\"\ny_trigger = 0.06\n\n[run]\ny0 = 0.02\nt_end = 0.4\n";

fn simulate_case(exp: &[u8], prof: &[u8], rig: Option<&[u8]>) -> Result<(), String> {
    let mut files: Vec<(&str, &[u8])> = vec![("e.toml", exp), ("prof.csv", prof)];
    let mut args = vec!["simulate", "--experiment", "e.toml", "--out", "t.csv"];
    if let Some(r) = rig {
        files.push(("rig.toml", r));
        args.extend(["--rig", "rig.toml"]);
    }
    one_case(&files, &args, &["t.csv"], 120).map(|_| ())
}

#[test]
fn fuzz_experiment_reader_through_simulate() {
    let mut seeds = corpus("experiment");
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/experiments");
    for f in [
        "position_1.toml",
        "sequence_steps.toml",
        "valve_switch.toml",
    ] {
        seeds.push((f.into(), std::fs::read(ex.join(f)).unwrap()));
    }
    seeds.push(("profile.toml".into(), PROFILE_EXPERIMENT.to_vec()));
    campaign("experiment", seeds, |_, bytes| {
        simulate_case(bytes, PROFILE, None)
    });
}

#[test]
fn fuzz_profile_reader_through_simulate() {
    let mut seeds = corpus("profile");
    seeds.push(("prof.csv".into(), PROFILE.to_vec()));
    campaign("profile", seeds, |_, bytes| {
        simulate_case(PROFILE_EXPERIMENT, bytes, None)
    });
}

#[test]
fn fuzz_rig_reader_through_simulate() {
    let mut seeds = corpus("rig");
    let rigs = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/rigs");
    for f in ["A.toml", "C.toml"] {
        seeds.push((f.into(), std::fs::read(rigs.join(f)).unwrap()));
    }
    let exp = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/experiments/s1_speed.toml"),
    )
    .unwrap();
    campaign("rig", seeds, |_, bytes| {
        simulate_case(&exp, PROFILE, Some(bytes))
    });
}

#[test]
fn fuzz_fit_json_reader() {
    let seeds = corpus("fit_json");
    campaign("fit_json", seeds, |_, bytes| {
        let text = String::from_utf8_lossy(bytes).into_owned();
        let r = std::panic::catch_unwind(|| {
            let _ = pneuhyd::design::FitCovariance::from_json_str(&text);
        });
        if r.is_err() {
            return Err("FitCovariance::from_json_str panicked".into());
        }
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("FIT.json");
        std::fs::write(&p, bytes).unwrap();
        if std::panic::catch_unwind(|| pneuhyd::fit::json::read_fit_json(&p)).is_err() {
            return Err("read_fit_json panicked".into());
        }
        // Through the command that reads it: a robust design on its scenarios. A short
        // horizon keeps a valid file's design quick; refusing it is fine.
        one_case(
            &[("FIT.json", bytes)],
            &[
                "design",
                "--y0",
                "0.02",
                "--y-op",
                "0.06",
                "--tol",
                "1e-3",
                "--t-c",
                "0.03",
                "--horizon",
                "1.5",
                "--robust",
                "FIT.json",
                "--out",
                "d.toml",
            ],
            &["d.toml"],
            180,
        )
        .map(|_| ())
    });
}

/// A finished one-group batch: `(data dir, out dir)` files, relative to the sandbox.
fn batch_files() -> &'static Vec<(String, Vec<u8>)> {
    static B: OnceLock<Vec<(String, Vec<u8>)>> = OnceLock::new();
    B.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("data")).unwrap();
        std::fs::write(d.path().join("data/A.csv"), short_trace()).unwrap();
        let o = run_in(
            d.path(),
            &["calibrate", "data", "--free", "c_eta", "--out", "out"],
            120,
        );
        assert_eq!(o.code, 0, "{}", o.stderr);
        snapshot(d.path())
            .into_iter()
            .map(|(p, b)| {
                let rel = p.strip_prefix(d.path()).unwrap();
                (rel.to_string_lossy().into_owned(), b)
            })
            .collect()
    })
}

/// The batch records a mutated one can replace, by corpus file name prefix.
const RECORDS: [&str; 5] = [
    "out/groups/A/inputs.json",
    "out/groups/A/result.json",
    "out/groups/A/curves.json",
    "out/groups/A/FIT.json",
    "out/batch.json",
];

#[test]
fn fuzz_batch_records_through_report_and_resume() {
    let files = batch_files();
    let mut seeds = corpus("records");
    for r in RECORDS {
        let (_, b) = files.iter().find(|(p, _)| p == r).unwrap();
        seeds.push((r.rsplit('/').next().unwrap().to_string(), b.clone()));
    }
    campaign("records", seeds, |name, bytes| {
        // The corpus names say which record they replace: d08_inputs.json -> inputs.json.
        let target = RECORDS
            .iter()
            .find(|r| name.ends_with(r.rsplit('/').next().unwrap()))
            .copied()
            .unwrap_or(RECORDS[0]);
        let mut set: Vec<(&str, &[u8])> = files
            .iter()
            .filter(|(p, _)| p != target)
            .map(|(p, b)| (p.as_str(), b.as_slice()))
            .collect();
        set.push((target, bytes));
        one_case(&set, &["report", "out", "--out", "merged"], &["merged"], 60)?;
        // --resume reads the same records to decide what to skip; it may rewrite them.
        let d = tempfile::tempdir().unwrap();
        for (p, b) in &set {
            let p = d.path().join(p);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b).unwrap();
        }
        let data_before = snapshot(&d.path().join("data"));
        let o = run_in(
            d.path(),
            &[
                "calibrate",
                "data",
                "--free",
                "c_eta",
                "--out",
                "out",
                "--resume",
            ],
            120,
        );
        let data_after = snapshot(&d.path().join("data"));
        check(&o, &data_before, &data_after, &[]).map_err(|e| format!("resume: {e}"))?;
        // A damaged record makes its group refit; a record edited into another valid one
        // is trusted (the key covers inputs, not outputs), so the status may be 3.
        if o.code != 0 && o.code != 3 {
            return Err(format!("resume over damaged records: {o:?}"));
        }
        for r in RECORDS {
            let text = std::fs::read_to_string(d.path().join(r)).unwrap_or_default();
            if serde_json::from_str::<serde_json::Value>(&text).is_err() {
                return Err(format!("resume left {r} unreadable"));
            }
        }
        Ok(())
    });
}

/// A binary mutation: a reader meets lengths and links more than text.
#[derive(Debug, Clone)]
enum BinaryMutation {
    Flip(prop::sample::Index, u8),
    Truncate(prop::sample::Index),
    Delete(prop::sample::Index, usize),
    /// An aligned 8-byte word set to a hostile value (a length, a link, an offset).
    Word(prop::sample::Index, prop::sample::Index),
    /// A 4-byte word likewise (MAT tags, TDMS lengths, MDF4 record sizes).
    Half(prop::sample::Index, prop::sample::Index),
}

/// Values a damaged length or link field holds.
const HOSTILE_WORDS: &[u64] = &[
    0,
    1,
    8,
    24,
    64,
    0x7fff_ffff,
    0xffff_ffff,
    1 << 40,
    1 << 62,
    u64::MAX,
];

fn binary_mutation() -> impl Strategy<Value = BinaryMutation> {
    let ix = any::<prop::sample::Index>;
    prop_oneof![
        3 => (ix(), any::<u8>()).prop_map(|(i, b)| BinaryMutation::Flip(i, b)),
        1 => ix().prop_map(BinaryMutation::Truncate),
        1 => (ix(), 1usize..64).prop_map(|(i, n)| BinaryMutation::Delete(i, n)),
        3 => (ix(), ix()).prop_map(|(i, v)| BinaryMutation::Word(i, v)),
        2 => (ix(), ix()).prop_map(|(i, v)| BinaryMutation::Half(i, v)),
    ]
}

fn apply_binary(seed: &[u8], muts: &[BinaryMutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in muts {
        let n = b.len();
        match m {
            BinaryMutation::Flip(i, v) if n > 0 => b[i.index(n)] ^= v | 1,
            BinaryMutation::Truncate(i) => b.truncate(i.index(n + 1)),
            BinaryMutation::Delete(i, k) if n > 0 => {
                let at = i.index(n);
                b.drain(at..(at + k).min(n));
            }
            BinaryMutation::Word(i, v) if n >= 8 => {
                let at = i.index(n / 8) * 8;
                let w = HOSTILE_WORDS[v.index(HOSTILE_WORDS.len())];
                b[at..at + 8].copy_from_slice(&w.to_le_bytes());
            }
            BinaryMutation::Half(i, v) if n >= 4 => {
                let at = i.index(n / 4) * 4;
                let w = HOSTILE_WORDS[v.index(HOSTILE_WORDS.len())] as u32;
                b[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
            _ => {}
        }
    }
    b
}

/// The map a user gives for a binary fixture (by its name, as tests/trace_formats.rs).
fn daq_map(name: &str) -> &'static str {
    if name.ends_with(".mf4") {
        "position=slow/pos,throttle=cmd,p_h1=P_H1,p_h2=P_H2,p_p1=P_P1,p_p2=P_P2"
    } else if name.contains("timechannel") {
        "time=Log/t,position=Log/y,throttle=Log/u,p_h1=Log/p_h1,p_h2=Log/p_h2,p_p1=Log/p_p1,p_p2=Log/p_p2"
    } else if name.ends_with(".tdms") {
        "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar,\
         p_h2=Rig T/P_H2:bar,p_p1=Rig T/P_P1:bar,p_p2=Rig T/P_P2:bar"
    } else if name.contains("struct") {
        "time=run/t,position=run/pos_mm:mm,throttle=run/u,p_h1=run/p_h1:bar,p_h2=run/p_h2:bar,\
         p_p1=run/p_p1:bar,p_p2=run/p_p2:bar"
    } else {
        ""
    }
}

#[test]
fn fuzz_daq_readers_through_fit() {
    let mut seeds = corpus("daq");
    let formats = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/formats");
    for f in [
        "twin_waveform.tdms",
        "twin_timechannel.tdms",
        "twin.mf4",
        "twin_dz.mf4",
        "twin_v400.mf4",
        "twin_struct.mat",
        "twin_flat.mat",
    ] {
        seeds.push((f.into(), std::fs::read(formats.join(f)).unwrap()));
    }
    campaign_with(
        "daq",
        seeds,
        binary_mutation(),
        apply_binary,
        cases(),
        |name, bytes| {
            let ext = name.rsplit('.').next().unwrap_or("bin");
            let file = format!("t.{ext}");
            let map = daq_map(name);
            let mut args = vec!["fit", &file, "--free", "c_eta", "--out", "f.json"];
            if !map.is_empty() {
                args.extend(["--map", map]);
            }
            one_case(&[(&file, bytes)], &args, &["f.json"], 120)?;
            // In process too: an error or a trace, never a panic.
            let d = tempfile::tempdir().unwrap();
            let p = d.path().join(&file);
            std::fs::write(&p, bytes).unwrap();
            let opts = pneuhyd::trace::ReadOptions {
                map: pneuhyd::trace::ColumnMap::parse(map).unwrap(),
                ..Default::default()
            };
            match std::panic::catch_unwind(|| pneuhyd::trace::read_trace(&p, &opts)) {
                Ok(Err(e)) if e.to_string().contains('\n') => Err(format!("multi-line: {e}")),
                Ok(_) => Ok(()),
                Err(_) => Err("read_trace panicked".into()),
            }
        },
    );
}

/// A calibrate job of the short trace: its own settings and a rig table.
const JOB: &[u8] = b"free = [\"c_eta\"]\nmethod = \"lm\"\nmultistart = 1\nseed = 1\nmax_iters = 5\nrtol = 1e-6\n\n[rig]\nc_eta = 300.0\ne_oil = 700000000.0\nm_r = 5.0\nstroke = 0.5\n";

#[test]
fn fuzz_job_files_through_calibrate() {
    let mut seeds = corpus("job");
    seeds.push(("job.toml".into(), JOB.to_vec()));
    let trace = short_trace();
    campaign("job", seeds, |_, bytes| {
        one_case(
            &[("job.toml", bytes), ("data/A.csv", &trace)],
            &["calibrate", "data", "--out", "out", "--job", "job.toml"],
            &["out"],
            120,
        )
        .map(|_| ())
    });
}

#[test]
fn fuzz_fit_json_through_plan() {
    let seeds = corpus("fit_json");
    // A short planned run without refinement keeps a valid file's plan under a second.
    campaign("plan", seeds, |_, bytes| {
        one_case(
            &[("FIT.json", bytes)],
            &[
                "plan",
                "--fit",
                "FIT.json",
                "--out",
                "NEXT.toml",
                "--t-end",
                "0.3",
                "--refine-budget",
                "0",
            ],
            &["NEXT.toml"],
            120,
        )
        .map(|_| ())
    });
}

#[test]
fn fuzz_design_table_through_check() {
    let seeds = corpus("check");
    let trace = short_trace();
    campaign("check", seeds, |_, bytes| {
        one_case(
            &[("D.toml", bytes), ("t.csv", &trace)],
            &["check", "D.toml", "t.csv"],
            &[],
            60,
        )
        .map(|_| ())
    });
}

/// Designed laws through the PLC and C exports: a damaged DESIGN.toml, and names taken
/// from the mutated text, are refused with one line (exit 2) and nothing written, or give
/// the one output; the input is never replaced.
#[test]
fn fuzz_design_files_through_export_st_and_c() {
    let seeds = corpus("export");
    campaign("export", seeds, |_, bytes| {
        // A name made of the input's first word: keywords, digits and punctuation come up.
        // Without NUL: no command line can carry one (the OS refuses the argument before
        // pneuhyd runs, which a mutation that flips a byte to 0 hit once).
        let name: String = String::from_utf8_lossy(bytes)
            .split_whitespace()
            .nth(1)
            .unwrap_or("x")
            .chars()
            .filter(|&c| c != '\0')
            .take(40)
            .collect();
        for (lang, out) in [("st", "law.st"), ("c", "law.h")] {
            one_case(
                &[("D.toml", bytes)],
                &["export", lang, "D.toml", "--name", &name, "--out", out],
                &[out],
                60,
            )?;
        }
        one_case(
            &[("D.toml", bytes)],
            &["export", "st", "D.toml", "--out", "D.toml"],
            &[],
            60,
        )
        .map(|_| ())
    });
}
