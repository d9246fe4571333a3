//! Reading a robot file: TOML parsed into a robot's description, with errors that name the key.
//!
//! A robot's description is a serde struct whose tables refuse unknown fields. serde's own
//! message names only the field ("unknown field `gravityy`"); a user with a file of ten tables
//! wants to know which table it is in. [`parse`] names it as `section.key`
//! (`simulation.gravityy`), the way the range checks of every robot name theirs, so that every
//! robot file, whatever the robot, reports a mistake in the same words.

use crate::error::{RobotError, RobotResult};
use serde::de::DeserializeOwned;

/// Parses `text` as a robot description `T`. A parse error is a [`RobotError::Config`] whose key
/// is `section.key` (the last `[section]` header before the error), the table's own name where
/// a whole top-level table of `top_level` is missing, or the key alone at the top level.
pub fn parse<T: DeserializeOwned>(text: &str, top_level: &[&str]) -> RobotResult<T> {
    toml::from_str(text).map_err(|e| {
        let (key, msg) = error_key(text, &e, top_level);
        RobotError::Config { key, msg }
    })
}

/// The key a TOML parse error of `text` is about (named as [`parse`] names it), and its
/// message: for a robot crate with an error type of its own.
pub fn error_key(text: &str, err: &toml::de::Error, top_level: &[&str]) -> (String, String) {
    let msg = err.message().trim().to_string();
    // serde names the field between backticks: "missing field `x`", "unknown field `x`, ...".
    let field = msg.split('`').nth(1).unwrap_or_default().to_string();
    // A missing key's span is its whole table, an unknown key's span the key itself: in both
    // cases the table is the last header that starts before the span ends.
    let section = err.span().and_then(|span| {
        text[..span.end.min(text.len())]
            .lines()
            .rev()
            .find_map(|l| {
                let t = l.trim();
                (t.starts_with('[') && !t.starts_with("[["))
                    .then(|| t.trim_matches(|c| c == '[' || c == ']').trim().to_string())
            })
    });
    let missing_top_level = msg.starts_with("missing field") && top_level.contains(&field.as_str());
    let key = match (section, field.is_empty()) {
        (Some(_), false) if missing_top_level => field,
        (Some(s), false) => format!("{s}.{field}"),
        (None, false) => field,
        (Some(s), true) => s,
        (None, true) => String::new(),
    };
    (key, msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        a: f64,
        b: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct File {
        name: String,
        first: Inner,
        second: Inner,
    }

    const TOP: &[&str] = &["name", "first", "second"];
    const GOOD: &str = "name = \"x\"\n\n[first]\na = 1.0\nb = 2.0\n\n[second]\na = 3.0\nb = 4.0\n";

    fn key_of(text: &str) -> String {
        match parse::<File>(text, TOP) {
            Err(RobotError::Config { key, .. }) => key,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_good_file_parses() {
        assert!(parse::<File>(GOOD, TOP).is_ok());
    }

    #[test]
    fn an_unknown_key_is_named_with_its_table() {
        assert_eq!(
            key_of(&GOOD.replace("a = 3.0", "a = 3.0\nc = 1.0")),
            "second.c"
        );
        assert_eq!(
            key_of(&GOOD.replace("a = 1.0", "a = 1.0\nc = 1.0")),
            "first.c"
        );
    }

    #[test]
    fn a_missing_key_is_named_with_its_table() {
        assert_eq!(key_of(&GOOD.replace("b = 4.0\n", "")), "second.b");
        assert_eq!(key_of(&GOOD.replace("b = 2.0\n", "")), "first.b");
    }

    #[test]
    fn a_missing_table_or_top_level_key_is_named_alone() {
        assert_eq!(
            key_of(&GOOD.replace("[second]\na = 3.0\nb = 4.0\n", "")),
            "second"
        );
        assert_eq!(key_of(&GOOD.replace("name = \"x\"\n", "")), "name");
    }
}
