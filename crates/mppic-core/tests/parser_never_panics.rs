//! The case parser and validator never panic, whatever the input: arbitrary
//! bytes, and shipped cases with random edits (bytes changed, lines deleted
//! or duplicated, numbers replaced by extreme or non-numeric values). For
//! inputs that validate and are small, `Simulation::new` must not panic
//! either (an `Err` is fine).
//!
//! 64 cases per property by default; `PROPTEST_CASES=N` runs more.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mppic_core::{CaseFile, Simulation};
use proptest::prelude::*;
use proptest::test_runner::Config;

/// The largest case `Simulation::new` is tried on (cells, parcels).
const MAX_CELLS: usize = 4096;
const MAX_PARCELS: usize = 20_000;

fn config() -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}

/// Shrink a case's text so that it builds in milliseconds: at most 8 cells
/// per axis and 500 parcels per region.
fn shrink(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    loop {
        let cells = rest.find("cells: (");
        let parcels = rest.find("parcels: ");
        let (at, is_cells) = match (cells, parcels) {
            (Some(c), Some(p)) if c < p => (c, true),
            (Some(c), None) => (c, true),
            (_, Some(p)) => (p, false),
            (None, None) => break,
        };
        if is_cells {
            let start = at + "cells: (".len();
            let Some(len) = rest[start..].find(')') else {
                break;
            };
            let counts: Vec<String> = rest[start..start + len]
                .split(',')
                .map(|c| match c.trim().parse::<usize>() {
                    Ok(n) => n.min(8).to_string(),
                    Err(_) => c.trim().to_string(),
                })
                .collect();
            out.push_str(&rest[..start]);
            out.push_str(&counts.join(", "));
            rest = &rest[start + len..];
        } else {
            let start = at + "parcels: ".len();
            let len = rest[start..]
                .find(|c: char| !c.is_ascii_digit())
                .unwrap_or(rest.len() - start);
            out.push_str(&rest[..start]);
            match rest[start..start + len].parse::<usize>() {
                Ok(n) => out.push_str(&n.min(500).to_string()),
                Err(_) => out.push_str(&rest[start..start + len]),
            }
            rest = &rest[start + len..];
        }
    }
    out.push_str(rest);
    out
}

/// The shipped cases, each as shipped and shrunk.
fn seeds() -> &'static [(PathBuf, String)] {
    static SEEDS: OnceLock<Vec<(PathBuf, String)>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases");
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("cases/")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "ron"))
            .collect();
        paths.sort();
        let mut seeds = Vec::new();
        for p in paths {
            let text = std::fs::read_to_string(&p).expect("case text");
            seeds.push((p.clone(), shrink(&text)));
            seeds.push((p, text));
        }
        assert!(!seeds.is_empty());
        seeds
    })
}

/// Values a number in a case is replaced by.
const EXTREMES: &[&str] = &[
    "-1e308",
    "1e308",
    "1e999",
    "-1e999",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "0",
    "-0",
    "0.0",
    "1e-320",
    "-1",
    "-1.0",
    "4096",
    "4097",
    "65536",
    "99999999999999999999",
    "0.5",
    "1",
    "1e-12",
    "2",
    "\"x\"",
    "",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Set the byte at (position mod length) to a value.
    Byte(usize, u8),
    /// Delete line (index mod lines).
    DeleteLine(usize),
    /// Duplicate line (index mod lines).
    DuplicateLine(usize),
    /// Replace number (index mod numbers) by `EXTREMES[k]`.
    Number(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Byte(i, b)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), 0..EXTREMES.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
        (any::<usize>(), 0..EXTREMES.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
    ]
}

/// Byte ranges of the numbers in `text` (a digit run with sign, point, exponent).
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            && (i == 0
                || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_' || b[i - 1] == b'.'));
        if !starts {
            i += 1;
            continue;
        }
        let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
        let mut j = i;
        while j < b.len()
            && (b[j].is_ascii_digit()
                || b[j] == b'.'
                || b[j] == b'e'
                || b[j] == b'E'
                || ((b[j] == b'-' || b[j] == b'+') && matches!(b[j - 1], b'e' | b'E')))
        {
            j += 1;
        }
        out.push((start, j));
        i = j;
    }
    out
}

fn apply(text: &str, m: &Mutation) -> Vec<u8> {
    match *m {
        Mutation::Byte(i, v) => {
            let mut b = text.as_bytes().to_vec();
            if !b.is_empty() {
                let n = b.len();
                b[i % n] = v;
            }
            b
        }
        Mutation::DeleteLine(i) | Mutation::DuplicateLine(i) => {
            let mut lines: Vec<&str> = text.split_inclusive('\n').collect();
            if !lines.is_empty() {
                let n = i % lines.len();
                if matches!(m, Mutation::DeleteLine(_)) {
                    lines.remove(n);
                } else {
                    lines.insert(n, lines[n]);
                }
            }
            lines.concat().into_bytes()
        }
        Mutation::Number(i, k) => {
            let nums = numbers(text);
            if nums.is_empty() {
                return text.as_bytes().to_vec();
            }
            let (s, e) = nums[i % nums.len()];
            format!("{}{}{}", &text[..s], EXTREMES[k], &text[e..]).into_bytes()
        }
    }
}

/// Parse, validate and, for a small valid case, build the simulation.
/// Returns how far it got (for the tests' sanity checks).
fn exercise(bytes: &[u8]) -> Stage {
    let text = String::from_utf8_lossy(bytes);
    let file = Path::new("fuzz.ron");
    let Ok(case) = CaseFile::parse(&text, file) else {
        return Stage::ParseError;
    };
    if let Err(e) = case.validate(&text, file) {
        // Errors of values carry the field; the message is never empty.
        assert!(e.field.is_some() && !e.message.is_empty(), "{e:?}");
        return Stage::Invalid;
    }
    let cells: usize = case.domain.cells.iter().product();
    let parcels: usize = case.initial.iter().map(|r| r.parcels).sum();
    if cells > MAX_CELLS || parcels > MAX_PARCELS {
        return Stage::ValidLarge;
    }
    let _ = Simulation::new(case);
    Stage::Built
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    ParseError,
    Invalid,
    ValidLarge,
    Built,
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..1024)) {
        exercise(&bytes);
    }

    #[test]
    fn arbitrary_text_in_a_case(
        seed in any::<proptest::sample::Index>(),
        junk in "[ -~\n]{0,64}",
        at in any::<proptest::sample::Index>(),
    ) {
        let (_, text) = &seeds()[seed.index(seeds().len())];
        let cut = at.index(text.len() + 1);
        let cut = (0..=cut).rev().find(|&c| text.is_char_boundary(c)).unwrap_or(0);
        let mutated = format!("{}{junk}{}", &text[..cut], &text[cut..]);
        exercise(mutated.as_bytes());
    }

    #[test]
    fn mutated_shipped_cases(
        seed in any::<proptest::sample::Index>(),
        mutations in proptest::collection::vec(mutation(), 1..4),
    ) {
        let (_, text) = &seeds()[seed.index(seeds().len())];
        let mut bytes = text.as_bytes().to_vec();
        for m in &mutations {
            let current = String::from_utf8_lossy(&bytes).into_owned();
            bytes = apply(&current, m);
        }
        exercise(&bytes);
    }
}

/// The seeds themselves are valid, and the shrunk ones build: the mutation
/// tests start from inputs that reach `Simulation::new`.
#[test]
fn seeds_validate_and_shrunk_seeds_build() {
    let mut built = 0;
    for (path, text) in seeds() {
        let case = CaseFile::parse(text, path).unwrap_or_else(|e| panic!("{e}"));
        case.validate(text, path).unwrap_or_else(|e| panic!("{e}"));
        if exercise(text.as_bytes()) == Stage::Built {
            built += 1;
        }
    }
    assert!(
        built >= seeds().len() / 2,
        "only {built} seeds small enough to build"
    );
}

/// Every replacement value, in every number of the quickstart case, one at a time.
#[test]
fn every_extreme_in_every_number_of_quickstart() {
    let (_, text) = seeds()
        .iter()
        .find(|(p, t)| p.ends_with("quickstart.ron") && t.contains("parcels: 500"))
        .expect("shrunk quickstart");
    let count = numbers(text).len();
    assert!(count > 20, "numbers found: {count}");
    for i in 0..count {
        for k in 0..EXTREMES.len() {
            exercise(&apply(text, &Mutation::Number(i, k)));
        }
    }
}
