//! The one error type of the viewer: every variant names the file or option at fault, so the
//! command line can print it and exit instead of panicking.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// Everything that can go wrong while loading, rendering or writing.
#[derive(Debug, Error)]
pub enum ViewerError {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A file is not in a format the viewer reads, or is malformed.
    #[error("{}: {msg}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, in words.
        msg: String,
    },
    /// An array inside a file has the wrong shape or holds unusable values.
    #[error("{}: {field}: {msg}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The array or key (`joints`, `traj_mask`, a BVH joint, ...).
        field: String,
        /// What is wrong, in words.
        msg: String,
    },
    /// A command-line option has a value the viewer cannot use.
    #[error("{option}: {msg}")]
    Usage {
        /// The option, as typed (`--frames`, `--size`, ...).
        option: &'static str,
        /// What is wrong and what is expected.
        msg: String,
    },
    /// No graphics adapter could be created, or the device reported an error.
    #[error("graphics: {0}")]
    Gpu(String),
    /// Encoding a video through ffmpeg failed.
    #[error("video: {0}")]
    Video(String),
    /// The user interrupted a long render.
    #[error("interrupted; nothing was written")]
    Interrupted,
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, ViewerError>;

impl ViewerError {
    /// A format error about `path`.
    pub fn format(path: &Path, msg: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }

    /// A field error about `field` of `path`.
    pub fn field(path: &Path, field: impl Into<String>, msg: impl Into<String>) -> Self {
        Self::Field {
            path: path.to_path_buf(),
            field: field.into(),
            msg: msg.into(),
        }
    }

    /// An I/O error about `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A usage error about `option`.
    pub fn usage(option: &'static str, msg: impl Into<String>) -> Self {
        Self::Usage {
            option,
            msg: msg.into(),
        }
    }

    /// The process exit status for this error: 2 for bad input or options, 1 otherwise.
    #[must_use]
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Format { .. } | Self::Field { .. } | Self::Usage { .. } => 2,
            Self::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => 2,
            Self::Interrupted => 130,
            _ => 1,
        }
    }
}
