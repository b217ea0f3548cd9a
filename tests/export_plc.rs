//! The C export of a `sequence` law (docs/export.md), compiled with gcc, runs in closed
//! loop against the simulator ([`Plant`]) through a small harness program (one
//! controller cycle per line on a pipe: the cycle period, the reading, enable), and gives
//! the same throttle command trace as the Rust law ([`LawState`] sampled at the same
//! cycle instants, counted from the rise of enable as the block's own clock counts them)
//! to 1e-12, the same stop, and the run's direction valve while enabled (0 while not).
//! (The ST export is printed from the same description; `blark` parses it in
//! python/tests/test_plc.py.)

use crate::cli;

use pneuhyd::experiment::Experiment;
use pneuhyd::law::LawState;
use pneuhyd::model::Y;
use pneuhyd::params::Rig;
use pneuhyd::plant::Plant;
use pneuhyd::simulate::{SimOptions, Start};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

const RATE_HZ: f64 = 1000.0;

const HARNESS: &str = r#"
#include <stdio.h>
#include "law.h"
/* One cycle per input line "dt y enable"; prints the throttle command with 17 digits
   and the direction valve's command. */
int main(void) {
    pneuhyd_law_state s;
    double dt, y, u;
    int enable;
    pneuhyd_law_init(&s);
    while (scanf("%lf %lf %d", &dt, &y, &enable) == 3) {
        u = pneuhyd_law_cycle(&s, dt, y, enable != 0);
        printf("%.17g %d\n", u, s.valve_cmd);
        fflush(stdout);
    }
    return 0;
}
"#;

/// Exports `exp_text` with `pneuhyd export c` and compiles the harness with gcc.
fn build_harness(dir: &Path, exp_text: &str) -> std::path::PathBuf {
    let exp = dir.join("design.toml");
    std::fs::write(&exp, exp_text).unwrap();
    let header = dir.join("law.h");
    let code = cli::run_from([
        "pneuhyd",
        "export",
        "c",
        exp.to_str().unwrap(),
        "--out",
        header.to_str().unwrap(),
    ])
    .unwrap();
    assert_eq!(code, 0);
    std::fs::write(dir.join("harness.c"), HARNESS).unwrap();
    let exe = dir.join("harness");
    let out = Command::new("gcc")
        .args(["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(&exe)
        .arg(dir.join("harness.c"))
        .current_dir(dir)
        .output()
        .expect("gcc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// One closed-loop run: each cycle reads the position, asks the controller for the
/// throttle and valve commands, holds them until the next cycle.
struct Run {
    u: Vec<f64>,
    valve: Vec<i32>,
    y: Vec<f64>,
}

/// A controller cycle: (cycle, reading, enable) → (throttle command, valve command).
type Controller<'a> = dyn FnMut(usize, f64, bool) -> (f64, i32) + 'a;

fn closed_loop(
    rig: &Rig,
    start: Start,
    t_end: f64,
    enable: &dyn Fn(usize) -> bool,
    controller: &mut Controller<'_>,
) -> Run {
    let opts = SimOptions::default();
    let mut plant = Plant::new(rig, start, &opts).unwrap();
    let n = (t_end * RATE_HZ).round() as usize;
    let mut run = Run {
        u: vec![],
        valve: vec![],
        y: vec![],
    };
    for k in 0..=n {
        let y = plant.state()[Y];
        let (u, valve) = controller(k, y, enable(k));
        run.u.push(u);
        run.valve.push(valve);
        run.y.push(y);
        if k < n {
            plant.advance((k + 1) as f64 / RATE_HZ, u, 0.0).unwrap();
        }
    }
    run
}

/// The Rust law at the cycle instants: `LawState` fired with the reading and evaluated
/// at `n · dt`, `n` the cycles since enable rose (restarted from 0 when it rises again),
/// closed while enable is off; the valve is the run's while enabled, 0 while not.
fn rust_law(exp: &Experiment) -> impl FnMut(usize, f64, bool) -> (f64, i32) + '_ {
    let mut law: Option<(LawState, f64)> = None;
    let valve = if exp.run.valve >= 0 { 1 } else { -1 };
    move |_, y, on| {
        if !on {
            law = None;
            return (0.0, 0);
        }
        let (state, n) = law.get_or_insert_with(|| (LawState::new(&exp.law, exp.run.valve), 0.0));
        let t = *n * (1.0 / RATE_HZ);
        *n += 1.0;
        state.fire_due(t, y);
        (state.u(t).0, valve)
    }
}

/// The compiled C law through the harness process: it is given only the cycle period,
/// and keeps its own clock.
fn c_law(child: &mut std::process::Child) -> impl FnMut(usize, f64, bool) -> (f64, i32) {
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    move |_, y, on| {
        writeln!(stdin, "{:?} {y:?} {}", 1.0 / RATE_HZ, on as i32).unwrap();
        stdin.flush().unwrap();
        line.clear();
        stdout.read_line(&mut line).unwrap();
        let (u, valve) = line.trim().split_once(' ').unwrap();
        (u.parse().unwrap(), valve.parse().unwrap())
    }
}

/// The first cycle from which the command stays 0 to the end (the lock), if any.
fn lock_cycle(u: &[f64]) -> Option<usize> {
    let last_open = u.iter().rposition(|&x| x != 0.0)?;
    (last_open + 1 < u.len()).then_some(last_open + 1)
}

fn compare(exp_text: &str, enable: &dyn Fn(usize) -> bool) -> (Run, Run) {
    let dir = tempfile::tempdir().unwrap();
    let exe = build_harness(dir.path(), exp_text);
    let exp = Experiment::from_str_in(exp_text, dir.path()).unwrap();
    let rig = Rig::reference();
    let start = exp.run.start();
    let rust = closed_loop(&rig, start, exp.run.t_end, enable, &mut rust_law(&exp));
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let c = closed_loop(&rig, start, exp.run.t_end, enable, &mut c_law(&mut child));
    // The closure (and with it the harness's stdin) is gone: the harness ends.
    assert!(child.wait().unwrap().success());
    let worst = rust
        .u
        .iter()
        .zip(&c.u)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-12, "throttle commands differ by {worst:e}");
    assert_eq!(rust.valve, c.valve, "the valve commands differ");
    assert_eq!(lock_cycle(&rust.u), lock_cycle(&c.u), "the stop differs");
    let (yr, yc) = (rust.y.last().unwrap(), c.y.last().unwrap());
    assert!((yr - yc).abs() <= 1e-9, "final positions {yr} and {yc}");
    (rust, c)
}

/// The designed law of the standard target (what `pneuhyd design --y0 0.02 --y-op 0.13
/// --tol 5e-5 --t-c 0.03 --horizon 3` writes): the same commands and the same stop; on
/// the PLC's 1 kHz cycle the load still locks within a few tolerances of the target.
#[test]
fn the_c_export_of_a_designed_law_runs_like_the_rust_law_in_closed_loop() {
    let target = pneuhyd::design::Target {
        y0: 0.02,
        y_op: 0.13,
        tol: 5e-5,
        t_c: 0.03,
        horizon: 3.0,
        valve: 1,
        chambers: pneuhyd::simulate::Chambers::Settled,
    };
    let d = pneuhyd::design::design(
        &Rig::reference(),
        &pneuhyd::design::Uncertainty::None,
        &pneuhyd::design::DesignRequest::new(target),
    )
    .unwrap();
    let text = pneuhyd::design::report::design_toml(&d);
    let (rust, _) = compare(&text, &|_| true);
    let lock = lock_cycle(&rust.u).expect("the law closes the throttle");
    assert!(lock < rust.u.len() - 500, "locked at cycle {lock}");
    let y_end = *rust.y.last().unwrap();
    assert!((y_end - 0.13).abs() < 5e-4, "sampled law ends at {y_end}");
}

/// A retracting law with a time step after a position step, a step that fires during
/// the previous ramp, an opening that jumps (ramp 0), and a disable/re-enable while the
/// load creeps (a disable closes at once; at full speed the oil would cavitate): on
/// re-enable every step whose trigger already passed fires in the same cycle, in order.
#[test]
fn edge_cases_of_the_state_machine_agree_between_c_and_rust() {
    let text = r#"
[law]
kind = "sequence"
t_c = 0.03

[[law.step]]
at_t = 0.0
u = 0.5
ramp = 0.6

[[law.step]]
at_y = 0.44
u = 0.2
ramp = 0.1

[[law.step]]
at_t = 0.9
u = 0.1
ramp = 0.0

[[law.step]]
at_y = 0.40
u = 0.0
ramp = 0.05

[run]
y0 = 0.45
valve = -1
t_end = 3.0
"#;
    let off = |k: usize| !(1200..1230).contains(&k);
    let (rust, _) = compare(text, &off);
    // Disabled cycles command 0.
    assert!((1200..1230).all(|k| rust.u[k] == 0.0));
    // The retract valve while enabled, the rest state (0) while not.
    assert!((1200..1230).all(|k| rust.valve[k] == 0));
    assert!(rust.valve[..1200]
        .iter()
        .chain(&rust.valve[1230..])
        .all(|&v| v == -1));
    // Re-enabled (cycle 1230, t = 0) below the first position level: steps 1 and 2
    // fire in the same cycle, so the opening ramps from 0 to step 2's 0.2 over 0.1 s;
    // step 3 (at_t = 0.9) then waits for 0.9 s after the re-enable.
    assert_eq!(rust.u[1230], 0.0);
    assert!((rust.u[1231] - 0.2 * 0.001 / 0.1).abs() < 1e-12);
    // (t = 2.13 - 1.23 rounds to either side of 0.9, so look one cycle around it.)
    assert_eq!(rust.u[2129], 0.2);
    assert_eq!(rust.u[2131], 0.1);
    // Step 4 closes the throttle as the load passes 0.40 m moving down, and it stays;
    // closing from the 0.1 creep over 50 ms, the load travels about 0.3 mm more
    // (about half the creep speed of 12 mm/s for 50 ms).
    let lock = lock_cycle(&rust.u).expect("locks");
    let y_end = *rust.y.last().unwrap();
    let crossing = rust
        .y
        .iter()
        .position(|&y| y <= 0.40)
        .expect("crosses 0.40");
    assert!(rust.u[crossing - 1] == 0.1 && rust.u[crossing + 1] < 0.1);
    assert!(
        (crossing + 50..=crossing + 51).contains(&lock),
        "{crossing} {lock}"
    );
    assert!(y_end < 0.40 && y_end > 0.3995, "{y_end}");
}
