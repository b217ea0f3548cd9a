//! `null` ↔ NaN for the `f64` fields of FIT.json's records. JSON has no infinity or NaN;
//! `serde_json` writes them as `null` (an unidentifiable parameter has an infinite standard
//! error), and these deserializers read `null` back as NaN, so that a FIT.json always
//! round-trips. On the lowest floor of the fit: every stage's records read through them.

use serde::{Deserialize, Deserializer};
use std::collections::BTreeMap;

fn f(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// An `f64` that may be `null`.
pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(f(Option::<f64>::deserialize(d)?))
}

/// `[f64; 2]` whose entries may be `null`.
pub fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v = <[Option<f64>; 2]>::deserialize(d)?;
    Ok([f(v[0]), f(v[1])])
}

/// `Vec<f64>` whose entries may be `null`.
pub fn vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(f)
        .collect())
}

/// A matrix whose entries may be `null`.
pub fn matrix<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
    Ok(Vec::<Vec<Option<f64>>>::deserialize(d)?
        .into_iter()
        .map(|row| row.into_iter().map(f).collect())
        .collect())
}

/// A value that may be `null`, read as its default.
pub fn or_default<'de, D: Deserializer<'de>, T: Deserialize<'de> + Default>(
    d: D,
) -> Result<T, D::Error> {
    Ok(Option::<T>::deserialize(d)?.unwrap_or_default())
}

/// A name → number map whose values may be `null`.
pub fn map<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    Ok(BTreeMap::<String, Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|(k, v)| (k, f(v)))
        .collect())
}
