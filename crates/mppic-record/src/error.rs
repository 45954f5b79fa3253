use std::path::PathBuf;

/// Errors of the recorder, the reader and the VTK export.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file could not be created, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library reported an error (a malformed or corrupted record).
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A message could not be encoded or decoded as JSON.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The file does not start with the MCAP magic bytes.
    #[error("not an MCAP file (bad magic bytes)")]
    NotMcap,
    /// A cell field does not have one value per cell.
    #[error("cell field `{name}` has {found} values, the grid has {expected} cells")]
    FieldLength {
        /// The field's name.
        name: String,
        /// The number of cells.
        expected: usize,
        /// The number of values given.
        found: usize,
    },
    /// A parcel array does not have one entry per parcel.
    #[error("parcel array `{array}` has {found} entries, `position` has {expected}")]
    ParcelLength {
        /// The array's name.
        array: &'static str,
        /// The number of positions.
        expected: usize,
        /// The number of entries given.
        found: usize,
    },
    /// A frame index past the last frame.
    #[error("frame {index} does not exist (the recording has {count} frames)")]
    FrameIndex {
        /// The index asked for.
        index: usize,
        /// The number of frames.
        count: usize,
    },
    /// The recording has no run metadata (it was cut off before it).
    #[error("the recording has no run metadata")]
    MissingMetadata,
    /// The recording is structurally wrong in a way the MCAP library does not catch.
    #[error("malformed recording: {0}")]
    Malformed(String),
    /// Writing a VTK file failed.
    #[error("VTK export to {path}: {message}")]
    Vtk {
        /// The file being written.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl RecordError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| RecordError::Io { path, source }
    }
}
