//! The trace reader. Hand-parsed (not the `csv` crate) so that every message carries the
//! real file line number, metadata lines included, and so that CRLF, a BOM, quoted
//! headers and the three delimiters are handled in one visible place.

use super::{show, Channel, ReadOptions, Trace, Unit};
use crate::error::InputError;
use crate::limits::MAX_TRACE_ROWS;
use crate::params::suggest;
use std::borrow::Cow;
use std::path::Path;

/// Reads a CSV trace file (docs/model.md, with `opts.dialect`).
pub(crate) fn read_trace_csv(path: &Path, opts: &ReadOptions) -> Result<Trace, InputError> {
    let source = path.display().to_string();
    let bytes = crate::input_file::read_bytes(path)
        .map_err(|e| InputError::for_file(&*source, format!("cannot read the trace: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let ok = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = ok.iter().filter(|b| **b == b'\n').count() + 1;
        InputError::at_line(&*source, line, "not valid UTF-8 text")
    })?;
    parse_trace(&text, &source, opts)
}

/// Parses the text of a trace file; `source` names it in messages and becomes
/// [`Trace::source`]. The same as [`read_trace`](super::read_trace) without the file system, for tests,
/// fuzzing and data that arrives by other means.
pub fn parse_trace(text: &str, source: &str, opts: &ReadOptions) -> Result<Trace, InputError> {
    Parser { source, opts }.run(text)
}

struct Parser<'a> {
    source: &'a str,
    opts: &'a ReadOptions,
}

/// Where a channel's values come from.
#[derive(Clone, Copy)]
struct Binding {
    index: usize,
    unit: Unit,
}

impl Parser<'_> {
    fn err(&self, line: usize, msg: impl std::fmt::Display) -> InputError {
        InputError::at_line(self.source, line, msg.to_string())
    }

    /// An error at field `index` (from 0) of line `line`; the place's key is the
    /// field's column name, if the header gives one.
    fn err_at_field(
        &self,
        line: usize,
        names: &[String],
        index: usize,
        msg: impl std::fmt::Display,
    ) -> InputError {
        let e = self.err(line, msg).with_column(index + 1);
        match names.get(index) {
            Some(n) if !n.is_empty() => e.with_key(n.as_str()),
            _ => e,
        }
    }

    fn run(&self, text: &str) -> Result<Trace, InputError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let dialect = &self.opts.dialect;
        let is_comment = |line: &str| {
            dialect
                .comment
                .is_some_and(|c| line.trim_start().starts_with(c))
        };
        let mut lines = text
            .split('\n')
            .enumerate()
            .skip(dialect.skip_lines)
            .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
            .filter(|(_, l)| !is_comment(l))
            .peekable();

        // Metadata, comments and blank lines up to the header.
        let mut meta: Vec<(String, String)> = Vec::new();
        let mut meta_lines: Vec<usize> = Vec::new();
        let mut last = 1;
        let mut header = None;
        for (no, line) in lines.by_ref() {
            last = no;
            let t = line.trim();
            if t.is_empty() {
                continue;
            }
            if let Some(body) = t.strip_prefix('#') {
                // `# key = value`; a '#' line without '=' is a comment.
                if let Some((k, v)) = body.split_once('=') {
                    let (k, v) = (k.trim(), v.trim());
                    if k.is_empty() {
                        return Err(self.err(
                            no,
                            "metadata line has an empty key (expected '# key = value')",
                        ));
                    }
                    if t.contains('\r') {
                        return Err(self
                            .err(
                                no,
                                format!(
                                    "metadata '{}': stray carriage return in the line",
                                    show(k)
                                ),
                            )
                            .with_key(k));
                    }
                    if let Some(j) = meta.iter().position(|(mk, _)| mk == k) {
                        return Err(self
                            .err(
                                no,
                                format!(
                                    "metadata key '{}' given twice (first on line {})",
                                    show(k),
                                    meta_lines[j]
                                ),
                            )
                            .with_key(k));
                    }
                    meta.push((k.to_string(), v.to_string()));
                    meta_lines.push(no);
                }
                continue;
            }
            header = Some((no, line));
            break;
        }
        let Some((hno, hline)) = header else {
            let what = if dialect.columns.is_some() {
                "no data rows (expected values for the `columns`)"
            } else {
                "no header row (expected a line naming the columns, e.g. 'time_s,position_m')"
            };
            return Err(self.err(last, what));
        };

        let delim = dialect.delimiter.unwrap_or_else(|| detect_delimiter(hline));
        if dialect.decimal_comma && delim == ',' {
            return Err(self.err(
                hno,
                "`decimal_comma`: the fields are separated by ',' as well (give `delimiter`)",
            ));
        }
        let names = match &dialect.columns {
            Some(cols) => cols.clone(),
            None => split_fields(hline, delim)
                .map_err(|(i, why)| {
                    self.err(hno, format!("header, column {}: {why}", i + 1))
                        .with_column(i + 1)
                })?
                .into_iter()
                .map(Cow::into_owned)
                .collect(),
        };
        // A headerless file's first content line is a data row.
        let first_row = dialect.columns.as_ref().map(|_| (hno, hline));
        let label = |i: usize| -> String {
            match names.get(i) {
                Some(n) if !n.is_empty() => format!("column '{}'", show(n)),
                _ => format!("column {} (unnamed)", i + 1),
            }
        };
        let bindings = self.bind_columns(&names, hno)?;
        // A run's oil temperature logged as a column: its mean over the run becomes the
        // trace's `oil_temp_c` (`crate::thermal`: the model's parameters are constant over
        // a run, and a run of seconds moves the oil by a fraction of a kelvin).
        let oil_col = names
            .iter()
            .position(|n| n.eq_ignore_ascii_case(super::OIL_TEMP_KEY))
            .filter(|&i| bindings.iter().flatten().all(|b| b.index != i));
        let (mut oil_sum, mut oil_n) = (0.0, 0usize);

        // Data rows.
        let mut trace = Trace {
            source: self.source.to_string(),
            meta,
            ..Trace::default()
        };
        for c in Channel::ALL {
            if bindings[c as usize].is_some() {
                if let Some(slot) = trace.channel_slot_mut(c) {
                    *slot = Some(Vec::new());
                }
            }
        }
        let mut blank_at: Option<usize> = None;
        let mut prev_time: Option<(f64, usize)> = None;
        // The previous row's time as written, for the message (one buffer, reused).
        let mut prev_raw = String::new();
        for (no, line) in first_row.into_iter().chain(lines) {
            if line.trim().is_empty() {
                blank_at.get_or_insert(no);
                continue;
            }
            if let Some(b) = blank_at {
                return Err(self.err_at_field(
                    b,
                    &names,
                    0,
                    format!(
                        "blank line between data rows (expected values for {}; only trailing blank lines are allowed)",
                        label(0)
                    ),
                ));
            }
            let fields = split_fields(line, delim).map_err(|(i, why)| {
                self.err_at_field(no, &names, i, format!("{}: {why}", label(i)))
            })?;
            if fields.len() < names.len() {
                return Err(self.err_at_field(
                    no,
                    &names,
                    fields.len(),
                    format!(
                        "{}: missing value (the row has {} fields, the header has {})",
                        label(fields.len()),
                        fields.len(),
                        names.len()
                    ),
                ));
            }
            if fields.len() > names.len() {
                return Err(self.err_at_field(
                    no,
                    &names,
                    names.len(),
                    format!(
                        "the row has {} fields but the header has {} (last {}); extra field '{}'",
                        fields.len(),
                        names.len(),
                        label(names.len() - 1),
                        show(&fields[names.len()])
                    ),
                ));
            }
            if let Some(i) = oil_col {
                let raw = fields[i].trim();
                if !raw.is_empty() {
                    let t = raw
                        .parse::<f64>()
                        .ok()
                        .filter(|t| t.is_finite())
                        .ok_or_else(|| {
                            self.err_at_field(
                                no,
                                &names,
                                i,
                                format!("{}: '{}' is not a number", label(i), show(raw)),
                            )
                        })?;
                    oil_sum += t;
                    oil_n += 1;
                }
            }
            for c in Channel::ALL {
                let Some(b) = bindings[c as usize] else {
                    continue;
                };
                let raw: &str = &fields[b.index];
                // The column's label only for an error message (formatting it for every
                // value was a fifth of reading a trace).
                let col = || label(b.index);
                let value = self.value(raw, b.unit, c, delim).map_err(|why| {
                    self.err_at_field(no, &names, b.index, format!("{}: {why}", col()))
                })?;
                match c {
                    Channel::Time => {
                        let t = value.ok_or_else(|| {
                            self.err_at_field(
                                no,
                                &names,
                                b.index,
                                format!("{}: empty value (a time is required)", col()),
                            )
                        })?;
                        if let Some((pt, pl)) = &prev_time {
                            if t <= *pt {
                                let how = if t == *pt { "repeats" } else { "is before" };
                                return Err(self.err_at_field(
                                    no,
                                    &names,
                                    b.index,
                                    format!(
                                        "{}: time '{}' {how} the previous row's '{}' (line {pl}); times must strictly increase",
                                        col(),
                                        show(raw.trim()),
                                        show(&prev_raw)
                                    ),
                                ));
                            }
                        }
                        prev_time = Some((t, no));
                        prev_raw.clear();
                        prev_raw.push_str(raw.trim());
                        if trace.time.len() == MAX_TRACE_ROWS {
                            return Err(self.err(
                                no,
                                format!(
                                    "more than {MAX_TRACE_ROWS} data rows (a limit of pneuhyd, see docs/limits.md): split the recording"
                                ),
                            ));
                        }
                        trace.time.push(t);
                    }
                    Channel::Position => {
                        let y = value.ok_or_else(|| {
                            self.err_at_field(
                                no,
                                &names,
                                b.index,
                                format!("{}: empty value (a position is required)", col()),
                            )
                        })?;
                        trace.position.push(y);
                    }
                    _ => {
                        if let Some(Some(v)) = trace.channel_slot_mut(c) {
                            v.push(value);
                        }
                    }
                }
            }
        }
        if let Some(i) = oil_col.filter(|_| oil_n > 0) {
            if trace.meta(super::OIL_TEMP_KEY).is_some() {
                return Err(self.err_at_field(
                    hno,
                    &names,
                    i,
                    format!(
                        "{}: the oil temperature is given twice, by this column and by the \
                         '# {}' line; keep one",
                        label(i),
                        super::OIL_TEMP_KEY
                    ),
                ));
            }
            trace.set_meta(super::OIL_TEMP_KEY, format!("{}", oil_sum / oil_n as f64));
        }
        if trace.time.is_empty() {
            let col = bindings[Channel::Time as usize].map_or(0, |b| b.index);
            return Err(self.err_at_field(
                hno,
                &names,
                col,
                format!("{}: no data rows after the header", label(col)),
            ));
        }
        Ok(trace)
    }

    /// Decides which header column feeds which channel: map entries first, then the
    /// standard names; rejects duplicates, bad unit suffixes and missing required columns.
    fn bind_columns(
        &self,
        names: &[String],
        hno: usize,
    ) -> Result<[Option<Binding>; Channel::ALL.len()], InputError> {
        let mut bindings: [Option<Binding>; Channel::ALL.len()] = [None; Channel::ALL.len()];
        let mut used = vec![false; names.len()];
        for e in self.opts.map.entries() {
            let exact: Vec<usize> = (0..names.len()).filter(|&i| names[i] == e.column).collect();
            let found = if exact.is_empty() {
                (0..names.len())
                    .filter(|&i| names[i].eq_ignore_ascii_case(&e.column))
                    .collect()
            } else {
                exact
            };
            let index = match found.as_slice() {
                [i] => *i,
                [] => {
                    let listed: Vec<String> = names
                        .iter()
                        .take(12)
                        .map(|n| format!("'{}'", show(n)))
                        .collect();
                    let more = if names.len() > 12 { ", ..." } else { "" };
                    return Err(self
                        .err(
                            hno,
                            format!(
                                "column '{}' (map entry '{}') is not in the header{}; the header has {}{more}",
                                show(&e.column),
                                show(&e.entry),
                                suggest(&e.column, names.iter().map(String::as_str)),
                                listed.join(", ")
                            ),
                        )
                        .with_key(e.column.as_str()));
                }
                _ => {
                    return Err(self.err_at_field(
                        hno,
                        names,
                        found[1],
                        format!(
                            "column '{}' (map entry '{}') appears {} times in the header",
                            show(&e.column),
                            show(&e.entry),
                            found.len()
                        ),
                    ))
                }
            };
            if used[index] {
                return Err(self.err_at_field(
                    hno,
                    names,
                    index,
                    format!(
                        "column '{}' is mapped to two channels (map entry '{}')",
                        show(&names[index]),
                        show(&e.entry)
                    ),
                ));
            }
            used[index] = true;
            bindings[e.channel as usize] = Some(Binding {
                index,
                unit: e.unit,
            });
        }

        for (i, name) in names.iter().enumerate() {
            if used[i] {
                continue;
            }
            let lower = name.to_ascii_lowercase();
            for c in Channel::ALL {
                if self.opts.map.get(c).is_some() {
                    continue;
                }
                let base = c.name();
                let suffix = if lower == base {
                    Some("")
                } else {
                    lower.strip_prefix(base).and_then(|r| r.strip_prefix('_'))
                };
                let Some(suffix) = suffix else {
                    continue;
                };
                let Some(unit) = c.units().iter().copied().find(|u| u.suffix() == suffix) else {
                    let what = if suffix.is_empty() {
                        "has no unit suffix".to_string()
                    } else {
                        format!("has unknown unit suffix '{}'", show(suffix))
                    };
                    return Err(self.err_at_field(
                        hno,
                        names,
                        i,
                        format!(
                            "column '{}' {what} (expected {}, or map it with `map` {c}=COLUMN:UNIT)",
                            show(name),
                            c.allowed_columns()
                        ),
                    ));
                };
                if let Some(prev) = bindings[c as usize] {
                    return Err(self.err_at_field(
                        hno,
                        names,
                        i,
                        format!(
                            "column '{}' duplicates column '{}' (both give channel '{c}')",
                            show(name),
                            show(&names[prev.index])
                        ),
                    ));
                }
                bindings[c as usize] = Some(Binding { index: i, unit });
                break;
            }
        }

        for c in [Channel::Time, Channel::Position] {
            if bindings[c as usize].is_none() {
                return Err(self
                    .err(
                        hno,
                        format!(
                            "no column for channel '{c}' (expected a column named {}, or map one with `map` {c}=COLUMN:UNIT)",
                            c.allowed_columns()
                        ),
                    )
                    .with_key(c.name()));
            }
        }
        Ok(bindings)
    }

    /// One field: `None` if empty, else the finite SI value (or why not).
    fn value(&self, raw: &str, unit: Unit, c: Channel, delim: char) -> Result<Option<f64>, String> {
        let t = raw.trim();
        if t.is_empty() {
            return Ok(None);
        }
        // Decimal comma: as asked for, or as in exports that separate fields with ';'.
        let owned;
        let comma_ok = self.opts.dialect.decimal_comma || delim == ';';
        let num = if comma_ok && !t.contains('.') && t.matches(',').count() == 1 {
            owned = t.replace(',', ".");
            owned.as_str()
        } else {
            t
        };
        let v: f64 = num
            .parse()
            .map_err(|_| format!("'{}' is not a number", show(t)))?;
        if !v.is_finite() {
            return Err(format!("'{}' is not a finite number", show(t)));
        }
        let si = unit.to_si(v, self.opts.p_0);
        if !si.is_finite() {
            return Err(format!(
                "'{}' {} is out of range once converted to SI",
                show(t),
                unit.suffix()
            ));
        }
        if let Some(why) = c.reject(si) {
            return Err(format!("'{}' {why}", show(t)));
        }
        Ok(Some(si))
    }
}

/// The most frequent of ',', ';' and tab outside quotes in the header (ties: that order).
fn detect_delimiter(header: &str) -> char {
    let mut counts = [0usize; 3];
    let mut quoted = false;
    for ch in header.chars() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => counts[0] += 1,
            ';' if !quoted => counts[1] += 1,
            '\t' if !quoted => counts[2] += 1,
            _ => {}
        }
    }
    let delims = [',', ';', '\t'];
    let mut best = 0;
    for i in 1..3 {
        if counts[i] > counts[best] {
            best = i;
        }
    }
    delims[best]
}

/// Splits one line into trimmed fields; a field may be enclosed in double quotes
/// (`""` inside is a quote). Errors give the 0-based field index and the reason.
///
/// A line without quotes (every data row a DAQ writes) is split in place: the fields
/// borrow from the line. Building a `String` per field char by char was over half of
/// reading a trace.
fn split_fields(line: &str, delim: char) -> Result<Vec<Cow<'_, str>>, (usize, &'static str)> {
    if !line.contains('"') {
        return Ok(line.split(delim).map(|f| Cow::Borrowed(f.trim())).collect());
    }
    split_quoted_fields(line, delim).map(|v| v.into_iter().map(Cow::Owned).collect())
}

/// [`split_fields`] of a line with quotes, character by character.
fn split_quoted_fields(line: &str, delim: char) -> Result<Vec<String>, (usize, &'static str)> {
    let is_space = |c: char| (c == ' ' || c == '\t') && c != delim;
    let mut fields = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        while chars.peek().is_some_and(|c| is_space(*c)) {
            chars.next();
        }
        let mut field = String::new();
        if chars.peek() == Some(&'"') {
            chars.next();
            loop {
                match chars.next() {
                    None => return Err((fields.len(), "unterminated quote")),
                    Some('"') if chars.peek() == Some(&'"') => {
                        chars.next();
                        field.push('"');
                    }
                    Some('"') => break,
                    Some(c) => field.push(c),
                }
            }
            while chars.peek().is_some_and(|c| is_space(*c)) {
                chars.next();
            }
            match chars.next() {
                None => {
                    fields.push(field.trim().to_string());
                    return Ok(fields);
                }
                Some(c) if c == delim => fields.push(field.trim().to_string()),
                Some(_) => return Err((fields.len(), "text after a closing quote")),
            }
        } else {
            loop {
                match chars.next() {
                    None => {
                        fields.push(field.trim().to_string());
                        return Ok(fields);
                    }
                    Some(c) if c == delim => break,
                    Some(c) => field.push(c),
                }
            }
            fields.push(field.trim().to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-place split of a line without quotes gives the fields the
    /// character-by-character splitter gives, for every delimiter the reader detects and
    /// the blanks, empty and trailing fields a DAQ writes.
    #[test]
    fn unquoted_lines_split_in_place_as_the_quote_aware_splitter_does() {
        let lines = [
            "0.001,1.5e5,2,3",
            " 0.001 , 1.5e5 ,\t2,3 \r",
            "a,,b,",
            "",
            ",",
            "  x  ",
            "1;2;3",
            "1\t 2\t3",
            "1 2  3",
            "1|2|ü|4",
        ];
        for line in lines {
            for delim in [',', ';', '\t', ' ', '|'] {
                let fast: Vec<String> = split_fields(line, delim)
                    .unwrap()
                    .into_iter()
                    .map(Cow::into_owned)
                    .collect();
                let slow = split_quoted_fields(line, delim).unwrap();
                assert_eq!(fast, slow, "line {line:?}, delimiter {delim:?}");
            }
        }
        // A quoted field still goes through the quote-aware path.
        let q = split_fields("\"a,b\", \"say \"\"hi\"\"\",3", ',').unwrap();
        assert_eq!(q, vec!["a,b", "say \"hi\"", "3"]);
    }
}
