//! The population flags of `calibrate` (`--population`, `--population-from`) and what
//! they run: the fleet's population from the rigs' FIT.json (`crate::population`,
//! docs/fleet.md).

use crate::error::InputError;
use crate::fit::Gate;
use crate::numfmt::sig;
use crate::population::json::PopulationFile;
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct PopulationFlags {
    /// After the per-rig fits, estimate the fleet's population from OUTDIR/groups/*/FIT.json
    /// (each rig's estimates and covariance; log-normal in the log-scaled parameters),
    /// shrink each rig's values towards it, flag the rigs it does not explain (with
    /// --fail-on outlier: exit 3) and write OUTDIR/population.json and the fleet page
    /// OUTDIR/fleet.html. See docs/fleet.md.
    #[arg(long)]
    pub population: bool,
    /// Do not fit: read the FIT.json of these calibrated OUTDIRs (repeatable or
    /// comma-separated: one batch's, or its shards') and write the population to
    /// --out/population.json (and fleet.html). DIR is not needed; --fail-on outlier gates as with
    /// --population. See docs/fleet.md, "Shards".
    #[arg(long, value_name = "OUTDIR", value_delimiter = ',')]
    pub population_from: Vec<PathBuf>,
}

fn say_population(p: &PopulationFile) {
    let n = p.rigs.len();
    say!(
        "population: {} rigs ({} flagged, {} left out), {} parameters, {} covariance, two-stage EM in {} iterations",
        n,
        p.outliers.len(),
        p.excluded.len(),
        p.params.len(),
        p.method.covariance,
        p.method.iterations
    );
    for (name, q) in &p.params {
        let what = if q.log_space { "median" } else { "mean" };
        let spread = if q.log_space { "sd of ln" } else { "sd" };
        let u = if q.unit == "-" {
            String::new()
        } else {
            format!(" {}", q.unit)
        };
        let [mean, mean_lo, mean_hi, sd, sd_lo, sd_hi, shrinkage] =
            crate::calibrate::fleet_page::shown(q);
        say!(
            "  {name}: {what} {mean}{u} [{mean_lo}, {mean_hi}], {spread} {sd} [{sd_lo}, {sd_hi}] over {} rigs, shrinkage {shrinkage}",
            q.n_rigs,
        );
    }
    for rig in &p.outliers {
        let r = &p.rigs[rig];
        let why: Vec<&str> = r
            .outlier
            .parameters
            .iter()
            .map(|o| o.text.as_str())
            .collect();
        say!(
            "  outlier {rig} (d² = {}, p = {}): {}",
            sig(r.outlier.score, 3),
            sig(r.outlier.p_value, 2),
            why.join("; ")
        );
    }
    for e in &p.excluded {
        super::warn(&format!(
            "pneuhyd: population: rig {} left out: {}",
            e.rig, e.why
        ));
    }
    for note in &p.notes {
        super::warn(&format!("pneuhyd: population: {note}"));
    }
}

/// Reads the OUTDIRs, estimates, writes `out/population.json`; the exit status the
/// gates call for (3 when `outlier` is among them and a rig is flagged).
fn estimate_and_write(from: &[PathBuf], out: &Path, gates: &[Gate]) -> Result<i32, InputError> {
    let t0 = std::time::Instant::now();
    let (p, read) = crate::calibrate::fleet_page::estimate_and_write(from, out)?;
    let path = out.join("population.json");
    say_population(&p);
    say!(
        "wrote {} and {} ({} FIT.json read) in {:.2} s (wall)",
        path.display(),
        out.join("fleet.html").display(),
        read,
        t0.elapsed().as_secs_f64()
    );
    if gates.contains(&Gate::Outlier) && !p.outliers.is_empty() {
        say!(
            "exit status 3: outlier ({} of {} rigs; --fail-on outlier, docs/fleet.md)",
            p.outliers.len(),
            p.rigs.len()
        );
        return Ok(3);
    }
    Ok(0)
}

impl PopulationFlags {
    /// `--population-from`: the population alone, no fits (`None` without the flag).
    pub fn standalone(
        &self,
        out: Option<&Path>,
        gates: &[Gate],
    ) -> Option<Result<i32, InputError>> {
        if self.population_from.is_empty() {
            return None;
        }
        Some(match out {
            None => Err(InputError::new(
                "--population-from: give --out, the directory population.json is written to",
            )),
            Some(out) => estimate_and_write(&self.population_from, out, gates),
        })
    }

    /// `--population` after the fits: the batch's exit status, or 3 when the gates call
    /// for it. A population that cannot be estimated (one usable rig, ...) is one line on
    /// stderr; the fits stay written and the batch's status stands (3 if `outlier` gates,
    /// since the check could not run).
    pub fn after_fits(&self, out: &Path, gates: &[Gate], batch_exit: i32) -> i32 {
        if !self.population {
            return batch_exit;
        }
        match estimate_and_write(&[out.to_path_buf()], out, gates) {
            Ok(code) => batch_exit.max(code),
            Err(e) => {
                super::warn(&format!("pneuhyd: {e}"));
                if gates.contains(&Gate::Outlier) {
                    batch_exit.max(3)
                } else {
                    batch_exit
                }
            }
        }
    }
}
