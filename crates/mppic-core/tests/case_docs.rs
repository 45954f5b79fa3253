//! `docs/case-files.md` stays in step with the parser, and the shipped
//! cases stay valid.

use std::path::{Path, PathBuf};

use mppic_core::case::FIELD_PATHS;
use mppic_core::CaseFile;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn doc() -> String {
    let path = root().join("docs/case-files.md");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn shipped_cases() -> Vec<PathBuf> {
    let mut cases: Vec<PathBuf> = std::fs::read_dir(root().join("cases"))
        .expect("cases/ exists")
        .map(|e| e.expect("readable entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    cases.sort();
    cases
}

/// Every field the parser knows appears in the doc as a backticked path.
#[test]
fn doc_names_every_field() {
    let doc = doc();
    let missing: Vec<&str> = FIELD_PATHS
        .iter()
        .copied()
        .filter(|p| !doc.contains(&format!("`{p}`")))
        .collect();
    assert!(
        missing.is_empty(),
        "docs/case-files.md does not describe these fields: {missing:?}"
    );
}

/// Every field a table row of the doc describes is one the parser knows.
#[test]
fn doc_describes_only_known_fields() {
    let doc = doc();
    let mut rows = 0;
    for line in doc.lines() {
        let Some(rest) = line.strip_prefix("| `") else {
            continue;
        };
        let field = &rest[..rest.find('`').expect("closing backtick")];
        rows += 1;
        assert!(
            FIELD_PATHS.contains(&field),
            "docs/case-files.md describes `{field}`, which the parser does not know"
        );
    }
    assert!(
        rows >= FIELD_PATHS.len(),
        "only {rows} field rows in the doc"
    );
}

/// The full example in the doc is quickstart.ron, and parses.
#[test]
fn doc_example_is_quickstart() {
    let doc = doc();
    let section = &doc[doc.find("## A complete small case").expect("section")..];
    let start = section.find("```ron\n").expect("ron block") + "```ron\n".len();
    let block = &section[start..start + section[start..].find("```").expect("block end")];
    let from_doc = CaseFile::parse(block, Path::new("docs/case-files.md")).expect("doc example");
    let (shipped, _) = CaseFile::read(&root().join("cases/quickstart.ron")).expect("quickstart");
    assert_eq!(
        from_doc, shipped,
        "the doc's example differs from cases/quickstart.ron"
    );
}

/// Every shipped case parses, validates, and is named after its file.
#[test]
fn shipped_cases_parse_and_validate() {
    let cases = shipped_cases();
    assert!(
        cases.len() >= 9,
        "expected the paper's cases, found {cases:?}"
    );
    for path in &cases {
        let (case, text) = CaseFile::load(path).unwrap_or_else(|e| panic!("{e}"));
        case.validate(&text, path).unwrap_or_else(|e| panic!("{e}"));
        let stem = path.file_stem().and_then(|s| s.to_str()).expect("stem");
        assert_eq!(
            case.name,
            stem,
            "{}: name differs from the file name",
            path.display()
        );
    }
    for name in [
        "quickstart",
        "sedimentation-1d",
        "rayleigh-taylor-a0.17",
        "rayleigh-taylor-a0.29",
        "rayleigh-taylor-a0.47",
        "rayleigh-taylor-a0.5",
        "gravity-settling",
        "particle-jet",
    ] {
        assert!(
            cases
                .iter()
                .any(|p| p.file_stem().is_some_and(|s| s == name)),
            "cases/{name}.ron is missing"
        );
    }
}

/// The velocity correction is chosen by name, defaults to SIMPLEC, and a
/// misspelt name is an error that names the field's place in the file.
#[test]
fn velocity_correction_is_read_by_name() {
    // Problem D names no solver, so it gets the default.
    let path = root().join("cases/particle-jet.ron");
    let text = std::fs::read_to_string(&path).unwrap();
    let shipped = CaseFile::parse(&text, &path).unwrap();
    assert_eq!(
        shipped.solver.velocity_correction,
        mppic_core::case::VelocityCorrectionConfig::Simplec
    );
    for named in ["fluidized-bed.ron", "gravity-settling.ron"] {
        let path = root().join("cases").join(named);
        let case = CaseFile::parse(&std::fs::read_to_string(&path).unwrap(), &path).unwrap();
        assert_eq!(
            case.solver.velocity_correction,
            mppic_core::case::VelocityCorrectionConfig::NeighbourCorrector,
            "{named}"
        );
    }
    let anchor = "    time: Time(";
    assert!(text.contains(anchor));
    let with = text.replacen(
        anchor,
        "    solver: Solver(velocity_correction: NeighbourCorrector),\n    time: Time(",
        1,
    );
    let chosen = CaseFile::parse(&with, &path).unwrap();
    assert_eq!(
        chosen.solver.velocity_correction,
        mppic_core::case::VelocityCorrectionConfig::NeighbourCorrector
    );
    let misspelt = text.replacen(
        anchor,
        "    solver: Solver(velocity_correction: Piso),\n    time: Time(",
        1,
    );
    let err = CaseFile::parse(&misspelt, &path).unwrap_err().to_string();
    assert!(
        err.contains("Piso") && err.contains("particle-jet.ron"),
        "{err}"
    );
}
