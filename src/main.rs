//! The `pneuhyd` command-line tool; see `pneuhyd --help`.
//!
//! The commands (`cli/`) belong to the binary, not to the library's API. They name the
//! library's modules as `crate::…`, as the library's own code does, through the imports
//! below.

use pneuhyd::{
    calibrate, design, error, experiment, export, fit, input_file, law, limits, model, numfmt,
    params, plan, population, record, rig_file, scenarios, simulate, synth, thermal, trace,
};

mod cli;

fn main() {
    keep_freed_memory();
    std::process::exit(cli::main());
}

/// Tells glibc's allocator to keep freed memory for reuse. A fit allocates and frees
/// Jacobians and residual blocks of a few MB on every iteration; by default glibc maps
/// the larger ones afresh and returns freed memory at the heap's top to the kernel, so
/// each iteration pays page faults for memory it just gave back (17,000 minor faults
/// and 0.07–0.10 s of kernel time in a 0.3 s fit; with these settings 8,000 and
/// 0.02–0.05 s, and the fit about 10 % faster, BENCHMARKS.md). Blocks up to 32 MB (the
/// largest threshold glibc accepts) come from the heap; larger ones are still mapped and
/// returned, so a big trace's peak memory is unchanged. Other C libraries are left alone.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: `mallopt` only sets the allocator's parameters, and runs before any other
    // thread exists; a refused value (it returns 0) leaves glibc's default in place.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 16 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
