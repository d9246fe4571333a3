//! The crate's modules depend on each other one way only.
//!
//! Each module may name (`crate::module...`, in code or in doc links) only the modules *below*
//! it in [`LAYERS`]: the rows' storage knows nothing of assembly, assembly knows nothing of the
//! buffer that owns it, and the buffer knows nothing of its file format. The test reads the
//! sources as text (`include_str!`), so a new cycle fails here before it can grow.

/// Bottom to top. A module may depend on the modules before it.
const LAYERS: [(&str, &str); 11] = [
    ("error", include_str!("../src/error.rs")),
    ("sync", include_str!("../src/sync.rs")),
    ("config", include_str!("../src/config.rs")),
    ("index", include_str!("../src/index.rs")),
    ("store", include_str!("../src/store.rs")),
    ("ring", include_str!("../src/ring.rs")),
    ("storage", include_str!("../src/storage.rs")),
    ("assemble", include_str!("../src/assemble.rs")),
    ("buffer", include_str!("../src/buffer.rs")),
    ("persist", include_str!("../src/persist.rs")),
    ("lib", include_str!("../src/lib.rs")),
];

/// The crate modules a source names after `crate::` (also inside `crate::{a, b::c}` groups).
fn crate_modules(src: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.trim_start()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    let mut rest = src;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // top-level items of the group: split at commas outside nested braces
            let (mut depth, mut start) = (0usize, 0usize);
            for (k, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => {
                        out.push(ident(&group[start..k]));
                        break;
                    }
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.push(ident(&group[start..k]));
                        start = k + 1;
                    }
                    _ => {}
                }
            }
        } else {
            out.push(ident(rest));
        }
    }
    out.retain(|m| !m.is_empty());
    out
}

#[test]
fn modules_depend_on_lower_layers_only() {
    let rank = |m: &str| LAYERS.iter().position(|(name, _)| *name == m);
    let mut violations = Vec::new();
    for (me, (name, src)) in LAYERS.iter().enumerate() {
        for used in crate_modules(src) {
            match rank(&used) {
                Some(r) if r < me => {}
                Some(r) if r == me => {}
                Some(_) => violations.push(format!("{name} names crate::{used}")),
                // an item re-exported at the crate root (only the root itself may name those)
                None if *name == "lib" => {}
                None => violations.push(format!("{name} names crate::{used}, not a module")),
            }
        }
    }
    assert!(
        violations.is_empty(),
        "dependencies must run one way ({}):\n  {}",
        LAYERS.map(|l| l.0).join(" <- "),
        violations.join("\n  ")
    );
}

#[test]
fn every_module_is_placed_in_a_layer() {
    let lib = LAYERS.last().unwrap().1;
    for line in lib.lines() {
        let line = line.trim();
        let decl = line
            .strip_prefix("pub mod ")
            .or_else(|| line.strip_prefix("mod "));
        if let Some(m) = decl.and_then(|d| d.strip_suffix(';')) {
            assert!(
                LAYERS.iter().any(|(name, _)| *name == m),
                "module {m} is missing from LAYERS in tests/structure.rs"
            );
        }
    }
}

#[test]
fn the_parser_sees_grouped_and_nested_paths() {
    let src = "use crate::{ring::SlotRing, store::{Row, Store}};\nlet x = crate::buffer::Shared;";
    assert_eq!(crate_modules(src), ["ring", "store", "buffer"]);
}
