//! `summary.csv`: one row per trace of the batch, sorted by file.
//!
//! Columns: `file, rig, group, status, structure, role, n_samples, y0_m`, then per free parameter (in
//! `--free` order) `NAME, NAME_stderr, NAME_ci95_lo, NAME_ci95_hi` (SI units of the parameter table: the
//! group's joint estimate, repeated on each of its traces), then `rmse_position_m,
//! rmse_p_h1_pa, rmse_p_h2_pa, rmse_p_p1_pa, rmse_p_p2_pa` (this trace; empty where the
//! channel is not measured), `reason` (why the trace failed or the fit did not converge)
//! and `warnings` (plain words, `; `-separated: the trace's, its group's and cross-rig
//! outliers). `status` is the trace's verdict: `ok`, `fitted-with-warnings`, `mismatch`,
//! `not-converged` or `failed` ([`crate::fit::Verdict`]); `structure` the structure its
//! rig was fitted with under `--select` (`base+air+spool`, ...; empty without). Numbers are written in Rust's
//! shortest round-trip form; a missing number is an empty field.

use super::batch::Batch;
use super::fmt::csv_num;
use super::store::Row;
use crate::trace::Channel;

/// The text of summary.csv.
pub fn summary_csv(batch: &Batch) -> String {
    let free = &batch.settings.fit.free;
    let mut header: Vec<String> = [
        "file",
        "rig",
        "group",
        "status",
        "structure",
        "role",
        "n_samples",
        "y0_m",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for p in free {
        header.push(p.clone());
        header.push(format!("{p}_stderr"));
        header.push(format!("{p}_ci95_lo"));
        header.push(format!("{p}_ci95_hi"));
    }
    header.extend(Channel::FITTED.iter().map(|c| c.rmse_column()));
    header.push("reason".into());
    header.push("warnings".into());

    let mut rows: Vec<(&Row, Vec<String>)> = vec![];
    for g in &batch.groups {
        let r = &g.result;
        let mut group_fields = vec![];
        for p in free {
            let est = r
                .fit
                .as_ref()
                .and_then(|f| f.params.iter().find(|x| &x.name == p));
            match est {
                Some(e) => group_fields.extend([
                    csv_num(e.value),
                    csv_num(e.stderr),
                    csv_num(e.ci95[0]),
                    csv_num(e.ci95[1]),
                ]),
                None => group_fields.extend(std::iter::repeat_n(String::new(), 4)),
            }
        }
        let outl: Vec<String> = batch
            .outliers_of(&g.plan.id)
            .into_iter()
            .map(|o| o.text.clone())
            .collect();
        for row in &r.rows {
            let mut f = vec![
                row.file.clone(),
                r.rig.clone().unwrap_or_default(),
                g.plan.id.clone(),
                row.status.word().to_string(),
                r.structure.clone().unwrap_or_default(),
                row.role.clone().unwrap_or_default(),
                row.n_samples.map(|n| n.to_string()).unwrap_or_default(),
                csv_num(row.y0),
            ];
            if row.status == super::store::RowStatus::Failed && r.fit.is_some() {
                // An unreadable trace took no part in its group's fit.
                f.extend(std::iter::repeat_n(String::new(), group_fields.len()));
            } else {
                f.extend(group_fields.iter().cloned());
            }
            for ch in Channel::FITTED {
                f.push(csv_num(row.rmse.get(ch.name()).copied().flatten()));
            }
            f.push(row.reason.clone().unwrap_or_default());
            let mut w: Vec<String> = row.warnings.iter().map(|w| w.text.clone()).collect();
            if row.status != super::store::RowStatus::Failed || r.fit.is_none() {
                w.extend(r.warnings.iter().map(|w| w.text.clone()));
                w.extend(outl.iter().cloned());
            }
            f.push(w.join("; "));
            rows.push((row, f));
        }
    }
    rows.sort_by(|a, b| a.0.file.cmp(&b.0.file));
    let mut wtr = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(vec![]);
    let _ = wtr.write_record(&header);
    for (_, f) in rows {
        let _ = wtr.write_record(&f);
    }
    let bytes = wtr.into_inner().unwrap_or_default();
    String::from_utf8(bytes).unwrap_or_default()
}
