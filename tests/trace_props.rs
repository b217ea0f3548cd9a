//! Property tests of the trace reader and writer: exact round trips, and no panic on
//! any input, however broken.

use pneuhyd::trace::{format_trace, parse_trace, read_trace, write_trace, ReadOptions, Trace};
use proptest::prelude::*;

/// Any finite f64, both signs, with the awkward ones (subnormals, zeros) included.
fn finite() -> impl Strategy<Value = f64> {
    use proptest::num::f64 as pf;
    prop_oneof![
        3 => pf::POSITIVE | pf::NEGATIVE | pf::NORMAL | pf::SUBNORMAL | pf::ZERO,
        1 => -1e6..1e6f64,
        1 => (-100i32..100).prop_map(f64::from),
    ]
}

fn unit_interval() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1.0), Just(-0.0), 0.0..=1.0f64]
}

fn column(n: usize, value: BoxedStrategy<f64>) -> impl Strategy<Value = Option<Vec<Option<f64>>>> {
    prop::option::of(prop::collection::vec(prop::option::weighted(0.8, value), n))
}

fn meta() -> impl Strategy<Value = Vec<(String, String)>> {
    prop::collection::vec(
        ("[A-Za-z0-9_.-][A-Za-z0-9_. -]{0,8}", "[^\r\n]{0,16}"),
        0..4,
    )
    .prop_map(|kv| {
        let mut out: Vec<(String, String)> = Vec::new();
        for (k, v) in kv {
            let k = k.trim().to_string();
            if !k.is_empty() && !out.iter().any(|(ok, _)| *ok == k) {
                out.push((k, v.trim().to_string()));
            }
        }
        out
    })
}

fn trace() -> impl Strategy<Value = Trace> {
    prop::collection::vec(finite(), 1..24)
        .prop_flat_map(|mut times| {
            times.sort_by(f64::total_cmp);
            times.dedup_by(|a, b| a == b);
            let n = times.len();
            let any = || finite().boxed();
            (
                Just(times),
                prop::collection::vec(finite(), n),
                column(n, unit_interval().boxed()),
                column(n, any()),
                column(n, any()),
                column(n, any()),
                column(n, any()),
                column(n, any()),
                // A supply pressure is absolute, so above 0 Pa.
                column(n, (1e-3f64..1e9).boxed()),
                meta(),
            )
        })
        .prop_map(
            |(time, position, throttle, velocity, p_h1, p_h2, p_p1, p_p2, p_s, meta)| Trace {
                source: "prop.csv".into(),
                meta,
                time,
                position,
                throttle,
                velocity,
                p_h1,
                p_h2,
                p_p1,
                p_p2,
                p_s,
            },
        )
}

fn bits(t: &Trace) -> Vec<Vec<Option<u64>>> {
    let opt = |c: &Option<Vec<Option<f64>>>| {
        c.as_ref()
            .map(|v| v.iter().map(|x| x.map(f64::to_bits)).collect())
            .unwrap_or_default()
    };
    vec![
        t.time.iter().map(|x| Some(x.to_bits())).collect(),
        t.position.iter().map(|x| Some(x.to_bits())).collect(),
        opt(&t.throttle),
        opt(&t.velocity),
        opt(&t.p_h1),
        opt(&t.p_h2),
        opt(&t.p_p1),
        opt(&t.p_p2),
    ]
}

/// Whatever the parser accepts satisfies the trace invariants and errors are one line.
fn check(r: Result<Trace, pneuhyd::error::InputError>) {
    match r {
        Ok(t) => {
            assert!(
                t.validate().is_ok(),
                "accepted an invalid trace: {:?}",
                t.validate()
            );
        }
        Err(e) => {
            assert!(e.to_string().starts_with("fuzz.csv"), "{e}");
            assert!(!e.to_string().contains('\n'), "{e}");
        }
    }
}

#[derive(Debug, Clone)]
enum Mutation {
    DeleteByte(usize),
    InsertByte(usize, u8),
    ReplaceByte(usize, u8),
    DeleteLine(usize),
    DuplicateLine(usize),
    ReplaceLine(usize, String),
    InsertLine(usize, String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let junk = "[-0-9a-z_.,;\t\"#= eE+]{0,20}|(nan|inf|,,,|\"|;;|\t)";
    prop_oneof![
        any::<usize>().prop_map(Mutation::DeleteByte),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::InsertByte(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::ReplaceByte(i, b)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), junk).prop_map(|(i, s)| Mutation::ReplaceLine(i, s)),
        (any::<usize>(), junk).prop_map(|(i, s)| Mutation::InsertLine(i, s)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let lines =
        |b: &[u8]| -> Vec<Vec<u8>> { b.split(|c| *c == b'\n').map(<[u8]>::to_vec).collect() };
    match m {
        Mutation::DeleteByte(i) if !bytes.is_empty() => {
            bytes.remove(i % bytes.len());
        }
        Mutation::InsertByte(i, b) => bytes.insert(i % (bytes.len() + 1), *b),
        Mutation::ReplaceByte(i, b) if !bytes.is_empty() => {
            let n = bytes.len();
            bytes[i % n] = *b;
        }
        Mutation::DeleteLine(i)
        | Mutation::DuplicateLine(i)
        | Mutation::ReplaceLine(i, _)
        | Mutation::InsertLine(i, _) => {
            let mut ls = lines(bytes);
            let k = i % ls.len();
            match m {
                Mutation::DeleteLine(_) => {
                    ls.remove(k);
                }
                Mutation::DuplicateLine(_) => {
                    let l = ls[k].clone();
                    ls.insert(k, l);
                }
                Mutation::ReplaceLine(_, s) => ls[k] = s.clone().into_bytes(),
                Mutation::InsertLine(_, s) => ls.insert(k, s.clone().into_bytes()),
                _ => {}
            }
            *bytes = ls.join(&b'\n');
        }
        _ => {}
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn format_then_parse_round_trips_exactly(t in trace()) {
        let text = format_trace(&t);
        let back = parse_trace(&text, "prop.csv", &ReadOptions::default())
            .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        prop_assert_eq!(&back.meta, &t.meta);
        prop_assert_eq!(bits(&back), bits(&t));
        prop_assert_eq!(back, t);
    }

    #[test]
    fn arbitrary_bytes_never_panic(
        bytes in prop_oneof![
            prop::collection::vec(any::<u8>(), 0..600),
            "(# [a-z]{1,3} = [0-9a-z]{0,4}\n){0,2}(time_s|time_ms|position_m|throttle_u|p_h1_barg|t|x)([,;\t](time_s|position_mm|throttle_u|velocity_m_s|p_p1_bar|x)){0,4}\r?\n([-0-9.,;\te+a-z\"]{0,30}\r?\n){0,8}"
                .prop_map(String::into_bytes),
        ]
    ) {
        let text = String::from_utf8_lossy(&bytes);
        check(parse_trace(&text, "fuzz.csv", &ReadOptions::default()));
    }

    #[test]
    fn mutated_valid_files_never_panic(
        t in trace(),
        ms in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut bytes = format_trace(&t).into_bytes();
        for m in &ms {
            apply(&mut bytes, m);
        }
        let text = String::from_utf8_lossy(&bytes);
        check(parse_trace(&text, "fuzz.csv", &ReadOptions::default()));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The same round trip through the file system (atomic write, read).
    #[test]
    fn write_then_read_round_trips_exactly(t in trace()) {
        let dir = tempfile::tempdir().map_err(|e| TestCaseError::fail(e.to_string()))?;
        let path = dir.path().join("trace.csv");
        write_trace(&path, &t).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut back = read_trace(&path, &ReadOptions::default())
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back.source, &path.display().to_string());
        back.source = t.source.clone();
        prop_assert_eq!(bits(&back), bits(&t));
        prop_assert_eq!(back, t);
    }
}
