use super::*;
use std::path::Path;

const SRC: &str = "data/run1.csv";

fn parse(text: &str) -> Result<Trace, InputError> {
    parse_trace(text, SRC, &ReadOptions::default())
}

fn parse_map(text: &str, map: &str) -> Result<Trace, InputError> {
    let opts = ReadOptions {
        p_0: 1.013e5,
        map: ColumnMap::parse(map).expect("valid map"),
        ..ReadOptions::default()
    };
    parse_trace(text, SRC, &opts)
}

/// Asserts an error at line `line` of the file about the column (or channel) named
/// `column`, read from its place; and that the one-line message shows the place in front
/// (`file:line: `), names the column and says `also`.
#[track_caller]
fn assert_err(r: Result<Trace, InputError>, line: usize, column: &str, also: &str) -> InputError {
    let e = r.expect_err("expected an error");
    assert_eq!((e.file(), e.line()), (Some(SRC), Some(line)), "{e}");
    assert_eq!(e.key(), Some(column), "{e}");
    let m = &e.to_string();
    assert_eq!(*m, format!("{SRC}:{line}: {}", e.what));
    assert!(m.contains(&format!("'{column}'")), "no '{column}' in: {m}");
    assert!(m.contains(also), "no '{also}' in: {m}");
    assert!(!m.contains('\n'), "multi-line message: {m}");
    e
}

/// The field (from 1) an error points at.
#[track_caller]
fn field_of(e: InputError) -> usize {
    e.column()
        .unwrap_or_else(|| panic!("no column in the place of: {e}"))
}

const GOOD: &str =
    "# valve = 1\n# y0 = 0.02\ntime_s,position_m,throttle_u\n0,0.02,0\n0.001,0.0201,0.5\n";

#[test]
fn reads_a_simple_file() {
    let t = parse(GOOD).unwrap();
    assert_eq!(t.source, SRC);
    assert_eq!(t.time, vec![0.0, 0.001]);
    assert_eq!(t.position, vec![0.02, 0.0201]);
    assert_eq!(t.throttle, Some(vec![Some(0.0), Some(0.5)]));
    assert_eq!(t.velocity, None);
    assert_eq!(t.meta("y0"), Some("0.02"));
    assert_eq!(t.meta_f64("y0").unwrap(), Some(0.02));
    assert_eq!(t.meta_f64("nope").unwrap(), None);
    assert_eq!(t.valve().unwrap(), 1);
    assert_eq!(t.len(), 2);
    assert!(!t.is_empty());
    assert!(t.validate().is_ok());
}

#[test]
fn malformed_number() {
    let text = "# rig = A\ntime_s,position_mm\n0,1\n0.1,abc\n";
    let e = assert_err(parse(text), 4, "position_mm", "'abc' is not a number");
    assert_eq!(field_of(e), 2);
}

#[test]
fn nan_and_inf_are_rejected() {
    let text = "time_s,position_m,p_h1_pa\n0,0,1e5\n0.1,0,NaN\n";
    assert_err(parse(text), 3, "p_h1_pa", "'NaN' is not a finite number");
    let text = "time_s,position_m\n0,0\n0.1,inf\n";
    assert_err(parse(text), 3, "position_m", "'inf' is not a finite number");
    let text = "time_s,position_m\n-infinity,0\n";
    assert_err(parse(text), 2, "time_s", "not a finite number");
    let text = "time_s,position_m,p_h1_bar\n0,0,1e304\n";
    assert_err(parse(text), 2, "p_h1_bar", "out of range");
}

#[test]
fn empty_required_values() {
    let text = "time_s,position_m,velocity_m_s\n0,0,\n,0.1,\n";
    assert_err(parse(text), 3, "time_s", "empty value");
    let text = "time_s,position_m\n0,0\n0.1, \n";
    assert_err(parse(text), 3, "position_m", "empty value");
}

#[test]
fn times_must_strictly_increase() {
    let text = "# a = b\ntime_ms,position_m\n0,0\n2,0\n1,0\n";
    assert_err(
        parse(text),
        5,
        "time_ms",
        "is before the previous row's '2' (line 4)",
    );
    let text = "time_s,position_m\n0,0\n0.5,0\n0.5,0\n";
    assert_err(parse(text), 4, "time_s", "repeats");
}

#[test]
fn missing_required_columns() {
    let text = "# valve = -1\nposition_m,throttle_u\n0,0\n";
    assert_err(
        parse(text),
        2,
        "time",
        "expected a column named time_s or time_ms",
    );
    let text = "time_s;throttle_u\n0;0\n";
    assert_err(parse(text), 1, "position", "position_m or position_mm");
}

#[test]
fn throttle_outside_unit_interval() {
    let text = "time_s,position_m,throttle_u\n0,0,0\n0.1,0,1.5\n";
    assert_err(
        parse(text),
        3,
        "throttle_u",
        "outside the relative opening range [0, 1]",
    );
    let text = "time_s,position_m,throttle_u\n0,0,-0.01\n";
    assert_err(parse(text), 2, "throttle_u", "outside");
}

#[test]
fn wrong_number_of_fields() {
    let text = "time_s,position_m,p_h1_pa\n0,0,1e5\n0.1,0\n";
    assert_err(
        parse(text),
        3,
        "p_h1_pa",
        "the row has 2 fields, the header has 3",
    );
    let text = "time_s,position_m,p_h1_pa\n0,0,1e5,7\n";
    // The extra field has no column name: the place is its field number.
    let e = parse(text).unwrap_err();
    assert_eq!(
        (e.line(), e.column(), e.key()),
        (Some(2), Some(4), None),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(
            "data/run1.csv:2: the row has 4 fields but the header has 3 (last column 'p_h1_pa')"
        ),
        "{e}"
    );
}

#[test]
fn bad_unit_suffixes_are_errors() {
    let text = "time_s,position_m,p_h1_psi\n0,0,1\n";
    assert_err(parse(text), 1, "p_h1_psi", "p_h1_pa, p_h1_bar or p_h1_barg");
    let text = "# x = 1\ntime,position_m\n0,0\n";
    assert_err(parse(text), 2, "time", "has no unit suffix");
    let text = "time_s,position_cm\n0,0\n";
    assert_err(parse(text), 1, "position_cm", "unknown unit suffix 'cm'");
    let text = "time_s,position_m,velocity_mm_s\n0,0,0\n";
    assert_err(parse(text), 1, "velocity_mm_s", "velocity_m_s");
}

#[test]
fn duplicate_columns_are_errors() {
    let text = "time_s,position_m,time_ms\n0,0,0\n";
    let e = assert_err(parse(text), 1, "time_ms", "duplicates column 'time_s'");
    assert_eq!(field_of(e), 3);
    let text = "time_s,p_p1_pa,position_m,p_p1_bar\n0,1e5,0,1\n";
    assert_err(parse(text), 1, "p_p1_bar", "duplicates column 'p_p1_pa'");
}

#[test]
fn no_data_rows() {
    let text = "# rig = A\ntime_s,position_m\n\n\n";
    assert_err(parse(text), 2, "time_s", "no data rows");
    let e = parse("").unwrap_err();
    assert!(
        e.to_string().starts_with("data/run1.csv:1: no header row"),
        "{e}"
    );
    assert!(e.to_string().contains("'time_s"), "{e}");
}

#[test]
fn blank_line_inside_data() {
    let text = "time_s,position_m\n0,0\n\n0.1,0\n";
    assert_err(parse(text), 3, "time_s", "blank line between data rows");
}

#[test]
fn quoting_errors_name_the_column() {
    let text = "time_s,position_m\n0,\"0.1\n";
    let e = assert_err(parse(text), 2, "position_m", "unterminated quote");
    assert_eq!(field_of(e), 2);
    let text = "time_s,position_m\n\"0\"x,0\n";
    assert_err(parse(text), 2, "time_s", "text after a closing quote");
}

#[test]
fn metadata_errors() {
    let e = parse("# valve = 1\n# valve = -1\ntime_s,position_m\n0,0\n").unwrap_err();
    assert_eq!((e.line(), e.key()), (Some(2), Some("valve")), "{e}");
    assert!(
        e.to_string()
            .starts_with("data/run1.csv:2: metadata key 'valve' given twice (first on line 1)"),
        "{e}"
    );
    let e = parse("# = 3\ntime_s,position_m\n0,0\n").unwrap_err();
    assert_eq!((e.file(), e.line()), (Some(SRC), Some(1)), "{e}");
    assert!(
        e.to_string()
            .starts_with("data/run1.csv:1: metadata line has an empty key"),
        "{e}"
    );
    let t = parse("# valve = 2\n# y0 = abc\ntime_s,position_m\n0,0\n").unwrap();
    let e = t.valve().unwrap_err();
    assert_eq!(
        (e.file(), e.line(), e.key()),
        (Some(SRC), None, Some("valve"))
    );
    assert!(
        e.to_string().contains(SRC) && e.to_string().contains("'valve'"),
        "{e}"
    );
    let e = t.meta_f64("y0").unwrap_err();
    assert_eq!((e.file(), e.key()), (Some(SRC), Some("y0")));
    assert!(
        e.to_string().contains(SRC) && e.to_string().contains("'y0'"),
        "{e}"
    );
    let t = parse("# valve = -1\ntime_s,position_m\n0,0\n").unwrap();
    assert_eq!(t.valve().unwrap(), -1);
    let t = parse("# just a comment\ntime_s,position_m\n0,0\n").unwrap();
    assert!(t.meta.is_empty());
    assert_eq!(t.valve().unwrap(), 1);
    assert_eq!(t.chambers().unwrap(), Chambers::Settled);
    let t = parse("# chambers = reversed\ntime_s,position_m\n0,0\n").unwrap();
    assert_eq!(t.chambers().unwrap(), Chambers::Reversed);
    let t = parse("# chambers = open\ntime_s,position_m\n0,0\n").unwrap();
    let e = t.chambers().unwrap_err();
    assert_eq!((e.file(), e.key()), (Some(SRC), Some("chambers")));
    assert!(
        e.to_string().starts_with(SRC)
            && e.to_string().contains("'chambers' = 'open'")
            && e.to_string().contains("settled, reversed, exhausted"),
        "{e}"
    );
}

#[test]
fn bom_crlf_trailing_blanks_and_units() {
    let text = "\u{feff}# p = 1\r\ntime_ms,position_mm,p_h1_barg,p_h2_bar,p_p1_pa\r\n0,20,1,2,3e5\r\n10,21,,2.5,\r\n\r\n\r\n";
    let t = parse(text).unwrap();
    assert_eq!(t.meta, vec![("p".to_string(), "1".to_string())]);
    assert_eq!(t.time, vec![0.0, 0.01]);
    assert_eq!(t.position, vec![0.02, 0.021]);
    assert_eq!(t.p_h1, Some(vec![Some(1e5 + 1.013e5), None]));
    assert_eq!(t.p_h2, Some(vec![Some(2e5), Some(2.5e5)]));
    assert_eq!(t.p_p1, Some(vec![Some(3e5), None]));
}

#[test]
fn delimiters_are_detected() {
    let t = parse("time_s;position_m;velocity_m_s\n0;0,5;1\n1;1;\n").unwrap();
    assert_eq!(t.position, vec![0.5, 1.0], "decimal comma with ';'");
    assert_eq!(t.velocity, Some(vec![Some(1.0), None]));
    let t = parse("time_s\tposition_m\tp_p2_pa\n0\t0.5\t1e5\n").unwrap();
    assert_eq!(t.p_p2, Some(vec![Some(1e5)]));
    let t = parse("\"time_s\" , \"position_m\"\n 0 , \"0.25\" \n").unwrap();
    assert_eq!(t.position, vec![0.25]);
}

#[test]
fn extra_columns_and_case_are_tolerated() {
    let t = parse("Time_S,temp_C,POSITION_MM,timestamp,,p_h10_pa\n0,25,1,x,,y\n").unwrap();
    assert_eq!(t.time, vec![0.0]);
    assert_eq!(t.position, vec![0.001]);
}

#[test]
fn column_map_overrides_names() {
    let text = "t;cmd;pos;PH1;time_s\n0;0;20;1;5\n10;0,5;21;;6\n";
    let t = parse_map(text, "time=t:ms,throttle=cmd,position=pos:mm,p_h1=PH1:barg").unwrap();
    assert_eq!(t.time, vec![0.0, 0.01]);
    assert_eq!(t.throttle, Some(vec![Some(0.0), Some(0.5)]));
    assert_eq!(t.position, vec![0.02, 0.021]);
    assert_eq!(t.p_h1, Some(vec![Some(2.013e5), None]));
    // A mapped channel ignores by-name look-alikes, even badly suffixed ones.
    let t = parse_map("t,position_m,time_h\n1,2,3\n", "time=t").unwrap();
    assert_eq!(t.time, vec![1.0]);
    // Errors in mapped columns name the column as in the file.
    assert_err(
        parse_map("t,pos\n0,x\n", "time=t,position=pos"),
        2,
        "pos",
        "'x' is not a number",
    );
    assert_err(
        parse_map("t,pos\n0,0\n", "time=T,position=p"),
        1,
        "p",
        "map entry 'position=p'",
    );
    assert_err(
        parse_map("t,pos\n0,0\n", "time=t"),
        1,
        "position",
        "no column",
    );
    assert_err(
        parse_map("t,t,pos\n0,0,0\n", "time=t,position=pos"),
        1,
        "t",
        "appears 2 times",
    );
}

#[test]
fn column_map_errors_name_the_entry() {
    for (map, also) in [
        (
            "time=t:h",
            "map entry 'time=t:h': unit 'h' is not allowed for channel 'time' (expected s or ms)",
        ),
        (
            "tiem=t",
            "map entry 'tiem=t': unknown channel 'tiem' (did you mean 'time'?)",
        ),
        (
            "position",
            "map entry 'position': expected CHANNEL=COLUMN[:UNIT]",
        ),
        ("time=:ms", "map entry 'time=:ms': the column name is empty"),
        (
            "time=a,time=b",
            "map entry 'time=b': channel 'time' is already mapped by entry 'time=a'",
        ),
        (
            "time=a,position=a:mm",
            "column 'a' is already mapped to channel 'time'",
        ),
        ("throttle=cmd:pct", "expected u"),
        ("p_h1=x:psi", "expected pa, bar or barg"),
    ] {
        let e = ColumnMap::parse(map).unwrap_err();
        assert!(e.to_string().contains(also), "{map}: {e}");
        // The place names the entry as written, so a caller can point at it.
        let entry = e.key().expect("the entry");
        assert!(map.split(',').any(|m| m.trim() == entry), "{map}: {entry}");
    }
    let m = ColumnMap::parse(" time = a:b:MS , ,p_p2=x ").unwrap();
    assert_eq!(m.get(Channel::Time).unwrap().column, "a:b");
    assert_eq!(m.get(Channel::Time).unwrap().unit, Unit::Ms);
    assert_eq!(m.get(Channel::PP2).unwrap().unit, Unit::Pa);
    assert!(ColumnMap::parse("").unwrap().is_empty());
    assert!(ColumnMap::empty().is_empty());
}

fn sample() -> Trace {
    let mut t = Trace::new(
        "sim.csv",
        vec![0.0, 0.001, 0.002],
        vec![0.02, 0.1 + 0.2, -0.0],
    );
    t.throttle = Some(vec![Some(0.0), None, Some(1.0)]);
    t.p_p2 = Some(vec![None, Some(1.013e5), Some(1e-300)]);
    t.set_meta("rig", "A");
    t.set_meta("law", "speed, u_p = 0.5");
    t.set_meta("empty", "");
    t
}

#[test]
fn format_is_the_spec_layout_and_round_trips() {
    let t = sample();
    let text = format_trace(&t);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("# rig = A"));
    assert_eq!(lines.next(), Some("# law = speed, u_p = 0.5"));
    assert_eq!(lines.next(), Some("# empty ="));
    assert_eq!(lines.next(), Some("time_s,throttle_u,position_m,p_p2_pa"));
    assert_eq!(lines.next(), Some("0,0,0.02,"));
    assert_eq!(lines.next(), Some("0.001,,0.30000000000000004,101300"));
    let back = parse_trace(&text, "sim.csv", &ReadOptions::default()).unwrap();
    assert_eq!(back, t);
    assert_eq!(back.position[2].to_bits(), (-0.0f64).to_bits());
}

#[test]
fn write_is_atomic_and_validates() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.csv");
    let t = sample();
    write_trace(&path, &t).unwrap();
    let back = read_trace(&path, &ReadOptions::default()).unwrap();
    assert_eq!(back.source, path.display().to_string());
    assert_eq!(back.time, t.time);
    assert_eq!(back.meta, t.meta);
    let mut bad = t.clone();
    bad.time[2] = 0.0005;
    let e = write_trace(&path, &bad).unwrap_err();
    assert_eq!((e.file(), e.key()), (Some("sim.csv"), Some("time_s")));
    assert!(e.to_string().contains("sample 3: column 'time_s'"), "{e}");
    bad = t.clone();
    bad.set_meta("a=b", "c");
    assert!(write_trace(&path, &bad).is_err());
    bad = t.clone();
    bad.p_p2 = Some(vec![None]);
    assert!(write_trace(&path, &bad).is_err());
    // The old file is intact and no temporary file is left.
    assert_eq!(
        read_trace(&path, &ReadOptions::default()).unwrap().time,
        t.time
    );
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("out.csv")]);
    let out = dir.path().join("no/such/dir/x.csv");
    let e = write_trace(&out, &t).unwrap_err();
    assert_eq!(e.file(), Some(out.display().to_string().as_str()), "{e}");
}

#[test]
fn read_errors_name_the_file() {
    let e = read_trace(Path::new("/nonexistent/run.csv"), &ReadOptions::default()).unwrap_err();
    assert_eq!((e.file(), e.line()), (Some("/nonexistent/run.csv"), None));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/run.csv: cannot read"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.csv");
    std::fs::write(&path, b"time_s,position_m\n0,0\n\xff\n").unwrap();
    let e = read_trace(&path, &ReadOptions::default()).unwrap_err();
    assert_eq!(e.file(), Some(path.display().to_string().as_str()));
    assert_eq!(
        (e.line(), e.what.as_str()),
        (Some(3), "not valid UTF-8 text")
    );
    assert!(
        e.to_string().ends_with("bad.csv:3: not valid UTF-8 text"),
        "{e}"
    );
}

#[test]
fn channel_accessors() {
    let t = sample();
    assert!(t.channel(Channel::Time).is_none());
    assert!(t.channel(Channel::Velocity).is_none());
    assert_eq!(t.channel(Channel::Throttle), t.throttle.as_ref());
    assert_eq!(t.value(Channel::PP2, 1), Some(1.013e5));
    assert_eq!(t.value(Channel::Throttle, 1), None);
    assert_eq!(t.value(Channel::Position, 9), None);
    let names: Vec<&str> = Channel::ALL.iter().map(|c| c.name()).collect();
    assert_eq!(
        names,
        ["time", "throttle", "position", "velocity", "p_h1", "p_h2", "p_p1", "p_p2", "p_s"]
    );
    let cols: Vec<String> = Channel::ALL.iter().map(|c| c.si_column()).collect();
    assert_eq!(
        cols,
        [
            "time_s",
            "throttle_u",
            "position_m",
            "velocity_m_s",
            "p_h1_pa",
            "p_h2_pa",
            "p_p1_pa",
            "p_p2_pa",
            "p_s_pa"
        ]
    );
    assert_eq!(Channel::from_name("P_H2"), Some(Channel::PH2));
}

fn parse_dialect(text: &str, d: Dialect, map: &str) -> Result<Trace, InputError> {
    let opts = ReadOptions {
        map: ColumnMap::parse(map).expect("valid map"),
        dialect: d,
        ..ReadOptions::default()
    };
    parse_trace(text, SRC, &opts)
}

#[test]
fn dialects_read_a_logger_export_like_the_plain_file() {
    let plain = parse(
        "# valve = 1\ntime_s,throttle_u,position_m\n0,0,0.02\n0.001,0.5,0.0201\n0.002,1,0.0203\n",
    )
    .unwrap();
    // A preamble, a comment character, tabs and decimal commas, foreign names.
    let export = "Logger XY 3.1\r\nexported 15.12.2026 = today\r\n# valve = 1\r\n\
                  % channels: t, u, y\r\nt\tu\ty\r\n0\t0\t0,02\r\n% pause\r\n\
                  0,001\t0,5\t0,0201\r\n0,002\t1\t0,0203\r\n";
    let d = Dialect {
        skip_lines: 2,
        comment: Some('%'),
        decimal_comma: true,
        ..Dialect::default()
    };
    let t = parse_dialect(export, d.clone(), "time=t,throttle=u,position=y").unwrap();
    assert_eq!(
        (&t.time, &t.position, &t.throttle),
        (&plain.time, &plain.position, &plain.throttle)
    );
    assert_eq!(t.meta, plain.meta);
    // Without the preamble skipped, the first line is taken for the header.
    let e = parse_dialect(
        export,
        Dialect {
            skip_lines: 0,
            ..d.clone()
        },
        "",
    )
    .unwrap_err();
    assert_eq!(e.line(), Some(1), "{e}");
    assert!(e.to_string().starts_with(&format!("{SRC}:1: ")), "{e}");
    // Messages count lines from the top of the file, skipped ones included.
    let bad = export.replace("0,0201", "0,02x1");
    assert_err(
        parse_dialect(&bad, d, "time=t,throttle=u,position=y"),
        8,
        "y",
        "not a number",
    );

    // A file without a header row, named by --columns, with a forced delimiter.
    let headerless = "0|0|0.02\n0.001|0.5|0.0201\n0.002|1|0.0203\n";
    let d = Dialect {
        delimiter: Some('|'),
        columns: Some(vec![
            "time_s".into(),
            "throttle_u".into(),
            "position_m".into(),
        ]),
        ..Dialect::default()
    };
    let t = parse_dialect(headerless, d, "").unwrap();
    assert_eq!((&t.time, &t.position), (&plain.time, &plain.position));
    // A decimal comma with ',' as the delimiter cannot be told apart: refused.
    let d = Dialect {
        decimal_comma: true,
        ..Dialect::default()
    };
    let e = parse_dialect("time_s,position_m\n0,0.02\n", d, "").unwrap_err();
    assert!(e.to_string().contains("`decimal_comma`"), "{e}");
}
