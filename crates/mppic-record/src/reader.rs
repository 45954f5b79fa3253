//! Reading a recording back: complete files through their summary, cut-off
//! files by streaming up to the last complete record.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use mcap::read::{parse_record, ChunkReader};
use mcap::records::{op, Record};
use mcap::{Summary, MAGIC};

use crate::json::JF64;
use crate::{
    FieldsMessage, Frame, ParcelsMessage, RecordError, RunMetadata, StepDiagnostics,
    METADATA_KEY_RUN, METADATA_NAME, TOPIC_DIAGNOSTICS, TOPIC_FIELDS, TOPIC_PARCELS, TOPIC_RUN,
};

/// How the reader found the recording's chunks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadMode {
    /// Through the summary section's chunk and metadata indexes (a complete file).
    Summary,
    /// By walking the records from the start (a cut-off file, or on request).
    Streaming,
}

/// Where and why a streamed recording ended early.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Bytes from the start of the file up to the end of the last complete record.
    pub valid_bytes: u64,
    /// Size of the file.
    pub file_bytes: u64,
    /// What was found at `valid_bytes`.
    pub reason: String,
}

/// One frame of a recording, as listed by [`Reader::frames`].
#[derive(Clone, Debug, PartialEq)]
pub struct FrameInfo {
    /// Position in [`Reader::frames`].
    pub index: usize,
    /// Step number.
    pub step: u64,
    /// Simulated time, in seconds (exactly the value written).
    pub time: f64,
}

#[derive(Clone, Copy, Debug)]
struct ChunkLoc {
    /// Offset of the chunk record's opcode.
    start: usize,
    /// Offset one past the record's end.
    end: usize,
}

#[derive(Clone, Copy, Debug)]
struct MsgLoc {
    /// Index into `Reader::chunks`.
    chunk: usize,
    /// Position of the message among the chunk's records.
    ordinal: usize,
}

#[derive(Clone, Debug)]
struct FrameEntry {
    info: FrameInfo,
    fields: MsgLoc,
    parcels: MsgLoc,
}

/// A recording opened for reading.
///
/// The file is read into memory once; the run metadata and all diagnostics
/// are decoded at [`Reader::open`], frames on request.
#[derive(Debug)]
pub struct Reader {
    bytes: Vec<u8>,
    mode: ReadMode,
    complete: bool,
    truncation: Option<Truncation>,
    metadata: Option<RunMetadata>,
    diagnostics: Vec<StepDiagnostics>,
    frames: Vec<FrameEntry>,
    chunks: Vec<ChunkLoc>,
    topics: HashMap<u16, String>,
    pending_fields: Option<(MsgLoc, u64, f64, u32)>,
}

/// Reads `{"step":N,"time":T,` at the start of a frame message (the order the
/// recorder writes), without decoding the arrays behind it.
fn frame_prefix(data: &[u8]) -> Option<(u64, f64)> {
    let s = std::str::from_utf8(data.get(..data.len().min(128))?).ok()?;
    let rest = s.strip_prefix("{\"step\":")?;
    let comma = rest.find(',')?;
    let step: u64 = rest[..comma].parse().ok()?;
    let rest = rest[comma + 1..].strip_prefix("\"time\":")?;
    let end = rest.find(',')?;
    let time: JF64 = serde_json::from_str(&rest[..end]).ok()?;
    Some((step, time.0))
}

impl Reader {
    /// Opens a recording: through its summary when the file is complete, by
    /// streaming otherwise.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(RecordError::io(path))?;
        Self::from_bytes(bytes)
    }

    /// Opens a recording by streaming its records from the start, ignoring any
    /// summary (what [`Reader::open`] does for a cut-off file).
    pub fn open_streaming(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(RecordError::io(path))?;
        Self::from_bytes_with(bytes, ReadMode::Streaming)
    }

    /// Like [`Reader::open`], for a recording already in memory.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, RecordError> {
        Self::from_bytes_with(bytes, ReadMode::Summary)
    }

    /// Reads a recording in memory in the given mode; [`ReadMode::Summary`]
    /// falls back to streaming when the file has no readable summary.
    pub fn from_bytes_with(bytes: Vec<u8>, mode: ReadMode) -> Result<Self, RecordError> {
        let mut r = Reader {
            bytes,
            mode: ReadMode::Streaming,
            complete: false,
            truncation: None,
            metadata: None,
            diagnostics: Vec::new(),
            frames: Vec::new(),
            chunks: Vec::new(),
            topics: HashMap::new(),
            pending_fields: None,
        };
        if !r.bytes.starts_with(MAGIC) {
            if MAGIC.starts_with(&r.bytes) {
                // Cut off inside the opening magic: an empty recording.
                r.truncation = Some(Truncation {
                    valid_bytes: 0,
                    file_bytes: r.bytes.len() as u64,
                    reason: "cut off inside the opening magic".into(),
                });
                return Ok(r);
            }
            return Err(RecordError::NotMcap);
        }
        let ends_with_magic = r.bytes.len() >= 2 * MAGIC.len() && r.bytes.ends_with(MAGIC);
        let summary = if ends_with_magic {
            Summary::read(&r.bytes).ok().flatten()
        } else {
            None
        };
        r.complete = summary.is_some();
        match (mode, summary) {
            (ReadMode::Summary, Some(s)) => r.read_with_summary(&s)?,
            _ => r.read_streaming()?,
        }
        Ok(r)
    }

    fn read_with_summary(&mut self, summary: &Summary) -> Result<(), RecordError> {
        self.mode = ReadMode::Summary;
        for (id, ch) in &summary.channels {
            self.topics.insert(*id, ch.topic.clone());
        }
        for idx in &summary.metadata_indexes {
            if idx.name == METADATA_NAME {
                let m = mcap::read::metadata(&self.bytes, idx)?;
                self.take_metadata_record(&m)?;
            }
        }
        let mut chunks: Vec<_> = summary.chunk_indexes.iter().collect();
        chunks.sort_by_key(|c| c.chunk_start_offset);
        for c in chunks {
            let start = usize::try_from(c.chunk_start_offset)
                .map_err(|_| RecordError::Malformed("chunk offset out of range".into()))?;
            let end = start
                .checked_add(c.chunk_length as usize)
                .filter(|&e| e <= self.bytes.len() && e >= start + 9)
                .ok_or_else(|| RecordError::Malformed("chunk index points past the file".into()))?;
            if self.bytes[start] != op::CHUNK {
                return Err(RecordError::Malformed(format!(
                    "chunk index points at a record of opcode {:#04x}",
                    self.bytes[start]
                )));
            }
            self.chunks.push(ChunkLoc { start, end });
            self.scan_chunk(self.chunks.len() - 1)?;
        }
        Ok(())
    }

    fn read_streaming(&mut self) -> Result<(), RecordError> {
        self.mode = ReadMode::Streaming;
        let len = self.bytes.len();
        let mut pos = MAGIC.len();
        let reason = loop {
            if pos == len {
                break "the file ends before the data end record".to_string();
            }
            if len - pos < 9 {
                break format!("record header cut off ({} of 9 bytes)", len - pos);
            }
            let opcode = self.bytes[pos];
            let mut l = [0u8; 8];
            l.copy_from_slice(&self.bytes[pos + 1..pos + 9]);
            let rlen = u64::from_le_bytes(l);
            if rlen > (len - pos - 9) as u64 {
                break format!(
                    "record (opcode {opcode:#04x}) of {rlen} bytes cut off after {}",
                    len - pos - 9
                );
            }
            let end = pos + 9 + rlen as usize;
            match opcode {
                op::CHUNK => {
                    self.chunks.push(ChunkLoc { start: pos, end });
                    self.scan_chunk(self.chunks.len() - 1)?;
                }
                op::METADATA | op::CHANNEL => {
                    match parse_record(opcode, &self.bytes[pos + 9..end])? {
                        Record::Metadata(m) => self.take_metadata_record(&m)?,
                        Record::Channel(c) => {
                            self.topics.insert(c.id, c.topic);
                        }
                        _ => {}
                    }
                }
                op::DATA_END | op::FOOTER => return Ok(()),
                _ => {}
            }
            pos = end;
        };
        self.truncation = Some(Truncation {
            valid_bytes: pos as u64,
            file_bytes: len as u64,
            reason,
        });
        Ok(())
    }

    fn take_metadata_record(&mut self, m: &mcap::records::Metadata) -> Result<(), RecordError> {
        if m.name == METADATA_NAME {
            if let Some(run) = m.metadata.get(METADATA_KEY_RUN) {
                self.metadata = Some(serde_json::from_str(run)?);
            }
        }
        Ok(())
    }

    fn chunk_records(&self, chunk: usize) -> Result<Vec<Record<'static>>, RecordError> {
        let c = self.chunks[chunk];
        match parse_record(op::CHUNK, &self.bytes[c.start + 9..c.end])? {
            Record::Chunk { header, data } => {
                let data: &[u8] = &data;
                ChunkReader::new(header, data)?
                    .map(|r| r.map(|r| r.into_owned()).map_err(RecordError::from))
                    .collect()
            }
            _ => Err(RecordError::Malformed("not a chunk".into())),
        }
    }

    fn scan_chunk(&mut self, chunk: usize) -> Result<(), RecordError> {
        for (ordinal, rec) in self.chunk_records(chunk)?.into_iter().enumerate() {
            let (header, data) = match rec {
                Record::Channel(c) => {
                    self.topics.insert(c.id, c.topic);
                    continue;
                }
                Record::Message { header, data } => (header, data),
                _ => continue,
            };
            let loc = MsgLoc { chunk, ordinal };
            match self.topics.get(&header.channel_id).map(String::as_str) {
                Some(TOPIC_DIAGNOSTICS) => self.diagnostics.push(serde_json::from_slice(&data)?),
                Some(TOPIC_RUN) if self.metadata.is_none() => {
                    self.metadata = Some(serde_json::from_slice(&data)?)
                }
                Some(TOPIC_FIELDS) => {
                    let (step, time) = frame_prefix(&data)
                        .unwrap_or((u64::from(header.sequence), header.log_time as f64 * 1e-9));
                    self.pending_fields = Some((loc, step, time, header.sequence));
                }
                Some(TOPIC_PARCELS) => {
                    if let Some((fields, step, time, seq)) = self.pending_fields.take() {
                        if seq == header.sequence {
                            let index = self.frames.len();
                            self.frames.push(FrameEntry {
                                info: FrameInfo { index, step, time },
                                fields,
                                parcels: loc,
                            });
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn message(&self, loc: MsgLoc) -> Result<Cow<'static, [u8]>, RecordError> {
        match self.chunk_records(loc.chunk)?.into_iter().nth(loc.ordinal) {
            Some(Record::Message { data, .. }) => Ok(data),
            _ => Err(RecordError::Malformed("frame message not found".into())),
        }
    }

    fn entry(&self, index: usize) -> Result<&FrameEntry, RecordError> {
        self.frames.get(index).ok_or(RecordError::FrameIndex {
            index,
            count: self.frames.len(),
        })
    }

    /// How the recording was read.
    pub fn mode(&self) -> ReadMode {
        self.mode
    }

    /// Whether the file is a complete MCAP file (it has its summary, footer and
    /// closing magic).
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// Where the data ended early, when it did (streaming mode only).
    pub fn truncation(&self) -> Option<&Truncation> {
        self.truncation.as_ref()
    }

    /// Size of the file in bytes.
    pub fn file_bytes(&self) -> u64 {
        self.bytes.len() as u64
    }

    /// The run metadata, `None` when the file was cut off before it.
    pub fn metadata(&self) -> Option<&RunMetadata> {
        self.metadata.as_ref()
    }

    /// Every step's diagnostics, in the order written.
    pub fn diagnostics(&self) -> &[StepDiagnostics] {
        &self.diagnostics
    }

    /// Every complete frame (both its fields and its parcels present), in the order written.
    pub fn frames(&self) -> Vec<FrameInfo> {
        self.frames.iter().map(|f| f.info.clone()).collect()
    }

    /// Number of complete frames.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// The cell fields of frame `index`.
    pub fn read_fields(&self, index: usize) -> Result<FieldsMessage, RecordError> {
        let e = self.entry(index)?;
        Ok(serde_json::from_slice(&self.message(e.fields)?)?)
    }

    /// The parcels of frame `index`.
    pub fn read_parcels(&self, index: usize) -> Result<ParcelsMessage, RecordError> {
        let e = self.entry(index)?;
        Ok(serde_json::from_slice(&self.message(e.parcels)?)?)
    }

    /// Frame `index`, fields and parcels.
    pub fn read_frame(&self, index: usize) -> Result<Frame, RecordError> {
        let fields = self.read_fields(index)?;
        let parcels = self.read_parcels(index)?;
        Ok(Frame {
            step: fields.step,
            time: fields.time,
            cell_fields: fields.fields,
            parcels: parcels.parcels,
        })
    }
}
