//! Checkpoints named by a Hugging Face Hub reference (`facebook/VGGT-1B`): resolved to a file of
//! the Hub cache the Python tools share (`$HF_HOME/hub/models--owner--name/…`), downloaded on
//! first use with `hf-hub`.
//!
//! The caller says where the cache is, which endpoint and token to use and whether the network
//! may be touched ([`HubAccess`]); this module reads no environment variable and draws nothing:
//! the download's progress comes out as [`DownloadEvent`]s.

mod complete;
mod failure;
mod fetch;
mod reference;

use std::path::{Path, PathBuf};

pub use fetch::{cached, fetch};
pub use reference::{DEFAULT_FILE, DEFAULT_REPO, DEFAULT_REVISION, HubFile, WeightsRef};

/// The public Hub.
pub const DEFAULT_ENDPOINT: &str = "https://huggingface.co";

/// Where the Hub is and how it may be used.
#[derive(Debug, Clone)]
pub struct HubAccess {
    /// Base URL, without a trailing slash (`https://huggingface.co`).
    pub endpoint: String,
    /// The cache folder holding `models--owner--name/` (`$HF_HOME/hub`).
    pub cache_dir: PathBuf,
    /// Sent as `Authorization: Bearer …` (gated and private repositories).
    pub token: Option<String>,
    /// Never touch the network: only files already cached resolve.
    pub offline: bool,
}

/// Progress of one download, in the order they come.
#[derive(Debug, Clone)]
pub enum DownloadEvent<'a> {
    /// Bytes are about to be fetched; `resumed_at` bytes of an earlier, cut download are kept.
    Started {
        file: &'a HubFile,
        size: u64,
        resumed_at: u64,
        into: &'a Path,
    },
    /// `done` of the file's bytes are on disk.
    Advanced { done: u64 },
    /// The last byte arrived.
    Finished,
}
