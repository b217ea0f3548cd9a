//! CSV dialects of data loggers: the delimiter, a decimal comma, a preamble of lines to
//! skip, a comment character and column names for a file without a header row.
//!
//! The reader's defaults (delimiter detected from the header, `.` decimals, `#` lines
//! as metadata) read every file this tool writes; a [`Dialect`] says how a foreign export
//! differs, so that it is read as it is instead of being rewritten first.

use super::show;
use crate::error::InputError;

/// How a CSV-like trace file is laid out, where it differs from the standard trace CSV.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Dialect {
    /// The field delimiter; `None` = the most frequent of `,`, `;` and tab in the header.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delimiter: Option<char>,
    /// Numbers are written with a decimal comma (`0,125`). The delimiter must then not
    /// be `,` (detected or given).
    #[serde(skip_serializing_if = "is_false")]
    pub decimal_comma: bool,
    /// Physical lines skipped before anything is read (a logger's preamble); line numbers
    /// in messages still count them.
    #[serde(skip_serializing_if = "is_zero")]
    pub skip_lines: usize,
    /// Lines starting with this character (after white space) are comments, skipped
    /// before and between data rows. `#` lines stay metadata (`# key = value`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comment: Option<char>,
    /// Column names for a file without a header row: the first line that is not
    /// metadata, a comment or blank is then a data row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub columns: Option<Vec<String>>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Dialect {
    /// Whether this is the reader's default layout.
    pub fn is_default(&self) -> bool {
        *self == Dialect::default()
    }

    /// Parses a `--delimiter` value: one character, or `tab`, `comma`, `semicolon`,
    /// `space`, `pipe` (or `\t`) for those that are awkward on a command line.
    pub fn parse_delimiter(s: &str) -> Result<char, InputError> {
        let named = match s.to_ascii_lowercase().as_str() {
            "tab" | "\\t" => Some('\t'),
            "comma" => Some(','),
            "semicolon" => Some(';'),
            "space" => Some(' '),
            "pipe" => Some('|'),
            _ => None,
        };
        let c = match named {
            Some(c) => c,
            None => {
                let mut chars = s.chars();
                match (chars.next(), chars.next()) {
                    (Some(c), None) => c,
                    _ => {
                        return Err(InputError::new(format!(
                            "`delimiter` '{}': expected one character, or tab, comma, semicolon, space, pipe",
                            show(s)
                        )))
                    }
                }
            }
        };
        if c == '"' || c == '\n' || c == '\r' || c == '.' || c.is_ascii_alphanumeric() {
            return Err(InputError::new(format!(
                "`delimiter` '{}': cannot be a quote, a line break, '.', a letter or a digit",
                show(s)
            )));
        }
        Ok(c)
    }

    /// Parses a `--comment` value: one character other than `#` (which is metadata).
    pub fn parse_comment(s: &str) -> Result<char, InputError> {
        let mut chars = s.chars();
        match (chars.next(), chars.next()) {
            (Some('#'), None) => Err(InputError::new(
                "`comment` '#': '#' lines are metadata ('# key = value') or comments already",
            )),
            (Some(c), None) if !c.is_whitespace() && !c.is_ascii_alphanumeric() => Ok(c),
            _ => Err(InputError::new(format!(
                "`comment` '{}': expected one punctuation character, e.g. % or ;",
                show(s)
            ))),
        }
    }

    /// Parses `--columns NAME,NAME,...` (the column names of a headerless file).
    pub fn parse_columns(s: &str) -> Result<Vec<String>, InputError> {
        let names: Vec<String> = s.split(',').map(|n| n.trim().to_string()).collect();
        if names.iter().any(String::is_empty) {
            return Err(InputError::new(format!(
                "`columns` '{}': a column name is empty",
                show(s)
            )));
        }
        Ok(names)
    }

    /// Checks that the options fit together (each problem names its setting, in backquotes:
    /// the front end spells it as its flag or keyword).
    pub fn validate(&self) -> Result<(), InputError> {
        if self.decimal_comma && self.delimiter == Some(',') {
            return Err(InputError::new(
                "`decimal_comma`: the delimiter cannot be ',' as well (give `delimiter` ';' or tab)",
            ));
        }
        if let (Some(c), Some(d)) = (self.comment, self.delimiter) {
            if c == d {
                return Err(InputError::new(format!(
                    "`comment` '{c}': the same character as `delimiter`"
                )));
            }
        }
        if let Some(d) = self.delimiter {
            Dialect::parse_delimiter(&d.to_string()).or_else(|e| {
                if d == '\t' || d == ' ' {
                    Ok(d)
                } else {
                    Err(e)
                }
            })?;
        }
        if let Some(c) = self.comment {
            Dialect::parse_comment(&c.to_string())?;
        }
        if let Some(cols) = &self.columns {
            if cols.is_empty() || cols.iter().any(|n| n.trim().is_empty()) {
                return Err(InputError::new("`columns`: a column name is empty"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn option_values_parse_and_bad_ones_name_their_flag() {
        assert_eq!(Dialect::parse_delimiter("tab").unwrap(), '\t');
        assert_eq!(Dialect::parse_delimiter(";").unwrap(), ';');
        assert_eq!(Dialect::parse_delimiter("|").unwrap(), '|');
        for bad in ["", ";;", "a", "\"", "."] {
            let e = Dialect::parse_delimiter(bad).unwrap_err();
            assert!(e.to_string().starts_with("`delimiter`"), "{e}");
        }
        assert_eq!(Dialect::parse_comment("%").unwrap(), '%');
        assert!(Dialect::parse_comment("#").is_err());
        assert!(Dialect::parse_comment("x").is_err());
        let d = Dialect {
            delimiter: Some(','),
            decimal_comma: true,
            ..Dialect::default()
        };
        assert!(d
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("`decimal_comma`"));
        assert!(Dialect::parse_columns("a,,b").is_err());
        assert!(Dialect::default().is_default());
    }
}
