//! Restart checkpoints: named arrays plus a JSON header, in one versioned,
//! checksummed binary file written atomically.
//!
//! Layout (all integers little-endian):
//!
//! | offset | size | content |
//! |---|---|---|
//! | 0 | 8 | magic `MPPICCKP` |
//! | 8 | 4 | format version ([`CHECKPOINT_VERSION`]) |
//! | 12 | 4 | reserved, 0 |
//! | 16 | 8 | total file length in bytes |
//! | 24 | 8 | header length `h` |
//! | 32 | h | header, JSON ([`CheckpointHeader`]) |
//! | 32+h | 8 | number of arrays |
//! | … | | per array: name length (u32), name (UTF-8), element type (u8: 1 f64, 2 u16, 3 u64), element count (u64), the elements |
//! | len−12 | 4 | CRC-32 (IEEE) of every byte before it |
//! | len−8 | 8 | end magic `MPPICEND` |
//!
//! [`write_checkpoint`] writes a temporary file in the same folder, fsyncs it,
//! renames it over the target and fsyncs the folder: a crash at any point
//! leaves either the previous checkpoint or the new one, never a mix.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Version of the checkpoint format this code writes and reads.
pub const CHECKPOINT_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"MPPICCKP";
const END_MAGIC: &[u8; 8] = b"MPPICEND";
const FIXED: usize = 32;
const TRAILER: usize = 12;

/// Errors reading or writing a checkpoint. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the checkpoint magic bytes.
    #[error("{path} is not an mppic checkpoint")]
    NotCheckpoint {
        /// The file.
        path: PathBuf,
    },
    /// The file is shorter than it says it is (cut off while being copied or written).
    #[error("checkpoint {path} is truncated: {found} bytes of {expected}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The length recorded in the file (or the smallest possible length).
        expected: u64,
        /// The file's length.
        found: u64,
    },
    /// The checksum does not match the contents: the file is corrupted.
    #[error("checkpoint {path} is corrupted: checksum {computed:#010x} does not match the stored {stored:#010x}")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The checksum stored in the file.
        stored: u32,
        /// The checksum of the contents.
        computed: u32,
    },
    /// The file was written by a format version this code does not read.
    #[error(
        "checkpoint {path} has format version {found}; this program reads version {supported}"
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this code reads.
        supported: u32,
    },
    /// The contents pass the checksum but do not parse (a writer bug).
    #[error("checkpoint {path} is malformed: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Two arrays with the same name, or a name too long to store.
    #[error("checkpoint array name `{0}` is a duplicate or too long")]
    BadName(String),
}

/// The header of a checkpoint (stored as JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// The last completed step.
    pub step: u64,
    /// Simulated time after that step, in seconds (exact: JSON round-trips f64 bit for bit).
    pub time: f64,
    /// The random generator's state, opaque bytes (stored as hex).
    #[serde(with = "hex")]
    pub rng_state: Vec<u8>,
    /// Hash of the case the run was started from, e.g. [`case_hash`] of the case text.
    pub case_hash: String,
    /// Anything else the caller wants to keep (JSON `null` when unused).
    #[serde(default)]
    pub extra: serde_json::Value,
}

mod hex {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        let mut out = String::with_capacity(2 * v.len());
        for b in v {
            out.push_str(&format!("{b:02x}"));
        }
        s.serialize_str(&out)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let s = String::deserialize(d)?;
        if s.len() % 2 != 0 || !s.is_ascii() {
            return Err(serde::de::Error::custom(
                "odd-length or non-ASCII hex string",
            ));
        }
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(serde::de::Error::custom))
            .collect()
    }
}

/// One named array of a checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayData {
    /// 64-bit floats (stored bit for bit, NaN payloads included).
    F64(Vec<f64>),
    /// 16-bit unsigned integers.
    U16(Vec<u16>),
    /// 64-bit unsigned integers.
    U64(Vec<u64>),
}

impl ArrayData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.view().len()
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl ArrayData {
    /// The array, borrowed (for [`write_checkpoint_arrays`]).
    pub fn view(&self) -> ArrayRef<'_> {
        match self {
            ArrayData::F64(v) => ArrayRef::F64(v),
            ArrayData::U16(v) => ArrayRef::U16(v),
            ArrayData::U64(v) => ArrayRef::U64(v),
        }
    }
}

/// One named array to write, borrowed from whoever holds it, so that a
/// checkpoint of a large state is written without a copy of it
/// ([`write_checkpoint_arrays`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArrayRef<'a> {
    /// 64-bit floats.
    F64(&'a [f64]),
    /// 16-bit unsigned integers.
    U16(&'a [u16]),
    /// 64-bit unsigned integers.
    U64(&'a [u64]),
}

impl ArrayRef<'_> {
    fn tag(&self) -> u8 {
        match self {
            ArrayRef::F64(_) => 1,
            ArrayRef::U16(_) => 2,
            ArrayRef::U64(_) => 3,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            ArrayRef::F64(v) => v.len(),
            ArrayRef::U16(v) => v.len(),
            ArrayRef::U64(v) => v.len(),
        }
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn byte_len(&self) -> usize {
        match self {
            ArrayRef::F64(v) => 8 * v.len(),
            ArrayRef::U16(v) => 2 * v.len(),
            ArrayRef::U64(v) => 8 * v.len(),
        }
    }

    /// An owned copy.
    pub fn to_data(&self) -> ArrayData {
        match self {
            ArrayRef::F64(v) => ArrayData::F64(v.to_vec()),
            ArrayRef::U16(v) => ArrayData::U16(v.to_vec()),
            ArrayRef::U64(v) => ArrayData::U64(v.to_vec()),
        }
    }

    /// The elements as little-endian bytes, a block at a time, into `w`.
    fn write_le(&self, w: &mut impl Write) -> std::io::Result<()> {
        fn blocks<T: Copy, const N: usize>(
            values: &[T],
            w: &mut impl Write,
            le: impl Fn(T) -> [u8; N],
        ) -> std::io::Result<()> {
            let mut buf = [0u8; 8192];
            for chunk in values.chunks(8192 / N) {
                for (out, &v) in buf.chunks_exact_mut(N).zip(chunk) {
                    out.copy_from_slice(&le(v));
                }
                w.write_all(&buf[..N * chunk.len()])?;
            }
            Ok(())
        }
        match self {
            ArrayRef::F64(v) => blocks(v, w, f64::to_le_bytes),
            ArrayRef::U16(v) => blocks(v, w, u16::to_le_bytes),
            ArrayRef::U64(v) => blocks(v, w, u64::to_le_bytes),
        }
    }
}

/// A `Write` that keeps the CRC-32 of everything written through it.
struct Crc<W> {
    inner: W,
    hasher: crc32fast::Hasher,
}

impl<W: Write> Write for Crc<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// The bytes of a checkpoint file for `header` (as JSON) and `arrays`
/// (in name order), streamed into `w`: the one writer of the format, used
/// by [`Checkpoint::to_bytes`] and [`write_checkpoint_arrays`] alike.
fn write_file<W: Write>(
    w: W,
    header: &[u8],
    arrays: &BTreeMap<&str, ArrayRef<'_>>,
) -> Result<W, CheckpointError> {
    let mut total = FIXED + header.len() + 8 + TRAILER;
    for (name, a) in arrays {
        u32::try_from(name.len()).map_err(|_| CheckpointError::BadName(name.to_string()))?;
        total += 4 + name.len() + 1 + 8 + a.byte_len();
    }
    let io = |source| CheckpointError::Io {
        path: PathBuf::new(),
        source,
    };
    let mut w = Crc {
        inner: w,
        hasher: crc32fast::Hasher::new(),
    };
    w.write_all(MAGIC).map_err(io)?;
    w.write_all(&CHECKPOINT_VERSION.to_le_bytes()).map_err(io)?;
    w.write_all(&0u32.to_le_bytes()).map_err(io)?;
    w.write_all(&(total as u64).to_le_bytes()).map_err(io)?;
    w.write_all(&(header.len() as u64).to_le_bytes())
        .map_err(io)?;
    w.write_all(header).map_err(io)?;
    w.write_all(&(arrays.len() as u64).to_le_bytes())
        .map_err(io)?;
    for (name, a) in arrays {
        w.write_all(&(name.len() as u32).to_le_bytes())
            .map_err(io)?;
        w.write_all(name.as_bytes()).map_err(io)?;
        w.write_all(&[a.tag()]).map_err(io)?;
        w.write_all(&(a.len() as u64).to_le_bytes()).map_err(io)?;
        a.write_le(&mut w).map_err(io)?;
    }
    let Crc { mut inner, hasher } = w;
    inner
        .write_all(&hasher.finalize().to_le_bytes())
        .map_err(io)?;
    inner.write_all(END_MAGIC).map_err(io)?;
    Ok(inner)
}

fn header_json(header: &CheckpointHeader) -> Result<Vec<u8>, CheckpointError> {
    serde_json::to_vec(header).map_err(|e| CheckpointError::Malformed {
        path: PathBuf::new(),
        reason: format!("header: {e}"),
    })
}

/// A checkpoint: a header and named arrays (kept sorted by name).
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// The header.
    pub header: CheckpointHeader,
    /// The arrays, by name.
    pub arrays: BTreeMap<String, ArrayData>,
}

impl Checkpoint {
    /// A checkpoint with this header and no arrays.
    pub fn new(header: CheckpointHeader) -> Self {
        Checkpoint {
            header,
            arrays: BTreeMap::new(),
        }
    }

    /// Adds (or replaces) an array.
    pub fn insert(&mut self, name: impl Into<String>, data: ArrayData) {
        self.arrays.insert(name.into(), data);
    }

    /// The f64 array with this name.
    pub fn f64(&self, name: &str) -> Option<&[f64]> {
        match self.arrays.get(name) {
            Some(ArrayData::F64(v)) => Some(v),
            _ => None,
        }
    }

    /// The u16 array with this name.
    pub fn u16(&self, name: &str) -> Option<&[u16]> {
        match self.arrays.get(name) {
            Some(ArrayData::U16(v)) => Some(v),
            _ => None,
        }
    }

    /// The u64 array with this name.
    pub fn u64(&self, name: &str) -> Option<&[u64]> {
        match self.arrays.get(name) {
            Some(ArrayData::U64(v)) => Some(v),
            _ => None,
        }
    }

    /// The checkpoint as the bytes of a checkpoint file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let header = header_json(&self.header)?;
        let arrays = self
            .arrays
            .iter()
            .map(|(n, a)| (n.as_str(), a.view()))
            .collect();
        let size = FIXED
            + header.len()
            + self
                .arrays
                .values()
                .map(|a| 8 * a.len() + 64)
                .sum::<usize>();
        write_file(Vec::with_capacity(size + TRAILER), &header, &arrays)
    }

    /// Parses and validates the bytes of a checkpoint file; `path` only names
    /// the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let path_buf = || path.to_path_buf();
        let found = bytes.len() as u64;
        if bytes.len() < MAGIC.len() || &bytes[..8] != MAGIC {
            if MAGIC.starts_with(bytes) {
                return Err(CheckpointError::Truncated {
                    path: path_buf(),
                    expected: (FIXED + TRAILER) as u64,
                    found,
                });
            }
            return Err(CheckpointError::NotCheckpoint { path: path_buf() });
        }
        if bytes.len() < FIXED + TRAILER {
            return Err(CheckpointError::Truncated {
                path: path_buf(),
                expected: (FIXED + TRAILER) as u64,
                found,
            });
        }
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap_or([0; 4]));
        let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap_or([0; 8]));
        let total = u64_at(16);
        if total > found {
            return Err(CheckpointError::Truncated {
                path: path_buf(),
                expected: total,
                found,
            });
        }
        let n = bytes.len();
        let stored = u32_at(n - TRAILER);
        let computed = crc32fast::hash(&bytes[..n - TRAILER]);
        if total != found || &bytes[n - 8..] != END_MAGIC || stored != computed {
            return Err(CheckpointError::Checksum {
                path: path_buf(),
                stored,
                computed,
            });
        }
        let version = u32_at(8);
        if version != CHECKPOINT_VERSION {
            return Err(CheckpointError::Version {
                path: path_buf(),
                found: version,
                supported: CHECKPOINT_VERSION,
            });
        }
        let body = &bytes[..n - TRAILER];
        let bad = |reason: &str| CheckpointError::Malformed {
            path: path_buf(),
            reason: reason.to_string(),
        };
        let mut cur = Cursor { b: body, pos: 24 };
        let hlen = cur.u64().ok_or_else(|| bad("header length"))?;
        let hbytes = cur.take(hlen).ok_or_else(|| bad("header past the end"))?;
        let header: CheckpointHeader =
            serde_json::from_slice(hbytes).map_err(|e| bad(&format!("header: {e}")))?;
        let count = cur.u64().ok_or_else(|| bad("array count"))?;
        let mut arrays = BTreeMap::new();
        for _ in 0..count {
            let nlen = cur.u32().ok_or_else(|| bad("array name length"))?;
            let name = cur.take(nlen as u64).ok_or_else(|| bad("array name"))?;
            let name = std::str::from_utf8(name).map_err(|_| bad("array name is not UTF-8"))?;
            let tag = cur.take(1).ok_or_else(|| bad("array type"))?[0];
            let len = cur.u64().ok_or_else(|| bad("array length"))?;
            let size = match tag {
                1 | 3 => 8,
                2 => 2,
                t => return Err(bad(&format!("array `{name}` has unknown type {t}"))),
            };
            let raw = len
                .checked_mul(size)
                .and_then(|l| cur.take(l))
                .ok_or_else(|| bad(&format!("array `{name}` runs past the end")))?;
            let data = match tag {
                1 => ArrayData::F64(
                    raw.chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                        .collect(),
                ),
                2 => ArrayData::U16(
                    raw.chunks_exact(2)
                        .map(|c| u16::from_le_bytes(c.try_into().unwrap_or([0; 2])))
                        .collect(),
                ),
                _ => ArrayData::U64(
                    raw.chunks_exact(8)
                        .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                        .collect(),
                ),
            };
            if arrays.insert(name.to_string(), data).is_some() {
                return Err(bad(&format!("array `{name}` appears twice")));
            }
        }
        if cur.pos != body.len() {
            return Err(bad("bytes left after the last array"));
        }
        Ok(Checkpoint { header, arrays })
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64) -> Option<&'a [u8]> {
        let n = usize::try_from(n).ok()?;
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len())?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
}

/// Name prefix of the temporary file [`write_checkpoint`] writes first.
pub const TEMP_PREFIX: &str = ".tmp-";

/// Writes `checkpoint` to `path` atomically ([`write_checkpoint_arrays`]).
pub fn write_checkpoint(
    path: impl AsRef<Path>,
    checkpoint: &Checkpoint,
) -> Result<(), CheckpointError> {
    write_checkpoint_arrays(
        path,
        &checkpoint.header,
        checkpoint
            .arrays
            .iter()
            .map(|(n, a)| (n.as_str(), a.view())),
    )
}

/// Writes a checkpoint of `header` and the borrowed `arrays` (a later
/// array of the same name replaces an earlier one; the file holds them in
/// name order) to `path` atomically, streaming them: no copy of the arrays
/// is made, so writing needs a buffer of 1 MB beyond the state itself. A
/// temporary file (`.tmp-<name>-<pid>` in the same folder) is written and
/// fsynced, renamed over `path`, and the folder is fsynced.
pub fn write_checkpoint_arrays<'a>(
    path: impl AsRef<Path>,
    header: &CheckpointHeader,
    arrays: impl IntoIterator<Item = (&'a str, ArrayRef<'a>)>,
) -> Result<(), CheckpointError> {
    let path = path.as_ref();
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| CheckpointError::Io { path: p, source }
    };
    let header = header_json(header)?;
    let arrays: BTreeMap<&str, ArrayRef<'a>> = arrays.into_iter().collect();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| CheckpointError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        })?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!("{TEMP_PREFIX}{name}-{}", std::process::id()));
    let result = (|| {
        let f = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(io(&tmp))?;
        let named = |e: CheckpointError| match e {
            CheckpointError::Io { source, .. } => CheckpointError::Io {
                path: tmp.clone(),
                source,
            },
            other => other,
        };
        let w =
            write_file(BufWriter::with_capacity(1 << 20, f), &header, &arrays).map_err(named)?;
        let f = w.into_inner().map_err(|e| io(&tmp)(e.into_error()))?;
        f.sync_all().map_err(io(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io(path))?;
        // Make the rename itself durable.
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Reads and validates the checkpoint at `path` (magic, length, checksum,
/// version, structure).
pub fn read_checkpoint(path: impl AsRef<Path>) -> Result<Checkpoint, CheckpointError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Checkpoint::from_bytes(&bytes, path)
}

/// The conventional checkpoint file for `step` in `dir`: `checkpoint-<step, 10 digits>.ckpt`.
pub fn checkpoint_path(dir: impl AsRef<Path>, step: u64) -> PathBuf {
    dir.as_ref().join(format!("checkpoint-{step:010}.ckpt"))
}

/// The newest valid checkpoint in `dir` named by [`checkpoint_path`]: the one
/// with the highest step that reads back without error. Temporary files and
/// damaged checkpoints are passed over. `Ok(None)` when there is none.
pub fn latest_checkpoint(
    dir: impl AsRef<Path>,
) -> Result<Option<(PathBuf, Checkpoint)>, CheckpointError> {
    let dir = dir.as_ref();
    let entries = std::fs::read_dir(dir).map_err(|source| CheckpointError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut found: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let step = name
                .strip_prefix("checkpoint-")?
                .strip_suffix(".ckpt")?
                .parse()
                .ok()?;
            Some((step, e.path()))
        })
        .collect();
    found.sort();
    for (_, path) in found.into_iter().rev() {
        if let Ok(c) = read_checkpoint(&path) {
            return Ok(Some((path, c)));
        }
    }
    Ok(None)
}

/// A stable hash of a case file's text (FNV-1a, 64 bits, as 16 hex digits)
/// to store in [`CheckpointHeader::case_hash`].
pub fn case_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.as_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("fnv1a64:{h:016x}")
}
