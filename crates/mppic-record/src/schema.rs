//! The JSON Schemas (draft 2020-12) of the recording's messages.
//!
//! Floating-point values are declared `"type": "number"` so that Foxglove
//! plots them; a non-finite value (only ever in the last frame of a run that
//! stopped on one) is written as the string `"NaN"`, `"Infinity"` or
//! `"-Infinity"`.

use serde_json::{json, Value};

/// Schema name of the `/run` message.
pub const RUN_SCHEMA_NAME: &str = "mppic.RunMetadata";
/// Schema name of the `/diagnostics` messages.
pub const DIAGNOSTICS_SCHEMA_NAME: &str = "mppic.StepDiagnostics";
/// Schema name of the `/frame/fields` messages.
pub const FIELDS_SCHEMA_NAME: &str = "mppic.FrameFields";
/// Schema name of the `/frame/parcels` messages.
pub const PARCELS_SCHEMA_NAME: &str = "mppic.FrameParcels";
/// MCAP schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

fn num(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

fn int(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": description })
}

fn array_of(items: Value, description: &str) -> Value {
    json!({ "type": "array", "items": items, "description": description })
}

fn triple(items: Value, description: &str) -> Value {
    json!({ "type": "array", "items": items, "minItems": 3, "maxItems": 3, "description": description })
}

fn object(title: &str, description: &str, properties: Value, optional: &[&str]) -> Value {
    let required: Vec<&String> = properties
        .as_object()
        .map(|m| {
            m.keys()
                .filter(|k| !optional.contains(&k.as_str()))
                .collect()
        })
        .unwrap_or_default();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    })
}

fn grid() -> Value {
    json!({
        "type": "object",
        "description": "Uniform Cartesian grid of the cell fields",
        "properties": {
            "cells": triple(json!({"type": "integer", "minimum": 0}), "cells along x, y, z"),
            "spacing": triple(json!({"type": "number"}), "cell size along x, y, z [m]"),
            "origin": triple(json!({"type": "number"}), "low corner of the domain [m]"),
        },
        "required": ["cells", "spacing", "origin"],
    })
}

/// Schema of [`crate::RunMetadata`] (topic `/run`).
pub fn run_schema() -> Value {
    object(
        RUN_SCHEMA_NAME,
        "What the recording is a recording of",
        json!({
            "case_name": {"type": "string", "description": "name of the case"},
            "case_text": {"type": "string", "description": "the case file, verbatim"},
            "version": {"type": "string", "description": "program version"},
            "threads": int("worker threads"),
            "grid": grid(),
            "started_utc": {"type": "string", "description": "wall-clock start, ISO 8601 UTC"},
        }),
        &["started_utc"],
    )
}

/// Schema of [`crate::StepDiagnostics`] (topic `/diagnostics`).
pub fn diagnostics_schema() -> Value {
    object(
        DIAGNOSTICS_SCHEMA_NAME,
        "Diagnostics of one time step",
        json!({
            "step": int("step number"),
            "time": num("simulated time at the end of the step [s]"),
            "dt": num("time step [s]"),
            "parcels": int("parcels in the domain"),
            "mass_inside": num("particle mass inside the domain [kg]"),
            "mass_in": num("particle mass that entered since the start [kg]"),
            "mass_out": num("particle mass that left since the start [kg]"),
            "max_volume_fraction": num("largest particle volume fraction θp [-]"),
            "continuity_residual": num("largest fluid continuity residual"),
            "volume_mismatch": num("largest θp change the pressure equation missed [-]"),
            "max_velocity": num("largest fluid or particle speed [m/s]"),
            "courant": num("largest Courant number [-]"),
            "pressure_iterations": int("pressure solver iterations"),
            "momentum_iterations": triple(json!({"type": "integer", "minimum": 0}), "momentum solver iterations per component"),
            "outer_iterations": int("outer coupling iterations"),
            "converged": {"type": "boolean", "description": "whether the step's solvers converged"},
            "wall_seconds": num("wall-clock time of the step [s]"),
        }),
        // Absent in recordings made before it existed (read as 0).
        &["volume_mismatch"],
    )
}

/// Schema of [`crate::FieldsMessage`] (topic `/frame/fields`).
pub fn fields_schema() -> Value {
    object(
        FIELDS_SCHEMA_NAME,
        "Cell-centred fields of one output frame",
        json!({
            "step": int("step number"),
            "time": num("simulated time [s]"),
            "cells": triple(json!({"type": "integer", "minimum": 0}), "cells along x, y, z"),
            "fields": array_of(json!({
                "type": "object",
                "properties": {
                    "name": {"type": "string", "description": "e.g. particle_volume_fraction, pressure, fluid_velocity_x"},
                    "values": array_of(json!({"type": "number"}), "one value per cell, x fastest, then y, then z"),
                },
                "required": ["name", "values"],
            }), "the fields"),
        }),
        &[],
    )
}

/// Schema of [`crate::ParcelsMessage`] (topic `/frame/parcels`).
pub fn parcels_schema() -> Value {
    let vec3 = triple(json!({"type": "number"}), "x, y, z");
    object(
        PARCELS_SCHEMA_NAME,
        "Parcels of one output frame, as parallel arrays",
        json!({
            "step": int("step number"),
            "time": num("simulated time [s]"),
            "parcels": {
                "type": "object",
                "properties": {
                    "position": array_of(vec3.clone(), "parcel positions [m]"),
                    "velocity": array_of(vec3, "parcel velocities [m/s]"),
                    "radius": array_of(json!({"type": "number"}), "particle radius [m]"),
                    "count": array_of(json!({"type": "number"}), "physical particles per parcel [-]"),
                    "species": array_of(json!({"type": "integer", "minimum": 0, "maximum": 65535}), "species index"),
                },
                "required": ["position", "velocity", "radius", "count", "species"],
            },
        }),
        &[],
    )
}
