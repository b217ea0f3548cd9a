//! Grouping the traces of a batch into fits: one joint fit per `rig` metadata value (or,
//! with `--group-by folder`, per folder); a trace without it is a group of its own.
//!
//! Group ids: the `rig` value, or for an ungrouped trace its file stem (`run3` for
//! `day1/run3.csv`). When a stem is ambiguous — two ungrouped files share it, or it equals
//! a rig name — those files use their relative path without the extension (`day1/run3`)
//! instead, and `file:` plus the full relative path if even that collides. Groups are
//! sorted by id, the traces in a group by path, so the batch is the same on every run.
//!
//! Each group gets a directory name under `OUTDIR/groups/`: the id itself when it is a
//! plain name (letters, digits, `-`, `_`, `.`; at most 64 characters; unique ignoring
//! case), else a cleaned-up form with a hash of the id appended, so any rig name is safe
//! on any file system.

use super::discover::Found;
use super::input::GroupBy;
use crate::hash::fnv1a64;
use std::collections::{BTreeMap, BTreeSet};

/// One group of the batch: the traces of one joint fit.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GroupPlan {
    /// Group id (rig name or file-derived, see the module docs).
    pub id: String,
    /// Directory name under `OUTDIR/groups/`.
    pub dir: String,
    /// The `rig` metadata value shared by the traces, `None` for an ungrouped trace.
    pub rig: Option<String>,
    /// The traces, relative paths in sorted order.
    pub files: Vec<String>,
}

/// Groups discovered files as `--group-by` says: by metadata ([`plan`]) or by folder,
/// where a file in a subfolder of DIR belongs to the rig named by that folder's relative
/// path and a file directly in DIR keeps its metadata grouping.
pub fn plan_by(found: &[Found], by: GroupBy) -> Vec<GroupPlan> {
    match by {
        GroupBy::Metadata => plan(found),
        GroupBy::Folder => {
            let by_folder: Vec<Found> = found
                .iter()
                .map(|f| Found {
                    rig: match f.rel.rsplit_once('/') {
                        Some((folder, _)) => Some(folder.to_string()),
                        None => f.rig.clone(),
                    },
                    ..f.clone()
                })
                .collect();
            plan(&by_folder)
        }
    }
}

/// Groups discovered files (see the module docs); the result is sorted by id.
pub fn plan(found: &[Found]) -> Vec<GroupPlan> {
    let mut groups: BTreeMap<String, GroupPlan> = BTreeMap::new();
    let rigs: BTreeSet<&str> = found.iter().filter_map(|f| f.rig.as_deref()).collect();
    let loose: Vec<&Found> = found.iter().filter(|f| f.rig.is_none()).collect();
    let mut stem_count: BTreeMap<&str, usize> = BTreeMap::new();
    for f in &loose {
        *stem_count.entry(stem(&f.rel)).or_default() += 1;
    }
    for f in found {
        if let Some(r) = &f.rig {
            groups
                .entry(r.clone())
                .or_insert_with(|| GroupPlan {
                    id: r.clone(),
                    dir: String::new(),
                    rig: Some(r.clone()),
                    files: vec![],
                })
                .files
                .push(f.rel.clone());
        }
    }
    for f in loose {
        let s = stem(&f.rel);
        let no_ext = without_ext(&f.rel);
        let id = if stem_count[s] == 1 && !rigs.contains(s) {
            s.to_string()
        } else if !rigs.contains(no_ext) && !groups.contains_key(no_ext) {
            no_ext.to_string()
        } else {
            format!("file:{}", f.rel)
        };
        groups.insert(
            id.clone(),
            GroupPlan {
                id,
                dir: String::new(),
                rig: None,
                files: vec![f.rel.clone()],
            },
        );
    }
    let mut out: Vec<GroupPlan> = groups.into_values().collect();
    for g in &mut out {
        g.files.sort();
    }
    assign_dirs(&mut out);
    out
}

/// `rel` without the extension of its file name (`.csv`, `.tdms`, ...).
fn without_ext(rel: &str) -> &str {
    let name_start = rel.rfind('/').map_or(0, |j| j + 1);
    match rel.rfind('.') {
        Some(i) if i > name_start => &rel[..i],
        _ => rel,
    }
}

fn stem(rel: &str) -> &str {
    let name = rel.rsplit('/').next().unwrap_or(rel);
    without_ext(name)
}

fn assign_dirs(groups: &mut [GroupPlan]) {
    let clean = |id: &str| -> String {
        let s: String = id
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                    c
                } else {
                    '_'
                }
            })
            .take(64)
            .collect();
        s.trim_start_matches('.').to_string()
    };
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for g in groups.iter() {
        *count.entry(clean(&g.id).to_ascii_lowercase()).or_default() += 1;
    }
    for g in groups.iter_mut() {
        let c = clean(&g.id);
        let plain = c == g.id && !c.is_empty() && count[&c.to_ascii_lowercase()] == 1;
        g.dir = if plain {
            c
        } else {
            format!("{c}-{:016x}", fnv1a64(g.id.as_bytes()))
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn f(rel: &str, rig: Option<&str>) -> Found {
        Found {
            rel: rel.into(),
            same_as: None,
            path: PathBuf::from(rel),
            rig: rig.map(String::from),
        }
    }

    #[test]
    fn groups_by_rig_and_by_stem() {
        let found = [
            f("a/run1.csv", Some("B")),
            f("a/run2.csv", Some("A")),
            f("b/run1.csv", Some("B")),
            f("lone.csv", None),
            f("x/dup.csv", None),
            f("y/dup.csv", None),
            f("A.csv", None),
        ];
        let g = plan(&found);
        let ids: Vec<&str> = g.iter().map(|g| g.id.as_str()).collect();
        assert_eq!(ids, ["A", "B", "file:A.csv", "lone", "x/dup", "y/dup"]);
        assert_eq!(g[1].files, ["a/run1.csv", "b/run1.csv"]);
        assert_eq!(g[0].dir, "A");
        assert!(g[3].rig.is_none() && g[3].dir == "lone");
        assert!(g[4].dir.starts_with("x_dup-"));
        let dirs: BTreeSet<String> = g.iter().map(|g| g.dir.to_ascii_lowercase()).collect();
        assert_eq!(dirs.len(), g.len());
    }

    #[test]
    fn odd_rig_names_get_safe_unique_dirs() {
        let found = [
            f("1.csv", Some("../etc")),
            f("2.csv", Some("rig a")),
            f("3.csv", Some("Rig")),
            f("4.csv", Some("rig")),
        ];
        let g = plan(&found);
        for x in &g {
            assert!(!x.dir.contains('/') && !x.dir.starts_with('.'), "{}", x.dir);
        }
        let dirs: BTreeSet<String> = g.iter().map(|g| g.dir.to_ascii_lowercase()).collect();
        assert_eq!(dirs.len(), 4);
    }
}
