//! The parameter table in docs/model.md is the parameter table of the code
//! (`params::PARAMS`): name, unit, reference value, meaning. A parameter added to the code
//! and not to the docs fails here, with the row to paste.

use pneuhyd::params::{Rig, PARAMS};

fn rows() -> Vec<String> {
    let r = Rig::reference();
    PARAMS
        .iter()
        .map(|p| {
            let v = r.get(p.name).expect("table name");
            format!("| `{}` | {} | {} | {} |", p.name, p.unit, v, p.meaning)
        })
        .collect()
}

#[test]
fn docs_model_lists_every_parameter_with_its_unit_and_reference_value() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/model.md"))
        .expect("docs/model.md");
    let missing: Vec<String> = rows().into_iter().filter(|r| !doc.contains(r)).collect();
    assert!(
        missing.is_empty(),
        "docs/model.md lacks these parameter rows (or they changed):\n{}",
        missing.join("\n")
    );
}
