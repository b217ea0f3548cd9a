//! The FMU of a rig (FMI 2.0 co-simulation): its variables, `modelDescription.xml` and
//! the archive `pneuhyd export fmu` writes.
//!
//! The FMU's binary is the `pneuhyd-fmu` crate (`fmu/`), compiled from this library; it
//! addresses variables by the value references defined here, and it finds the exported
//! rig and start in `resources/model.toml`. Both the XML and the binary take the rig
//! parameters from [`PARAMS`], so a parameter added to the table appears in the FMU with
//! its unit and meaning, and [`guid`] (a hash of the variable list) changes with it: an
//! FMU binary built from another table refuses to instantiate.

use crate::error::InputError;
use crate::model::Chambers;
use crate::params::{Rig, PARAMS};
use crate::simulate::{Start, DEFAULT_RTOL};
use std::io::Write;

/// `modelIdentifier`: the binary's file name in the archive (`binaries/linux64/…so`).
pub const MODEL_IDENTIFIER: &str = "pneuhyd_rig";

/// Value reference of the Real input `u` (relative throttle opening, 0–1).
pub const VR_U: u32 = 0;
/// Value reference of the Integer input `valve` (1 extend, -1 retract).
pub const VR_VALVE: u32 = 0;
/// Value reference of the String parameter `chambers` (settled, reversed, exhausted).
pub const VR_CHAMBERS: u32 = 0;
/// Value reference of the Real parameter `y0` (initial position, m).
pub const VR_Y0: u32 = 7;
/// Value reference of the Real parameter `oil_temp_c` (the oil's temperature, °C):
/// `c_eta` and `e_oil` follow it by the rig's thermal coefficients
/// ([`crate::thermal::at_oil_temp`]); its start, the reference temperature, leaves them
/// at the rig's values.
pub const VR_OIL_TEMP: u32 = 8;
/// The unit FMI names for `oil_temp_c`.
pub const OIL_TEMP_UNIT: &str = "degC";
/// Value reference of the first rig parameter; parameter `i` of [`PARAMS`] is
/// `VR_RIG + i`.
pub const VR_RIG: u32 = 100;

/// The Real outputs: name, value reference, unit, meaning; in state order
/// `(y, v, p_h1, p_h2, p_p1, p_p2)`.
pub const OUTPUTS: [(&str, u32, &str, &str); 6] = [
    ("y", 1, "m", "position of the coupled rods"),
    ("v", 2, "m/s", "velocity of the coupled rods"),
    (
        "p_h1",
        3,
        "Pa",
        "pressure in hydraulic chamber H1 (absolute)",
    ),
    (
        "p_h2",
        4,
        "Pa",
        "pressure in hydraulic chamber H2 (absolute)",
    ),
    (
        "p_p1",
        5,
        "Pa",
        "pressure in pneumatic chamber P1 (absolute)",
    ),
    (
        "p_p2",
        6,
        "Pa",
        "pressure in pneumatic chamber P2 (absolute)",
    ),
];

/// The rig parameter behind a Real value reference, if it is one.
pub fn rig_param(vr: u32) -> Option<&'static crate::params::ParamInfo> {
    vr.checked_sub(VR_RIG).and_then(|i| PARAMS.get(i as usize))
}

/// The GUID of the FMU's variable list: the same for the XML and for a binary compiled
/// from the same library, different when a variable or parameter is added or renamed.
pub fn guid() -> String {
    let mut text = format!("pneuhyd-fmu {}\n", env!("CARGO_PKG_VERSION"));
    for (name, vr, unit, _) in OUTPUTS {
        text += &format!("out {name} {vr} {unit}\n");
    }
    text += &format!("par oil_temp_c {VR_OIL_TEMP} {OIL_TEMP_UNIT}\n");
    for (i, p) in PARAMS.iter().enumerate() {
        text += &format!("par {} {} {}\n", p.name, VR_RIG + i as u32, p.unit);
    }
    let h = crate::hash::sha256(text.as_bytes());
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// An FMI unit name for a table unit (`None` for dimensionless `-`).
fn unit(u: &str) -> Option<&str> {
    (u != "-").then_some(u)
}

/// `modelDescription.xml` of the FMU of `rig` started at `start`.
pub fn model_description(rig: &Rig, start: Start, source: &str) -> String {
    let mut vars: Vec<String> = vec![];
    let var = |name: &str, vr: u32, attrs: &str, body: String, desc: &str| {
        format!(
            "    <ScalarVariable name=\"{name}\" valueReference=\"{vr}\" description=\"{}\" {attrs}>\n      {body}\n    </ScalarVariable>",
            xml_escape(desc)
        )
    };
    let unit_attr = |u: &str| {
        unit(u)
            .map(|u| format!(" unit=\"{}\"", xml_escape(u)))
            .unwrap_or_default()
    };
    vars.push(var(
        "u",
        VR_U,
        "causality=\"input\" variability=\"continuous\"",
        "<Real start=\"0.0\" min=\"0.0\" max=\"1.0\"/>".into(),
        "relative throttle opening (0 closed, 1 nominal); interpolated within a step when input derivatives are given",
    ));
    vars.push(var(
        "valve",
        VR_VALVE,
        "causality=\"input\" variability=\"discrete\"",
        format!("<Integer start=\"{}\" min=\"-1\" max=\"1\"/>", start.valve),
        "directional valve: 1 extend (P1 to supply), -1 retract",
    ));
    let mut output_index = vec![];
    for (name, vr, u, desc) in OUTPUTS {
        vars.push(var(
            name,
            vr,
            "causality=\"output\" variability=\"continuous\" initial=\"calculated\"",
            format!("<Real{}/>", unit_attr(u)),
            desc,
        ));
        output_index.push(vars.len());
    }
    vars.push(var(
        "y0",
        VR_Y0,
        "causality=\"parameter\" variability=\"fixed\" initial=\"exact\"",
        format!("<Real start=\"{:?}\" unit=\"m\"/>", start.y0),
        "initial position (experiment file [run] y0)",
    ));
    vars.push(var(
        "chambers",
        VR_CHAMBERS,
        "causality=\"parameter\" variability=\"fixed\" initial=\"exact\"",
        format!("<String start=\"{}\"/>", start.chambers.name()),
        "how the pneumatic chambers stand at the start: settled, reversed or exhausted (experiment file [run] chambers)",
    ));
    let (lo, hi) = crate::thermal::OIL_TEMP_RANGE_C;
    vars.push(var(
        "oil_temp_c",
        VR_OIL_TEMP,
        "causality=\"parameter\" variability=\"fixed\" initial=\"exact\"",
        format!(
            "<Real start=\"{:?}\" min=\"{lo:?}\" max=\"{hi:?}\" unit=\"{OIL_TEMP_UNIT}\"/>",
            crate::thermal::T_REF_C
        ),
        "oil temperature, degrees Celsius: c_eta and e_oil follow it by thermal_k_eta and thermal_k_oil (at the start value, the reference, they are the parameters' own values)",
    ));
    for (i, p) in PARAMS.iter().enumerate() {
        let v = rig.get(p.name).expect("name from table");
        vars.push(var(
            p.name,
            VR_RIG + i as u32,
            "causality=\"parameter\" variability=\"fixed\" initial=\"exact\"",
            format!("<Real start=\"{v:?}\"{}/>", unit_attr(p.unit)),
            p.meaning,
        ));
    }
    let mut units: Vec<&str> = OUTPUTS
        .iter()
        .map(|o| o.2)
        .chain(["m", OIL_TEMP_UNIT])
        .chain(PARAMS.iter().map(|p| p.unit))
        .filter_map(unit)
        .collect();
    units.sort_unstable();
    units.dedup();
    let units: String = units
        .iter()
        .map(|u| format!("    <Unit name=\"{}\"/>\n", xml_escape(u)))
        .collect();
    let unknowns: String = output_index
        .iter()
        .map(|i| format!("      <Unknown index=\"{i}\"/>\n"))
        .collect();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="pneuhyd rig"
  guid="{guid}"
  description="pneumo-hydraulic positioning actuator (pneuhyd model), rig from {source}"
  generationTool="pneuhyd {version}"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="{MODEL_IDENTIFIER}"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="true"
    maxOutputDerivativeOrder="0"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
{units}  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="3.0" tolerance="{DEFAULT_RTOL:?}" stepSize="0.001"/>
  <ModelVariables>
{vars}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}    </Outputs>
    <InitialUnknowns>
{unknowns}    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"#,
        guid = guid(),
        source = xml_escape(source),
        version = env!("CARGO_PKG_VERSION"),
        vars = vars.join("\n"),
    )
}

/// `resources/model.toml`: the rig (`[rig]`, every parameter) and the start (`[start]`)
/// the FMU binary uses unless the importer sets its parameters.
pub fn model_toml(rig: &Rig, start: Start) -> String {
    let mut s =
        String::from("# The rig and start of this FMU (written by pneuhyd export fmu).\n[rig]\n");
    for p in PARAMS {
        s += &format!(
            "{} = {:?}\n",
            p.name,
            rig.get(p.name).expect("name from table")
        );
    }
    s += &format!(
        "\n[start]\ny0 = {:?}\nvalve = {}\nchambers = \"{}\"\n",
        start.y0,
        start.valve,
        start.chambers.name()
    );
    s
}

/// Reads `model.toml` back (what the FMU binary does at instantiation).
pub fn read_model_toml(text: &str) -> Result<(Rig, Start), InputError> {
    let rig = Rig::from_toml_str(text)?;
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| InputError::new(crate::params::one_line(&e.to_string())))?;
    let start = table
        .get("start")
        .and_then(|v| v.as_table())
        .ok_or_else(|| InputError::new("model.toml: missing table [start]"))?;
    let num = |k: &str| -> Result<f64, InputError> {
        match start.get(k) {
            Some(toml::Value::Float(f)) => Ok(*f),
            Some(toml::Value::Integer(i)) => Ok(*i as f64),
            _ => Err(InputError::new(format!(
                "model.toml: [start] '{k}' must be a number"
            ))),
        }
    };
    let chambers = start
        .get("chambers")
        .and_then(|v| v.as_str())
        .and_then(Chambers::from_name)
        .ok_or_else(|| InputError::new("model.toml: [start] 'chambers' is not a start"))?;
    let valve = if num("valve")? >= 0.0 { 1 } else { -1 };
    Ok((rig, Start::new(num("y0")?, valve).with_chambers(chambers)))
}

/// The FMU archive: `modelDescription.xml`, `binaries/linux64/<id>.so` (the compiled
/// `pneuhyd-fmu` library, `library`), `resources/model.toml`, `documentation/index.html`.
/// Deterministic: fixed entry order and timestamps, so the same inputs give the same bytes.
pub fn fmu_archive(
    rig: &Rig,
    start: Start,
    source: &str,
    library: &[u8],
) -> Result<Vec<u8>, InputError> {
    use zip::write::SimpleFileOptions;
    let err =
        |e: zip::result::ZipError| InputError::new(format!("cannot build the FMU archive: {e}"));
    let io = |e: std::io::Error| InputError::new(format!("cannot build the FMU archive: {e}"));
    let opts = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .last_modified_time(zip::DateTime::default());
    let doc = format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>pneuhyd rig FMU</title></head><body>\n\
<h1>pneuhyd rig (FMI 2.0 co-simulation)</h1>\n\
<p>Pneumo-hydraulic positioning actuator, rig from {}. Inputs: <code>u</code> (relative \
throttle opening; give input derivatives to interpolate it within a step) and <code>valve</code>. \
Outputs: <code>y</code>, <code>v</code>, <code>p_h1</code>, <code>p_h2</code>, <code>p_p1</code>, \
<code>p_p2</code> (SI, absolute). Every rig parameter is a parameter; the start is <code>y0</code> \
and <code>chambers</code>. Each step is integrated by pneuhyd's Rodas4 with end stops as events. \
See docs/export.md of pneuhyd.</p>\n</body></html>\n",
        xml_escape(source)
    );
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let description = model_description(rig, start, source);
    let resources = model_toml(rig, start);
    let entries: [(String, &[u8]); 4] = [
        ("modelDescription.xml".into(), description.as_bytes()),
        (format!("binaries/linux64/{MODEL_IDENTIFIER}.so"), library),
        ("resources/model.toml".into(), resources.as_bytes()),
        ("documentation/index.html".into(), doc.as_bytes()),
    ];
    for (name, bytes) in entries {
        w.start_file(name, opts).map_err(err)?;
        w.write_all(bytes).map_err(io)?;
    }
    Ok(w.finish().map_err(err)?.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_toml_round_trips_every_parameter_and_the_start() {
        let mut rig = Rig::reference();
        for (i, p) in PARAMS.iter().enumerate() {
            // Distinct values that keep each rule (positive, inside (0, 1) or (1, 2)).
            let v = rig.get(p.name).unwrap();
            let v = if v == 0.0 {
                1.0 + i as f64
            } else {
                v * (1.0 + 1e-3 * i as f64)
            };
            // The effects of a physical rig have their own admissible ranges, and the two
            // spool models exclude each other: an "on" value for each (second-order off).
            let v = match p.name {
                "z_lam" => 0.9876,
                "air_fraction" => 0.01,
                "spool_tau" => 0.004,
                "spool_wn" => 0.0,
                "sensor_delay" => 0.002,
                "g_leak" => 1e-13,
                "spool_overlap" => 0.03,
                "supply_droop" => 2.5e4,
                "thermal_k_eta" => 0.007,
                "thermal_k_oil" => 0.002,
                "f_s" => rig.f_c * 1.5 + 1.0,
                _ => v,
            };
            rig.set(p.name, v).unwrap();
        }
        let start = Start::new(0.123, -1).with_chambers(Chambers::Reversed);
        let (back, s) = read_model_toml(&model_toml(&rig, start)).unwrap();
        assert_eq!(back, rig);
        assert_eq!(s, start);
    }

    #[test]
    fn the_xml_lists_every_parameter_once_and_the_archive_is_deterministic() {
        let rig = Rig::reference();
        let start = Start::new(0.02, 1);
        let xml = model_description(&rig, start, "test");
        for (i, p) in PARAMS.iter().enumerate() {
            let tag = format!(
                "name=\"{}\" valueReference=\"{}\"",
                p.name,
                VR_RIG + i as u32
            );
            assert_eq!(xml.matches(&tag).count(), 1, "{}", p.name);
        }
        assert!(xml.contains(&guid()));
        let a = fmu_archive(&rig, start, "test", b"not a library").unwrap();
        let b = fmu_archive(&rig, start, "test", b"not a library").unwrap();
        assert_eq!(a, b);
        assert_eq!(rig_param(VR_RIG).unwrap().name, PARAMS[0].name);
        assert!(rig_param(VR_RIG + PARAMS.len() as u32).is_none());
        assert!(rig_param(VR_Y0).is_none());
        assert!(rig_param(VR_OIL_TEMP).is_none());
    }
}
