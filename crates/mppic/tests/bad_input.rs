//! One test per kind of bad case file: `mppic` exits with code 2 and the
//! message names the file, the line and the field, and what is wrong.

mod common;

use common::{line_of, mppic, scratch, write, TINY_BOX};

/// `TINY_BOX` with `from` replaced by `to` (which must occur).
fn edit(from: &str, to: &str) -> String {
    assert!(TINY_BOX.contains(from), "`{from}` not in the tiny box");
    TINY_BOX.replacen(from, to, 1)
}

/// Writes `text` as `<test>.ron`, runs `mppic check` on it, asserts exit
/// code 2, no panic, and that stderr starts with `<test>.ron:<line>:` and
/// contains every one of `expect`. Returns stderr.
fn rejected(test: &str, text: &str, line: usize, expect: &[&str]) -> String {
    let dir = scratch(test);
    let path = write(&dir, &format!("{test}.ron"), text);
    let run = mppic(&["check", path.to_str().unwrap()]);
    let err = run.stderr;
    assert_eq!(run.code, Some(2), "{test}: exit code; stderr:\n{err}");
    assert!(!err.contains("panicked"), "{test}: {err}");
    let located = format!("error: {}:{line}:", path.display());
    assert!(
        err.starts_with(&located),
        "{test}: expected `{located}…`, got:\n{err}"
    );
    for e in expect {
        assert!(err.contains(e), "{test}: expected `{e}` in:\n{err}");
    }
    err
}

#[test]
fn the_base_case_is_good() {
    assert_eq!(line_of(TINY_BOX, "name:"), 3);
    let dir = scratch("base-good");
    let path = write(&dir, "base.ron", TINY_BOX);
    let run = mppic(&["check", path.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
}

#[test]
fn syntax_error_gives_the_line() {
    // The comma after gravity is missing: reported where the next field starts.
    let text = edit("gravity: (0.0, 0.0, -9.8),", "gravity: (0.0, 0.0, -9.8)");
    rejected(
        "syntax",
        &text,
        line_of(&text, "fluid:"),
        &["field `gravity`", "comma"],
    );
    // A stray closing parenthesis.
    let text = edit("gravity: (0.0, 0.0, -9.8),", "gravity: (0.0, 0.0, -9.8)),");
    rejected("syntax-paren", &text, 5, &[]);
    // A file cut off half way.
    let text = &TINY_BOX[..TINY_BOX.find("    drag:").unwrap()];
    rejected("syntax-truncated", text, text.lines().count(), &["end"]);
}

#[test]
fn unknown_field_is_named() {
    let text = edit("gravity:", "gravty:");
    rejected(
        "unknown-field",
        &text,
        line_of(&text, "gravty"),
        &["`gravty`", "`gravity`"],
    );
    let text = edit("viscosity: 1.8e-5)", "viscosity: 1.8e-5, colour: 3)");
    rejected(
        "unknown-nested-field",
        &text,
        line_of(&text, "colour"),
        &["field `fluid`", "`colour`", "`density`", "`viscosity`"],
    );
}

#[test]
fn missing_duplicate_and_misspelt_variant_are_named() {
    let text = edit("    drag: Snider2001,\n", "");
    let err = rejected(
        "missing-field",
        &text,
        line_of(&text, "\n)") + 1,
        &["`drag`"],
    );
    assert!(err.contains("missing"), "{err}");
    let text = edit(
        "drag: Snider2001,",
        "drag: Snider2001, drag: Constant(coefficient: 1.0),",
    );
    rejected(
        "duplicate-field",
        &text,
        line_of(&text, "drag:"),
        &["duplicate", "`drag`"],
    );
    let text = edit("drag: Snider2001", "drag: Snyder2001");
    rejected(
        "unknown-variant",
        &text,
        line_of(&text, "drag:"),
        &[
            "field `drag`",
            "`Snyder2001`",
            "`Snider2001`",
            "`HinderedStokes`",
        ],
    );
}

#[test]
fn wrong_type_names_the_field() {
    let text = edit("cells: (4, 4, 4)", "cells: (4, \"four\", 4)");
    rejected(
        "wrong-type-count",
        &text,
        4,
        &["field `domain.cells`", "integer"],
    );
    let text = edit("density: 2500.0", "density: \"heavy\"");
    rejected(
        "wrong-type-float",
        &text,
        8,
        &["field `species[0].density`", "float"],
    );
    let text =
        edit("species: [", "species: (").replacen("    ],\n    initial", "    ),\n    initial", 1);
    rejected("wrong-type-list", &text, 7, &["field `species`"]);
}

#[test]
fn negative_density_is_out_of_range() {
    let text = edit("density: 2500.0", "density: -2500.0");
    rejected(
        "negative-particle-density",
        &text,
        8,
        &[
            "field `species[0].density`",
            "must be in (0, 100000] kg/m³",
            "got -2500",
        ],
    );
    let text = edit("density: 1.2", "density: -1.2");
    rejected(
        "negative-fluid-density",
        &text,
        6,
        &[
            "field `fluid.density`",
            "must be in (0, 100000] kg/m³",
            "got -1.2",
        ],
    );
}

#[test]
fn negative_viscosity_is_out_of_range() {
    let text = edit("viscosity: 1.8e-5", "viscosity: -1.8e-5");
    rejected(
        "negative-viscosity",
        &text,
        6,
        &["field `fluid.viscosity`", "kg/(m s)", "got -1.8e-5"],
    );
    // The paper's drag divides by μf: zero is refused too.
    let text = edit("viscosity: 1.8e-5", "viscosity: 0.0");
    rejected(
        "zero-viscosity",
        &text,
        6,
        &["field `fluid.viscosity`", "must be in (0, 1000]", "got 0"],
    );
}

#[test]
fn close_pack_outside_zero_one() {
    for (i, v) in ["0.0", "1.0", "1.5", "-0.6"].iter().enumerate() {
        let text = edit("close_pack: 0.6", &format!("close_pack: {v}"));
        rejected(
            &format!("close-pack-{i}"),
            &text,
            15,
            &["field `stress.model.close_pack`", "must be in (0, 1)"],
        );
    }
}

#[test]
fn momentum_tolerance_must_be_below_the_outer_tolerance() {
    // The outer residual is the momentum solves' measure: a momentum
    // tolerance at or above it leaves nearly every step at the outer cap.
    let text = edit(
        "    time: Time(",
        "    solver: Solver(momentum: Tolerance(relative: 1.0e-6, absolute: 1.0e-14, max_iterations: 200)),\n    time: Time(",
    );
    rejected(
        "momentum-tolerance",
        &text,
        line_of(&text, "solver:"),
        &[
            "field `solver.momentum`",
            "must be below solver.outer_tolerance",
        ],
    );
}

#[test]
fn time_step_must_be_positive() {
    for (i, v) in ["0.0", "-0.001"].iter().enumerate() {
        let text = edit("step: 0.001", &format!("step: {v}"));
        rejected(
            &format!("time-step-{i}"),
            &text,
            19,
            &[
                "field `time.step`",
                "must be in (0, 10] s",
                &format!("got {}", v.trim_end_matches(".0")),
            ],
        );
    }
}

#[test]
fn zero_cells() {
    let text = edit("cells: (4, 4, 4)", "cells: (4, 0, 4)");
    rejected(
        "zero-cells",
        &text,
        4,
        &["field `domain.cells`", "[1, 4096]", "[4, 0, 4]"],
    );
}

#[test]
fn end_time_before_start() {
    let text = edit("end: 0.01)", "end: 0.01, start: 0.02)");
    rejected(
        "end-before-start",
        &text,
        19,
        &["field `time.end`", "after time.start (0.02 s)", "got 0.01"],
    );
    let text = edit("end: 0.01)", "end: -1.0)");
    rejected("end-negative", &text, 19, &["field `time.end`", "got -1"]);
}

#[test]
fn region_outside_the_domain() {
    let text = edit("max: (0.04, 0.04, 0.04)", "max: (0.04, 0.05, 0.04)");
    rejected(
        "region-outside",
        &text,
        11,
        &["field `initial[0].max`", "leaves the domain", "0.05"],
    );
    let text = edit("min: (0.0, 0.0, 0.02)", "min: (-0.01, 0.0, 0.02)");
    rejected(
        "region-below",
        &text,
        11,
        &["field `initial[0].min`", "leaves the domain"],
    );
}

const PATCHES: &str = r#"    boundaries: [
        Patch(name: "top", side: ZMax, region: Rectangle(min: (0.0, 0.0), max: (0.02, 0.04)), kind: PressureOpening(pressure: 0.0)),
        Patch(name: "vent", side: ZMax, region: Circle(centre: (0.03, 0.02), radius: 0.005), kind: PressureOpening(pressure: 0.0)),
    ],
    walls:"#;

#[test]
fn patches_with_openings_are_good() {
    let dir = scratch("patches-good");
    let path = write(&dir, "patches.ron", &edit("    walls:", PATCHES));
    let run = mppic(&["check", path.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
}

#[test]
fn patch_outside_its_side() {
    let text = edit(
        "    walls:",
        &PATCHES.replace("max: (0.02, 0.04)", "max: (0.02, 0.06)"),
    );
    rejected(
        "patch-outside",
        &text,
        line_of(&text, "name: \"top\""),
        &[
            "field `boundaries[0].region`",
            "`top`",
            "leaves the side",
            "z-max",
        ],
    );
    let text = edit(
        "    walls:",
        &PATCHES.replace("radius: 0.005", "radius: 0.015"),
    );
    rejected(
        "circle-outside",
        &text,
        line_of(&text, "name: \"vent\""),
        &["field `boundaries[1].region`", "`vent`", "leaves the side"],
    );
}

#[test]
fn overlapping_patches() {
    let text = edit(
        "    walls:",
        &PATCHES.replace("centre: (0.03, 0.02)", "centre: (0.02, 0.02)"),
    );
    rejected(
        "patch-overlap",
        &text,
        line_of(&text, "name: \"vent\""),
        &[
            "field `boundaries[1].region`",
            "`top` and `vent`",
            "overlap",
        ],
    );
}

#[test]
fn unknown_species_name() {
    let text = edit("Region(species: \"sand\"", "Region(species: \"snad\"");
    rejected(
        "unknown-species",
        &text,
        11,
        &[
            "field `initial[0].species`",
            "unknown species `snad`",
            "defined: `sand`",
        ],
    );
}

#[test]
fn name_must_be_a_file_name() {
    let text = edit("name: \"tiny-box\"", "name: \"../escape\"");
    rejected("name-path", &text, 3, &["field `name`", "plain file name"]);
}

#[test]
fn output_folder_that_cannot_be_written() {
    let dir = scratch("unwritable-out");
    let path = write(&dir, "tiny-box.ron", TINY_BOX);
    let blocker = write(&dir, "a-file", "not a folder");
    let out = blocker.join("out");
    let run = mppic(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2), "stderr:\n{}", run.stderr);
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
    assert!(
        run.stderr.contains("output folder") && run.stderr.contains(out.to_str().unwrap()),
        "{}",
        run.stderr
    );
}

#[test]
fn run_rejects_bad_input_like_check() {
    let dir = scratch("run-bad");
    let path = write(&dir, "bad.ron", &edit("step: 0.001", "step: 0.0"));
    let out = dir.join("out");
    let run = mppic(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2), "stderr:\n{}", run.stderr);
    assert!(run.stderr.contains("field `time.step`"), "{}", run.stderr);
    assert!(!out.exists(), "nothing is written for a bad case");
    let run = mppic(&["run", dir.join("absent.ron").to_str().unwrap()]);
    assert_eq!(run.code, Some(2), "stderr:\n{}", run.stderr);
    assert!(run.stderr.contains("absent.ron"), "{}", run.stderr);
}
