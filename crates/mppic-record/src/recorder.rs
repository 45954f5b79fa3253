//! Writing a run to an MCAP recording.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};

use crate::schema;
use crate::types::{FieldsMessageRef, ParcelsMessageRef};
use crate::{
    Frame, RecordError, RunMetadata, StepDiagnostics, METADATA_KEY_RUN, METADATA_NAME, PROFILE,
    TOPIC_DIAGNOSTICS, TOPIC_FIELDS, TOPIC_PARCELS, TOPIC_RUN,
};

/// Compression of the recording's chunks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ChunkCompression {
    /// No compression.
    None,
    /// Zstandard (the default; every MCAP tool reads it).
    #[default]
    Zstd,
    /// LZ4 frame (faster, larger).
    Lz4,
}

/// How the recorder writes.
#[derive(Clone, Debug)]
pub struct RecorderOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Target uncompressed chunk size in bytes: a chunk is closed once it
    /// grows past this, besides being closed after every frame.
    pub chunk_size: u64,
    /// Close the open chunk (so that a crash loses nothing before it) when a
    /// diagnostics message arrives this long after the last close. `None`:
    /// only frames and `chunk_size` close chunks.
    pub flush_interval: Option<Duration>,
    /// Threads the zstd compressor may use (1 leaves the cores to the solver).
    pub compression_threads: u32,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            compression: ChunkCompression::Zstd,
            chunk_size: 4 * 1024 * 1024,
            flush_interval: Some(Duration::from_secs(1)),
            compression_threads: 1,
        }
    }
}

/// What [`Recorder::finish`] reports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordingSummary {
    /// The recording.
    pub path: PathBuf,
    /// Diagnostics messages written.
    pub diagnostics: u64,
    /// Frames written.
    pub frames: u64,
    /// Size of the finished file in bytes.
    pub bytes: u64,
}

struct Channels {
    diagnostics: u16,
    fields: u16,
    parcels: u16,
}

/// Writes one run to an MCAP file.
///
/// The file is valid MCAP after [`Recorder::finish`] (or after the recorder is
/// dropped, which finishes it too). Chunks are written whole and closed after
/// every frame, so a file cut off by a crash stays readable by
/// [`crate::Reader`] up to its last complete chunk.
pub struct Recorder {
    path: PathBuf,
    writer: Option<Writer<BufWriter<File>>>,
    channels: Channels,
    grid_cells: [usize; 3],
    options: RecorderOptions,
    last_flush: Instant,
    diagnostics: u64,
    frames: u64,
}

fn log_time(time: f64) -> u64 {
    // Simulated time in nanoseconds; negative and NaN clamp to 0.
    (time * 1e9).round().max(0.0) as u64
}

impl Recorder {
    /// Creates (truncating) the recording at `path` with the default options and
    /// writes the run metadata.
    pub fn create(path: impl AsRef<Path>, metadata: &RunMetadata) -> Result<Self, RecordError> {
        Self::create_with_options(path, metadata, RecorderOptions::default())
    }

    /// Creates (truncating) the recording at `path` and writes the run metadata:
    /// an MCAP metadata record named [`METADATA_NAME`] and one message on `/run`.
    pub fn create_with_options(
        path: impl AsRef<Path>,
        metadata: &RunMetadata,
        options: RecorderOptions,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(RecordError::io(&path))?;
        let compression = match options.compression {
            ChunkCompression::None => None,
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
        };
        let mut writer = WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("mppic-record/", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .chunk_size(Some(options.chunk_size.max(1)))
            // Chunks are assembled in memory and written whole: the file only
            // ever grows by complete records (plus at most one cut-off one).
            .disable_seeking(true)
            .compression_threads(options.compression_threads)
            .create(BufWriter::new(file))?;

        let json = |v: serde_json::Value| serde_json::to_vec(&v);
        let enc = schema::SCHEMA_ENCODING;
        let run_s =
            writer.add_schema(schema::RUN_SCHEMA_NAME, enc, &json(schema::run_schema())?)?;
        let diag_s = writer.add_schema(
            schema::DIAGNOSTICS_SCHEMA_NAME,
            enc,
            &json(schema::diagnostics_schema())?,
        )?;
        let fields_s = writer.add_schema(
            schema::FIELDS_SCHEMA_NAME,
            enc,
            &json(schema::fields_schema())?,
        )?;
        let parcels_s = writer.add_schema(
            schema::PARCELS_SCHEMA_NAME,
            enc,
            &json(schema::parcels_schema())?,
        )?;
        let none = BTreeMap::new();
        let menc = schema::MESSAGE_ENCODING;
        let run_c = writer.add_channel(run_s, TOPIC_RUN, menc, &none)?;
        let channels = Channels {
            diagnostics: writer.add_channel(diag_s, TOPIC_DIAGNOSTICS, menc, &none)?,
            fields: writer.add_channel(fields_s, TOPIC_FIELDS, menc, &none)?,
            parcels: writer.add_channel(parcels_s, TOPIC_PARCELS, menc, &none)?,
        };

        let run_json = serde_json::to_string(metadata)?;
        let mut map = BTreeMap::new();
        map.insert(METADATA_KEY_RUN.to_string(), run_json.clone());
        map.insert("case_name".to_string(), metadata.case_name.clone());
        map.insert("case_text".to_string(), metadata.case_text.clone());
        map.insert("version".to_string(), metadata.version.clone());
        map.insert("threads".to_string(), metadata.threads.to_string());
        map.insert("grid".to_string(), serde_json::to_string(&metadata.grid)?);
        if let Some(t) = &metadata.started_utc {
            map.insert("started_utc".to_string(), t.clone());
        }
        writer.write_metadata(&Metadata {
            name: METADATA_NAME.to_string(),
            metadata: map,
        })?;
        writer.write_to_known_channel(
            &MessageHeader {
                channel_id: run_c,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            run_json.as_bytes(),
        )?;
        writer.flush()?;

        Ok(Recorder {
            path,
            writer: Some(writer),
            channels,
            grid_cells: metadata.grid.cells,
            options,
            last_flush: Instant::now(),
            diagnostics: 0,
            frames: 0,
        })
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&mut self) -> Result<&mut Writer<BufWriter<File>>, RecordError> {
        self.writer
            .as_mut()
            .ok_or_else(|| RecordError::Malformed("the recording is already finished".into()))
    }

    /// Writes one step's diagnostics on `/diagnostics` (log time = simulated time).
    pub fn write_diagnostics(&mut self, d: &StepDiagnostics) -> Result<(), RecordError> {
        let data = serde_json::to_vec(d)?;
        let header = MessageHeader {
            channel_id: self.channels.diagnostics,
            sequence: d.step.min(u32::MAX as u64) as u32,
            log_time: log_time(d.time),
            publish_time: log_time(d.time),
        };
        self.writer()?.write_to_known_channel(&header, &data)?;
        self.diagnostics += 1;
        if let Some(interval) = self.options.flush_interval {
            if self.last_flush.elapsed() >= interval {
                self.flush()?;
            }
        }
        Ok(())
    }

    /// Writes one frame: its cell fields on `/frame/fields`, then its parcels on
    /// `/frame/parcels` (both with log time = simulated time and sequence = step),
    /// then closes the chunk so that the frame survives a crash.
    ///
    /// Every field must have one value per grid cell and every parcel array one
    /// entry per parcel.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<(), RecordError> {
        let expected: usize = self.grid_cells.iter().product();
        for f in &frame.cell_fields {
            if f.values.len() != expected {
                return Err(RecordError::FieldLength {
                    name: f.name.clone(),
                    expected,
                    found: f.values.len(),
                });
            }
        }
        frame.parcels.check_lengths()?;
        let fields = serde_json::to_vec(&FieldsMessageRef {
            step: frame.step,
            time: frame.time,
            cells: self.grid_cells,
            fields: &frame.cell_fields,
        })?;
        let parcels = serde_json::to_vec(&ParcelsMessageRef {
            step: frame.step,
            time: frame.time,
            parcels: &frame.parcels,
        })?;
        let t = log_time(frame.time);
        let seq = frame.step.min(u32::MAX as u64) as u32;
        let (fc, pc) = (self.channels.fields, self.channels.parcels);
        let w = self.writer()?;
        for (channel_id, data) in [(fc, &fields), (pc, &parcels)] {
            let header = MessageHeader {
                channel_id,
                sequence: seq,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, data)?;
        }
        self.frames += 1;
        self.flush()
    }

    /// Closes the open chunk and hands everything written so far to the
    /// operating system (no fsync).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer()?.flush()?;
        self.last_flush = Instant::now();
        Ok(())
    }

    fn finish_inner(&mut self) -> Result<RecordingSummary, RecordError> {
        let Some(mut writer) = self.writer.take() else {
            return Err(RecordError::Malformed(
                "the recording is already finished".into(),
            ));
        };
        writer.finish()?;
        let mut buf = writer.into_inner();
        buf.flush().map_err(RecordError::io(&self.path))?;
        let file = buf.get_ref();
        file.sync_all().map_err(RecordError::io(&self.path))?;
        let bytes = file.metadata().map_err(RecordError::io(&self.path))?.len();
        Ok(RecordingSummary {
            path: self.path.clone(),
            diagnostics: self.diagnostics,
            frames: self.frames,
            bytes,
        })
    }

    /// Writes the summary section (schemas, channels, statistics, chunk and
    /// metadata indexes), the footer and the closing magic, and syncs the file.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.finish_inner()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.writer.is_some() {
            if let Err(e) = self.finish_inner() {
                eprintln!(
                    "mppic-record: could not finish {}: {e}",
                    self.path.display()
                );
            }
        }
    }
}
