//! `--shard K/N`: a stable share of the groups for one job of a cluster job array.
//!
//! Group `g` belongs to shard `fnv1a64(g) mod N + 1`. The share depends only on the group
//! id, not on the machine, the order of discovery or which other groups exist, so every
//! job of an array agrees on the split without talking to the others, and adding traces to
//! one rig never moves another rig between shards.

use crate::error::InputError;
use crate::hash::fnv1a64;

/// Shard `k` (1-based) of `n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// This shard, `1..=n`.
    pub k: u64,
    /// Number of shards.
    pub n: u64,
}

impl Shard {
    /// The whole batch (shard 1 of 1).
    pub const ALL: Shard = Shard { k: 1, n: 1 };

    /// Parses `K/N` with `1 <= K <= N`.
    pub fn parse(s: &str) -> Result<Shard, InputError> {
        let bad = |why: &str| InputError::new(format!("--shard '{s}': {why}"));
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| bad("expected K/N, e.g. 2/8"))?;
        let k: u64 = k
            .trim()
            .parse()
            .map_err(|_| bad("K is not a whole number"))?;
        let n: u64 = n
            .trim()
            .parse()
            .map_err(|_| bad("N is not a whole number"))?;
        if n == 0 || k == 0 || k > n {
            return Err(bad("need 1 <= K <= N"));
        }
        Ok(Shard { k, n })
    }

    /// Whether group `id` falls in this shard.
    pub fn owns(&self, id: &str) -> bool {
        fnv1a64(id.as_bytes()) % self.n == self.k - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_groups() {
        let ids: Vec<String> = (0..200).map(|i| format!("rig-{i}")).collect();
        for n in 1..6 {
            let mut counts = vec![0; n as usize];
            for id in &ids {
                let owners: Vec<u64> = (1..=n).filter(|&k| Shard { k, n }.owns(id)).collect();
                assert_eq!(owners.len(), 1);
                counts[owners[0] as usize - 1] += 1;
            }
            assert!(
                counts.iter().all(|&c| c > 200 / n as usize / 2),
                "{counts:?}"
            );
        }
    }

    #[test]
    fn parse_rejects_nonsense() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { k: 2, n: 3 });
        for s in ["0/3", "4/3", "1/0", "a/2", "3", ""] {
            assert!(Shard::parse(s).is_err(), "{s}");
        }
    }
}
