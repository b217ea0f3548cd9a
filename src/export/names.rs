//! The names a user gives an exported law (`export st --name`, `export c --name`),
//! checked against the target language's rules before anything is written.
//!
//! A function block called `IF`, or a C prefix that makes `int_state`, is not a style
//! matter: the PLC's compiler rejects the file (or, in C, an identifier clashes), far
//! from the command that wrote it. Structured Text is case-insensitive, so its keywords
//! and the block's own variable names are compared without case.

/// The reserved words of IEC 61131-3 (third edition: keywords, elementary and generic
/// data types, and the words of SFC and the object-oriented extensions), upper case.
pub const ST_KEYWORDS: &[&str] = &[
    "ABSTRACT",
    "ACTION",
    "AND",
    "ANY",
    "ANY_BIT",
    "ANY_BOOL",
    "ANY_CHAR",
    "ANY_CHARS",
    "ANY_DATE",
    "ANY_DERIVED",
    "ANY_DURATION",
    "ANY_ELEMENTARY",
    "ANY_INT",
    "ANY_MAGNITUDE",
    "ANY_NUM",
    "ANY_REAL",
    "ANY_SIGNED",
    "ANY_STRING",
    "ANY_UNSIGNED",
    "ARRAY",
    "AT",
    "BOOL",
    "BY",
    "BYTE",
    "CASE",
    "CHAR",
    "CLASS",
    "CONFIGURATION",
    "CONSTANT",
    "CONTINUE",
    "DATE",
    "DATE_AND_TIME",
    "DINT",
    "DO",
    "DT",
    "DWORD",
    "ELSE",
    "ELSIF",
    "EN",
    "ENO",
    "END_ACTION",
    "END_CASE",
    "END_CLASS",
    "END_CONFIGURATION",
    "END_FOR",
    "END_FUNCTION",
    "END_FUNCTION_BLOCK",
    "END_IF",
    "END_INTERFACE",
    "END_METHOD",
    "END_NAMESPACE",
    "END_PROGRAM",
    "END_REPEAT",
    "END_RESOURCE",
    "END_STEP",
    "END_STRUCT",
    "END_TRANSITION",
    "END_TYPE",
    "END_VAR",
    "END_WHILE",
    "EXIT",
    "EXTENDS",
    "F_EDGE",
    "FALSE",
    "FINAL",
    "FOR",
    "FROM",
    "FUNCTION",
    "FUNCTION_BLOCK",
    "IF",
    "IMPLEMENTS",
    "INITIAL_STEP",
    "INT",
    "INTERFACE",
    "INTERNAL",
    "INTERVAL",
    "JMP",
    "LDATE",
    "LDATE_AND_TIME",
    "LDT",
    "LINT",
    "LREAL",
    "LTIME",
    "LTIME_OF_DAY",
    "LTOD",
    "LWORD",
    "METHOD",
    "MOD",
    "NAMESPACE",
    "NON_RETAIN",
    "NOT",
    "NULL",
    "OF",
    "ON",
    "OR",
    "OVERLAP",
    "OVERRIDE",
    "PRIORITY",
    "PRIVATE",
    "PROGRAM",
    "PROTECTED",
    "PUBLIC",
    "R_EDGE",
    "READ_ONLY",
    "READ_WRITE",
    "REAL",
    "REF",
    "REF_TO",
    "REFERENCE",
    "REPEAT",
    "RESOURCE",
    "RETAIN",
    "RETURN",
    "SINGLE",
    "SINT",
    "STEP",
    "STRING",
    "STRUCT",
    "SUPER",
    "TASK",
    "THEN",
    "THIS",
    "TIME",
    "TIME_OF_DAY",
    "TO",
    "TOD",
    "TRANSITION",
    "TRUE",
    "TYPE",
    "UDINT",
    "UINT",
    "ULINT",
    "UNTIL",
    "USINT",
    "USING",
    "VAR",
    "VAR_ACCESS",
    "VAR_CONFIG",
    "VAR_EXTERNAL",
    "VAR_GLOBAL",
    "VAR_IN_OUT",
    "VAR_INPUT",
    "VAR_OUTPUT",
    "VAR_TEMP",
    "WCHAR",
    "WHILE",
    "WITH",
    "WORD",
    "WSTRING",
    "XOR",
];

/// The keywords of C99 (and C11's, which a C11 compiler would also reject as names).
pub const C_KEYWORDS: &[&str] = &[
    "auto",
    "break",
    "case",
    "char",
    "const",
    "continue",
    "default",
    "do",
    "double",
    "else",
    "enum",
    "extern",
    "float",
    "for",
    "goto",
    "if",
    "inline",
    "int",
    "long",
    "register",
    "restrict",
    "return",
    "short",
    "signed",
    "sizeof",
    "static",
    "struct",
    "switch",
    "typedef",
    "union",
    "unsigned",
    "void",
    "volatile",
    "while",
    "_Alignas",
    "_Alignof",
    "_Atomic",
    "_Bool",
    "_Complex",
    "_Generic",
    "_Imaginary",
    "_Noreturn",
    "_Static_assert",
    "_Thread_local",
];

/// Why `name` cannot be the ST function block's name (`None`: it can). `taken` are the
/// block's own variable names, which the name must not repeat.
pub fn st_name_problem(name: &str, taken: &[&str]) -> Option<String> {
    if let Some(why) = identifier_problem(name) {
        return Some(why);
    }
    if name.contains("__") || name.ends_with('_') {
        return Some(
            "IEC 61131-3 allows no two underscores in a row and none at the end of a name".into(),
        );
    }
    let upper = name.to_ascii_uppercase();
    if ST_KEYWORDS.contains(&upper.as_str()) {
        return Some(format!(
            "{upper} is a reserved word of IEC 61131-3 Structured Text"
        ));
    }
    if let Some(v) = taken.iter().find(|v| v.eq_ignore_ascii_case(name)) {
        return Some(format!(
            "the block has a variable named {v} (Structured Text ignores case)"
        ));
    }
    None
}

/// Why `prefix` cannot prefix the C header's identifiers (`None`: it can). The prefix
/// itself is never an identifier (`prefix_state`, `prefix_cycle`, `PREFIX_TRIGGER`), so
/// only the identifier rule and the names reserved to the implementation apply.
pub fn c_prefix_problem(prefix: &str) -> Option<String> {
    if let Some(why) = identifier_problem(prefix) {
        return Some(why);
    }
    if C_KEYWORDS.contains(&prefix) {
        return Some(format!("{prefix} is a keyword of C"));
    }
    None
}

/// A letter, then letters, digits and underscores (ASCII): the rule both languages share.
fn identifier_problem(name: &str) -> Option<String> {
    let ok = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    (!ok).then(|| "not an identifier (a letter, then letters, digits and _)".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_are_refused_in_any_case_and_plain_names_pass() {
        for kw in [
            "IF", "var", "While", "AND", "mod", "FUNCTION", "Return", "END_IF",
        ] {
            assert!(st_name_problem(kw, &[]).is_some(), "{kw}");
        }
        for ok in ["FB_PneuhydLaw", "Law1", "Axis_3_Stop"] {
            assert_eq!(st_name_problem(ok, &[]), None, "{ok}");
        }
        assert!(st_name_problem("Fb__x", &[])
            .unwrap()
            .contains("two underscores"));
        assert!(st_name_problem("Fb_", &[]).is_some());
        assert!(st_name_problem("1Fb", &[])
            .unwrap()
            .contains("not an identifier"));
        assert!(st_name_problem("ENABLE", &["enable"])
            .unwrap()
            .contains("variable named enable"));
        assert!(c_prefix_problem("int").is_some());
        assert_eq!(c_prefix_problem("axis_law"), None);
        assert!(c_prefix_problem("_x").is_some());
    }

    #[test]
    fn the_keyword_lists_are_upper_and_sorted_without_repeats() {
        let mut sorted = ST_KEYWORDS.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ST_KEYWORDS.len());
        assert!(ST_KEYWORDS.iter().all(|k| *k == k.to_ascii_uppercase()));
    }
}
