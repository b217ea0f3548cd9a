//! Lengths and times on the command line, with their units: `20mm`, `0.2 m`, `30ms`,
//! `1.5 s`. A bare number is SI (metres, seconds), as everywhere in pneuhyd; a unit makes
//! a value in the units people read off a drawing or a data sheet mean what it says.
//! Used as clap value parsers, so a bad value is refused with the flag named.

/// Splits `text` into its number and its unit (the letters after the number, spaces
/// allowed between), or says why it cannot.
fn number_and_unit(text: &str) -> Result<(f64, String), String> {
    let t = text.trim();
    let end = t
        .char_indices()
        .find(|(_, c)| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
        .map_or(t.len(), |(i, _)| i);
    // An exponent's 'e' is part of the number only when digits follow it ("2e-3"); "2em"
    // is not a number with a unit we know, and the parse below says so.
    let (num, unit) = t.split_at(end);
    let value: f64 = num
        .parse()
        .map_err(|_| format!("'{t}' is not a number (with an optional unit)"))?;
    if !value.is_finite() {
        return Err(format!("'{t}' is not a finite number"));
    }
    Ok((value, unit.trim().to_string()))
}

/// A length in metres: a bare number (m), or with `m`, `cm`, `mm`, `um`/`µm`.
pub fn length(text: &str) -> Result<f64, String> {
    let (v, unit) = number_and_unit(text)?;
    let scale = match unit.as_str() {
        "" | "m" => 1.0,
        "cm" => 1e-2,
        "mm" => 1e-3,
        "um" | "µm" | "μm" => 1e-6,
        other => {
            return Err(format!(
                "'{other}' is not a unit of length (m, cm, mm, um); a bare number is metres"
            ))
        }
    };
    Ok(v * scale)
}

/// A time in seconds: a bare number (s), or with `s`, `ms`, `us`/`µs`, `min`.
pub fn seconds(text: &str) -> Result<f64, String> {
    let (v, unit) = number_and_unit(text)?;
    let scale = match unit.as_str() {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "us" | "µs" | "μs" => 1e-6,
        "min" => 60.0,
        other => {
            return Err(format!(
                "'{other}' is not a unit of time (s, ms, us, min); a bare number is seconds"
            ))
        }
    };
    Ok(v * scale)
}

/// The hint for a bare length that lies outside `[0, stroke]` but would lie inside it in
/// millimetres (the unit of most drawings and position sensors), as the trace checks give.
pub fn millimetres_hint(value: f64, stroke: f64) -> String {
    let mm = value * 1e-3;
    if !(0.0..=stroke).contains(&value) && (0.0..=stroke).contains(&mm) {
        format!(" (millimetres? write {value}mm, or {mm} in metres)")
    } else {
        String::new()
    }
}

/// The hint for a bare time of a second or more where milliseconds are usual (the
/// throttle's full-stroke time is tens of milliseconds).
pub fn milliseconds_hint(value: f64) -> String {
    if value >= 1.0 {
        format!(
            " (milliseconds? write {value}ms, or {} in seconds)",
            value * 1e-3
        )
    } else {
        String::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_scale_and_bare_numbers_are_si() {
        assert_eq!(length("20mm").unwrap(), 0.02);
        assert_eq!(length("0.2 m").unwrap(), 0.2);
        assert_eq!(length("0.13").unwrap(), 0.13);
        assert!((length("50um").unwrap() - 5e-5).abs() < 1e-18);
        assert_eq!(length("5e-5").unwrap(), 5e-5);
        assert!((length("-2cm").unwrap() + 0.02).abs() < 1e-15);
        assert_eq!(seconds("30ms").unwrap(), 0.03);
        assert_eq!(seconds("1.5 s").unwrap(), 1.5);
        assert_eq!(seconds("2min").unwrap(), 120.0);
        assert!(length("20 furlongs")
            .unwrap_err()
            .contains("not a unit of length"));
        assert!(seconds("3 m").unwrap_err().contains("not a unit of time"));
        assert!(length("mm").unwrap_err().contains("not a number"));
        assert!(length("inf").is_err() && seconds("nan").is_err());
    }

    #[test]
    fn hints_name_the_likely_unit() {
        assert!(millimetres_hint(20.0, 0.5).contains("write 20mm"));
        assert_eq!(millimetres_hint(0.02, 0.5), "");
        assert_eq!(millimetres_hint(2000.0, 0.5), "");
        assert!(milliseconds_hint(30.0).contains("write 30ms"));
        assert_eq!(milliseconds_hint(0.03), "");
    }
}
