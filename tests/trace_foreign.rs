//! A foreign logger export (tab-separated, own column names, ms / mm / barg, an extra
//! channel) read through a column map must equal its hand-converted SI twin.

use pneuhyd::trace::{read_trace, Channel, ColumnMap, ReadOptions};
use std::path::Path;

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

#[test]
fn foreign_export_equals_its_si_twin() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let map =
        ColumnMap::parse("time=t:ms,throttle=cmd,position=pos:mm,p_h1=PH1:barg,p_h2=PH2:barg")
            .expect("valid map");
    let foreign = read_trace(
        &dir.join("foreign_export.tsv"),
        &ReadOptions {
            p_0: 1.013e5,
            map,
            ..ReadOptions::default()
        },
    )
    .expect("foreign export reads");
    let si = read_trace(&dir.join("foreign_export_si.csv"), &ReadOptions::default())
        .expect("SI twin reads");

    assert_eq!(foreign.len(), 50);
    assert_eq!(foreign.len(), si.len());
    assert_eq!(foreign.meta, si.meta);
    assert_eq!(foreign.meta("rig"), Some("B"));
    assert_eq!(foreign.valve().unwrap(), 1);
    for c in Channel::ALL {
        assert_eq!(foreign.has(c), si.has(c), "channel {c} presence");
        for i in 0..si.len() {
            match (foreign.value(c, i), si.value(c, i)) {
                (Some(a), Some(b)) => assert!(close(a, b), "{c}[{i}]: {a} vs {b}"),
                (None, None) => {}
                (a, b) => panic!("{c}[{i}]: {a:?} vs {b:?}"),
            }
        }
    }
    // The gaps of the export survive as gaps.
    let gaps = si
        .p_h2
        .as_ref()
        .unwrap()
        .iter()
        .filter(|v| v.is_none())
        .count();
    assert!(gaps > 0);
    assert!(foreign.velocity.is_none() && foreign.p_p1.is_none());
}

#[test]
fn foreign_export_without_map_names_the_missing_channel() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/foreign_export.tsv");
    let e = read_trace(&path, &ReadOptions::default()).unwrap_err();
    assert_eq!((e.line(), e.key()), (Some(4), Some("time")), "{e}");
    assert!(e.to_string().contains("foreign_export.tsv:4:"), "{e}");
    assert!(e.to_string().contains("'time'"), "{e}");
}
