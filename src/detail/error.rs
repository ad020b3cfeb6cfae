//! What can go wrong detailing a shot, typed so a caller can tell a bad input (the user fixes
//! the file; the daemon writes `NAME.error.txt` and retries on the next save) from a
//! cancelled run or an internal failure, and can show the file and line.

use std::path::{Path, PathBuf};

use crate::detail::sidecar::SidecarError;
use crate::model::Cancelled;
use crate::motion::bvh::BvhError;

#[derive(Debug, thiserror::Error)]
pub enum DetailError {
    /// The BVH cannot be read.
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// The sidecar cannot be read.
    #[error(transparent)]
    Sidecar(#[from] SidecarError),
    /// The file reads but cannot be detailed as it is (rig not recognised, too few keys...).
    #[error("{}: {message}", file.display())]
    Input { file: PathBuf, message: String },
    /// A setting (a [`crate::detail::DetailRequest`] field, as the caller spells it) is out of range.
    #[error("{setting} {message}")]
    Options { setting: &'static str, message: String },
    /// The output would overwrite an input or a file that is not a regular file.
    #[error("{0}")]
    Refused(String),
    /// Stopped through the progress callback.
    #[error("cancelled")]
    Cancelled,
    /// Writing the output failed, or the output would have held non-finite values.
    #[error("{0:#}")]
    Output(anyhow::Error),
    /// Anything else (a model failure): not the input's fault.
    #[error("{0:#}")]
    Internal(anyhow::Error),
}

impl DetailError {
    /// Sorts an error from the layers below: BVH and sidecar errors keep their type, a
    /// cancellation becomes [`DetailError::Cancelled`], anything else about `file` is an input error.
    pub fn from_input(file: &Path, e: anyhow::Error) -> DetailError {
        let e = match e.downcast::<BvhError>() {
            Ok(b) => return DetailError::Bvh(b),
            Err(e) => e,
        };
        let e = match e.downcast::<SidecarError>() {
            Ok(s) => return DetailError::Sidecar(s),
            Err(e) => e,
        };
        if e.downcast_ref::<Cancelled>().is_some() {
            return DetailError::Cancelled;
        }
        let text = format!("{e:#}");
        let prefix = format!("{}: ", file.display());
        let message = text.strip_prefix(&prefix).unwrap_or(&text).to_string();
        DetailError::Input { file: file.to_owned(), message }
    }

    /// From sampling: a cancellation or an internal failure.
    pub fn from_sampling(e: anyhow::Error) -> DetailError {
        if e.downcast_ref::<Cancelled>().is_some() {
            DetailError::Cancelled
        } else {
            DetailError::Internal(e)
        }
    }

    /// The file the error is about, if it is about one.
    pub fn file(&self) -> Option<&Path> {
        match self {
            DetailError::Bvh(BvhError::Io { path, .. } | BvhError::AtLine { path, .. } | BvhError::File { path, .. }) => Some(path),
            DetailError::Sidecar(s) => Some(s.path()),
            DetailError::Input { file, .. } => Some(file),
            _ => None,
        }
    }

    /// The 1-based line in [`DetailError::file`], where known.
    pub fn line(&self) -> Option<usize> {
        match self {
            DetailError::Bvh(BvhError::AtLine { line, .. }) => Some(*line),
            DetailError::Sidecar(s) => s.line(),
            _ => None,
        }
    }

    /// The user can fix this by editing their files (as opposed to a cancelled or failed run).
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            DetailError::Bvh(_)
                | DetailError::Sidecar(_)
                | DetailError::Input { .. }
                | DetailError::Options { .. }
                | DetailError::Refused(_)
        )
    }
}
