//! Recorded output of the mppic MP-PIC solver.
//!
//! This crate takes plain data (no dependency on the simulation core) and
//!
//! * writes a run to an [MCAP](https://mcap.dev) recording ([`Recorder`]): the
//!   run metadata, per-step [`StepDiagnostics`] and, at each output interval, a
//!   [`Frame`] of cell fields and parcels, all JSON with a JSON Schema so that
//!   Foxglove and the `mcap` CLI read it;
//! * reads recordings back ([`Reader`]), complete ones through their summary and
//!   chunk index, cut-off ones (a crash, `kill -9`) by streaming up to the last
//!   complete record;
//! * exports a recording to VTK XML files that ParaView opens ([`export_vtk`]);
//! * writes and validates binary restart checkpoints ([`checkpoint`]).
//!
//! The format is described in `docs/recording.md`.

mod error;
mod json;
mod reader;
mod recorder;
pub mod schema;
mod types;
mod vtk;

pub mod checkpoint;

pub use error::RecordError;
pub use reader::{FrameInfo, ReadMode, Reader, Truncation};
pub use recorder::{ChunkCompression, Recorder, RecorderOptions, RecordingSummary};
pub use types::{
    FieldsMessage, Frame, GridInfo, NamedField, ParcelFrame, ParcelsMessage, RunMetadata,
    StepDiagnostics,
};
pub use vtk::{export_vtk, VtkExport};

/// Topic of the run metadata message (one message, log time 0).
pub const TOPIC_RUN: &str = "/run";
/// Topic of the per-step diagnostics.
pub const TOPIC_DIAGNOSTICS: &str = "/diagnostics";
/// Topic of a frame's cell fields.
pub const TOPIC_FIELDS: &str = "/frame/fields";
/// Topic of a frame's parcels.
pub const TOPIC_PARCELS: &str = "/frame/parcels";
/// Name of the MCAP metadata record that holds the run metadata.
pub const METADATA_NAME: &str = "mppic.run";
/// Key, inside the [`METADATA_NAME`] metadata record, of the whole
/// [`RunMetadata`] as JSON.
pub const METADATA_KEY_RUN: &str = "run";
/// MCAP profile written in the header.
pub const PROFILE: &str = "mppic";
