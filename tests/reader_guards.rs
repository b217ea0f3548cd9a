//! The binary trace readers under damage (docs/limits.md, docs/formats.md): files written
//! by the third-party writers (asammdf, nptdms; tests/data/formats/make_fixtures.py) with
//! a field changed, and MAT files built byte by byte where no writer makes them (20,000
//! nested structs, a decompression bomb). Each is refused with exit 2 and one line
//! naming the file, within a memory limit the process runs under (`prlimit --as` of
//! 256 MB, a quarter of what one of these files used to take or more), and a
//! batch that holds them gives each its error row and fits the rest.

use crate::robust;

use pneuhyd::trace::{read_trace, Channel, ColumnMap, ReadOptions};
use robust::{run_in, Outcome};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

const MF4_MAP: &str = "position=slow/pos,throttle=cmd,p_h1=P_H1,p_h2=P_H2,p_p1=P_P1,p_p2=P_P2";
const TDMS_MAP: &str = "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar,\
                        p_h2=Rig T/P_H2:bar,p_p1=Rig T/P_P1:bar,p_p2=Rig T/P_P2:bar";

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

fn u64_at(b: &[u8], at: usize) -> usize {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize
}

fn set_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

/// `pneuhyd ARGS` under an address-space limit of `limit_mb` (prlimit), in `dir`.
fn run_limited(dir: &Path, limit_mb: u64, args: &[&str]) -> Outcome {
    let o = Command::new("prlimit")
        .arg(format!("--as={}", limit_mb << 20))
        .arg("timeout")
        .args(["-s", "KILL", "120"])
        .arg(robust::bin())
        .args(args)
        .current_dir(dir)
        .env("RUST_BACKTRACE", "0")
        // glibc reserves 64 MiB of address space for each thread's malloc arena as the
        // thread first allocates; under an address-space limit that counts the
        // reservations, not what the reader holds, and whether the progress or pool
        // threads have allocated yet varies from run to run. One arena makes the limit
        // measure the reader.
        .env("MALLOC_ARENA_MAX", "1")
        .output()
        .expect("prlimit runs");
    Outcome {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// Exit 2 with one `pneuhyd: error:` line that names `file` and says `why`, and no output.
fn refused(o: &Outcome, dir: &Path, file: &str, why: &str) {
    assert_eq!(o.code, 2, "{file}: {o:?}");
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{file}: {o:?}");
    assert!(
        lines[0].starts_with("pneuhyd: error: ") && lines[0].contains(file),
        "{o:?}"
    );
    assert!(
        lines[0].contains(why),
        "{file}: expected '{why}' in {}",
        lines[0]
    );
    assert!(!dir.join("f.json").exists(), "{file}: output written");
}

fn fit_args<'a>(file: &'a str, map: &'a str) -> Vec<&'a str> {
    let mut a = vec!["fit", file, "--free", "c_eta", "--out", "f.json"];
    if !map.is_empty() {
        a.extend(["--map", map]);
    }
    a
}

/// The offsets of the first data group, its channel group and that group's first
/// channel in an MDF4 file (HD link 0, DG link 1, CG link 1).
fn mdf4_blocks(b: &[u8]) -> (usize, usize, usize) {
    let dg = u64_at(b, 64 + 24);
    let cg = u64_at(b, dg + 24 + 8);
    let cn = u64_at(b, cg + 24 + 8);
    (dg, cg, cn)
}

/// asammdf's twin.mf4 with one field changed per case: what the crate panicked on.
fn damaged_mdf4() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let good = std::fs::read(data("twin.mf4")).unwrap();
    let (dg, cg, cn) = mdf4_blocks(&good);
    let len = good.len() as u64;
    let with = |f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.clone();
        f(&mut b);
        b
    };
    vec![
        (
            "dg_past_end.mf4",
            with(&|b| set_u64(b, 64 + 24, len + 4096)),
            "outside the file",
        ),
        (
            "cn_next_past_end.mf4",
            with(&|b| set_u64(b, cn + 24, len + 64)),
            "outside the file",
        ),
        (
            "cn_name_max.mf4",
            with(&|b| set_u64(b, cn + 24 + 16, u64::MAX)),
            "past the end of the file",
        ),
        (
            "cn_conversion_max.mf4",
            with(&|b| set_u64(b, cn + 24 + 32, u64::MAX)),
            "past the end of the file",
        ),
        (
            "cg_record_size_0.mf4",
            with(&|b| {
                b[dg + 56] = 0;
                b[cg + 96..cg + 104].fill(0);
            }),
            "records of 0 bytes",
        ),
        (
            "cn_loops.mf4",
            with(&|b| set_u64(b, cn + 24, cn as u64)),
            "loop",
        ),
    ]
}

#[test]
fn damaged_mdf4_files_are_one_line_each_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    for (name, bytes, why) in damaged_mdf4() {
        std::fs::write(d.path().join(name), &bytes).unwrap();
        let o = run_limited(d.path(), 256, &fit_args(name, MF4_MAP));
        refused(&o, d.path(), name, why);
        let r = std::panic::catch_unwind(|| read_trace(&d.path().join(name), &opts(MF4_MAP)));
        assert!(matches!(r, Ok(Err(_))), "{name}: {r:?}");
    }
}

/// MDF 4.00 and DZ blocks (deflate, transposed deflate) as asammdf writes them read to
/// the very trace twin.mf4 gives.
#[test]
fn mdf4_version_4_00_and_compressed_blocks_read_like_the_plain_file() {
    let plain = read_trace(&data("twin.mf4"), &opts(MF4_MAP)).unwrap();
    for name in ["twin_v400.mf4", "twin_dz.mf4", "twin_dz_transposed.mf4"] {
        let bytes = std::fs::read(data(name)).unwrap();
        let has_dz = bytes.windows(4).any(|w| w == b"##DZ");
        assert_eq!(
            has_dz,
            name.contains("dz"),
            "{name}: the fixture is what it says"
        );
        let t = read_trace(&data(name), &opts(MF4_MAP)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(t.time, plain.time, "{name}");
        for c in Channel::ALL {
            assert_eq!(t.channel(c), plain.channel(c), "{name}: {c}");
        }
        assert_eq!(t.meta("rig"), plain.meta("rig"), "{name}");
    }
    // A DZ block whose data is damaged is refused, with the block named.
    let mut b = std::fs::read(data("twin_dz.mf4")).unwrap();
    let at = b.windows(4).position(|w| w == b"##DZ").unwrap();
    for x in &mut b[at + 60..at + 200] {
        *x ^= 0x5a;
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("dz.mf4"), &b).unwrap();
    let e = read_trace(&d.path().join("dz.mf4"), &opts(MF4_MAP)).unwrap_err();
    assert!(
        e.to_string()
            .contains(&format!("compressed (DZ) block at byte {at}")),
        "{e}"
    );
}

/// A MAT miMATRIX element: tag and data padded to 8 bytes.
fn element(ty: u32, data: &[u8]) -> Vec<u8> {
    let mut e = ty.to_le_bytes().to_vec();
    e.extend_from_slice(&(data.len() as u32).to_le_bytes());
    e.extend_from_slice(data);
    while !e.len().is_multiple_of(8) {
        e.push(0);
    }
    e
}

fn mat_header() -> Vec<u8> {
    let mut h = format!("{:<116}", "MATLAB 5.0 MAT-file, written by a pneuhyd test").into_bytes();
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&0x0100u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    h
}

/// The fixed part of a 1×1 struct named `s` with the one field `f` (before the field's
/// own element).
fn struct_head() -> Vec<u8> {
    let mut d = element(6, &[2, 0, 0, 0, 0, 0, 0, 0]); // miUINT32 flags: mxSTRUCT_CLASS
    d.extend(element(5, &[1, 0, 0, 0, 1, 0, 0, 0])); // miINT32 dims 1x1
    d.extend(element(1, b"s")); // miINT8 name
    d.extend(element(5, &8u32.to_le_bytes())); // field name length
    d.extend(element(1, b"f\0\0\0\0\0\0\0")); // field names
    d
}

/// `depth` structs nested in one another around a 1×1 double, as one MAT file; built
/// from the inside out by lengths only (no copying of the inner bytes per level).
fn nested_mat(depth: usize) -> Vec<u8> {
    let mut leaf = element(6, &[6, 0, 0, 0, 0, 0, 0, 0]); // mxDOUBLE_CLASS
    leaf.extend(element(5, &[1, 0, 0, 0, 1, 0, 0, 0]));
    leaf.extend(element(1, b"x"));
    leaf.extend(element(9, &1.5f64.to_le_bytes()));
    let head = struct_head();
    // Length of the data of the element at each level, innermost last.
    let mut lens = vec![leaf.len()];
    for _ in 0..depth {
        let inner = *lens.last().unwrap();
        lens.push(head.len() + 8 + inner);
    }
    let mut out = mat_header();
    for level in (1..=depth).rev() {
        out.extend_from_slice(&14u32.to_le_bytes());
        out.extend_from_slice(&(lens[level] as u32).to_le_bytes());
        out.extend_from_slice(&head);
    }
    out.extend_from_slice(&14u32.to_le_bytes());
    out.extend_from_slice(&(leaf.len() as u32).to_le_bytes());
    out.extend_from_slice(&leaf);
    out
}

#[test]
fn a_mat_struct_nested_20000_deep_is_refused_not_a_stack_overflow() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("deep.mat"), nested_mat(20_000)).unwrap();
    let o = run_in(d.path(), &fit_args("deep.mat", ""), 60);
    refused(&o, d.path(), "deep.mat", "nested more than 32 levels");
    // A few levels are read (the file then lacks the trace's channels, which is said).
    std::fs::write(d.path().join("shallow.mat"), nested_mat(3)).unwrap();
    let e = read_trace(&d.path().join("shallow.mat"), &ReadOptions::default()).unwrap_err();
    assert!(!e.to_string().contains("nested"), "{e}");
}

/// A compressed MAT variable: miCOMPRESSED around `inner` (a whole element), zlib-deflated
/// from a stream so that the test never holds the inflated bytes.
fn compressed(write_inner: impl FnOnce(&mut dyn Write)) -> Vec<u8> {
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    write_inner(&mut z);
    let zipped = z.finish().unwrap();
    let mut out = mat_header();
    out.extend_from_slice(&15u32.to_le_bytes());
    out.extend_from_slice(&(zipped.len() as u32).to_le_bytes());
    out.extend_from_slice(&zipped);
    out
}

#[test]
fn mat_decompression_bombs_are_refused_within_the_memory_limit() {
    let d = tempfile::tempdir().unwrap();
    // 500,000,000 uint8 zeros (1 byte each, 8 bytes each as f64): about 0.5 MB zipped.
    let n = 500_000_000u32;
    let bomb = compressed(|w| {
        let mut head = element(6, &[9, 0, 0, 0, 0, 0, 0, 0]); // mxUINT8_CLASS
        head.extend(element(5, &[1u32.to_le_bytes(), n.to_le_bytes()].concat()));
        head.extend(element(1, b"zeros"));
        let body = head.len() + 8 + n as usize;
        w.write_all(&14u32.to_le_bytes()).unwrap();
        w.write_all(&(body as u32).to_le_bytes()).unwrap();
        w.write_all(&head).unwrap();
        w.write_all(&2u32.to_le_bytes()).unwrap(); // miUINT8
        w.write_all(&n.to_le_bytes()).unwrap();
        let zeros = vec![0u8; 1 << 20];
        let mut left = n as usize;
        while left > 0 {
            let k = left.min(zeros.len());
            w.write_all(&zeros[..k]).unwrap();
            left -= k;
        }
    });
    assert!(bomb.len() < 1 << 20, "{}", bomb.len());
    std::fs::write(d.path().join("bomb.mat"), &bomb).unwrap();
    let o = run_limited(d.path(), 256, &fit_args("bomb.mat", ""));
    refused(&o, d.path(), "bomb.mat", "docs/limits.md");
    // Refused by what its header declares, before it is inflated: no 500 MB are taken.
    assert!(
        o.stderr
            .contains("inflating and decoding it needs 4500000064 bytes"),
        "{o:?}"
    );
    // A variable that declares 4 GB is refused by its tag, before anything is inflated.
    let liar = compressed(|w| {
        w.write_all(&14u32.to_le_bytes()).unwrap();
        w.write_all(&u32::MAX.to_le_bytes()).unwrap();
        w.write_all(&[0u8; 4096]).unwrap();
    });
    std::fs::write(d.path().join("liar.mat"), &liar).unwrap();
    let o = run_limited(d.path(), 256, &fit_args("liar.mat", ""));
    refused(&o, d.path(), "liar.mat", "docs/limits.md");
    // Field names of a megabyte each, and a table of millions of one-byte names.
    for (file, len, names) in [
        ("long_names.mat", 1u32 << 20, 1usize << 21),
        ("many_names.mat", 1, 50 << 20),
    ] {
        let m = compressed(|w| {
            let mut body = element(6, &[2, 0, 0, 0, 0, 0, 0, 0]);
            body.extend(element(5, &[1, 0, 0, 0, 1, 0, 0, 0]));
            body.extend(element(1, b"s"));
            body.extend(element(5, &len.to_le_bytes()));
            let mut names_el = 1u32.to_le_bytes().to_vec();
            names_el.extend_from_slice(&(names as u32).to_le_bytes());
            w.write_all(&14u32.to_le_bytes()).unwrap();
            w.write_all(&((body.len() + names_el.len() + names) as u32).to_le_bytes())
                .unwrap();
            w.write_all(&body).unwrap();
            w.write_all(&names_el).unwrap();
            w.write_all(&vec![b'a'; names]).unwrap();
        });
        std::fs::write(d.path().join(file), &m).unwrap();
        let o = run_limited(d.path(), 256, &fit_args(file, ""));
        assert_eq!(o.code, 2, "{file}: {o:?}");
        assert_eq!(o.stderr.lines().count(), 1, "{file}: {o:?}");
        assert!(o.stderr.contains("field names"), "{file}: {o:?}");
    }
}

/// nptdms's twin_waveform.tdms with its first lead-in's next_segment_offset at `next`.
fn tdms_with_next_segment(next: u64) -> Vec<u8> {
    let mut b = std::fs::read(data("twin_waveform.tdms")).unwrap();
    assert_eq!(&b[..4], b"TDSm");
    set_u64(&mut b, 12, next);
    b
}

#[test]
fn a_tdms_segment_claiming_exabytes_is_refused_within_the_memory_limit() {
    let d = tempfile::tempdir().unwrap();
    for (name, next) in [("e62.tdms", 1u64 << 62), ("e40.tdms", 1 << 40)] {
        std::fs::write(d.path().join(name), tdms_with_next_segment(next)).unwrap();
        let o = run_limited(d.path(), 256, &fit_args(name, TDMS_MAP));
        refused(&o, d.path(), name, "truncated");
        // The cut-off segment is still parsed for the channel it held.
        assert!(o.stderr.contains("channel 'Rig T/Position'"), "{o:?}");
    }
}

/// A simulated CSV trace of rig `rig` at `path`.
fn good_trace(dir: &Path, name: &str, rig: &str) {
    robust::write_trace(dir, name, &format!("# rig = {rig}\n"));
}

/// One batch holding every kind of damaged file, a FIFO and a dangling link named
/// `*.csv`, and two good traces: each bad file is its own error row, the good ones fit.
#[test]
fn calibrate_gives_each_damaged_file_its_row_and_fits_the_rest() {
    let d = tempfile::tempdir().unwrap();
    let data_dir = d.path().join("data");
    std::fs::create_dir(&data_dir).unwrap();
    good_trace(&data_dir, "A1.csv", "A");
    good_trace(&data_dir, "A2.csv", "A");
    let mut bad: Vec<String> = Vec::new();
    for (name, bytes, _) in damaged_mdf4() {
        std::fs::write(data_dir.join(name), bytes).unwrap();
        bad.push(name.to_string());
    }
    std::fs::write(data_dir.join("deep.mat"), nested_mat(20_000)).unwrap();
    std::fs::write(data_dir.join("e62.tdms"), tdms_with_next_segment(1 << 62)).unwrap();
    std::os::unix::fs::symlink(data_dir.join("gone.csv"), data_dir.join("dangling.csv")).unwrap();
    let fifo = Command::new("mkfifo")
        .arg(data_dir.join("pipe.csv"))
        .status()
        .is_ok_and(|s| s.success());
    bad.extend(["deep.mat", "e62.tdms", "dangling.csv"].map(String::from));
    if fifo {
        bad.push("pipe.csv".into());
    }
    let o = run_limited(
        d.path(),
        4096,
        &["calibrate", "data", "--free", "c_eta", "--out", "out"],
    );
    assert_eq!(o.code, 3, "{o:?}");
    let mut rdr = csv::Reader::from_path(d.path().join("out/summary.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    let col = |k: &str| header.iter().position(|h| h == k).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let row = |f: &str| {
        rows.iter()
            .find(|r| &r[col("file")] == f)
            .unwrap_or_else(|| panic!("{f}: no row in summary.csv"))
    };
    // The good traces are fitted (a noise-free simulation is a "mismatch" by its
    // residuals' whiteness, which is a verdict, not a failure).
    for f in ["A1.csv", "A2.csv"] {
        assert_ne!(&row(f)[col("status")], "failed", "{f}");
        assert!(!row(f)[col("c_eta")].is_empty(), "{f}");
    }
    for f in &bad {
        let r = row(f);
        assert_eq!(&r[col("status")], "failed", "{f}");
        assert!(!r[col("reason")].is_empty(), "{f}");
    }
    if fifo {
        assert!(row("pipe.csv")[col("reason")].contains("not a regular file"));
    }
    assert!(row("deep.mat")[col("reason")].contains("nested more than 32 levels"));
}
