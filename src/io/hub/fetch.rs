//! The cached copy of a Hub file, or its download into the cache.

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow, bail};
use hf_hub::Cache;
use hf_hub::api::sync::ApiBuilder;

use super::complete::check_complete;
use super::failure::explain;
use super::reference::{DEFAULT_REVISION, HubFile};
use super::{DownloadEvent, HubAccess};

/// The cached copy of `file`, if there is one: the snapshot the revision's ref points to, or
/// for a commit hash its snapshot folder directly (the Python tools write no ref for those).
pub fn cached(access: &HubAccess, file: &HubFile) -> Option<PathBuf> {
    let cache = Cache::new(access.cache_dir.clone());
    if let Some(p) = cache.repo(file.repo()).get(&file.file) {
        return Some(p);
    }
    let is_commit =
        file.revision.len() == 40 && file.revision.chars().all(|c| c.is_ascii_hexdigit());
    let p = file
        .cache_folder(&access.cache_dir)
        .join("snapshots")
        .join(&file.revision)
        .join(&file.file);
    (is_commit && p.is_file()).then_some(p)
}

/// The local path of `file`: the cached copy, else downloaded into the cache (resuming a cut
/// download), checked to be complete.
pub fn fetch(
    access: &HubAccess,
    file: &HubFile,
    on_event: &mut dyn FnMut(DownloadEvent<'_>),
) -> Result<PathBuf> {
    if let Some(p) = cached(access, file) {
        check_complete(&p, file, None)?;
        return Ok(p);
    }
    if access.offline {
        bail!(
            "HF_HUB_OFFLINE is set and {} is not in the Hugging Face cache {}: unset \
             HF_HUB_OFFLINE to let davggt download it, or download it into that cache where the \
             network is reachable (`hf download {} {}{}`, or {}), or pass `--weights PATH` to a \
             local copy",
            file.label(),
            access.cache_dir.display(),
            file.repo,
            file.file,
            if file.revision == DEFAULT_REVISION {
                String::new()
            } else {
                format!(" --revision {}", file.revision)
            },
            file.url(&access.endpoint),
        );
    }
    let cache = Cache::new(access.cache_dir.clone());
    let api = ApiBuilder::from_cache(cache)
        .with_endpoint(access.endpoint.clone())
        .with_token(access.token.clone())
        .with_progress(false)
        .build()
        .map_err(|e| anyhow!("setting up the download of {}: {e}", file.label()))?;
    let folder = file.cache_folder(&access.cache_dir);
    let mut progress = Reporter {
        file,
        folder: &folder,
        on_event,
        size: None,
        done: 0,
    };
    let got = api
        .repo(file.repo())
        .download_with_progress(&file.file, &mut progress);
    let (size, done) = (progress.size, progress.done);
    let path = got.map_err(|e| explain(e, access, file, size, done))?;
    check_complete(&path, file, size)?;
    Ok(path)
}

/// Forwards hf-hub's progress calls as [`DownloadEvent`]s and remembers the size the server
/// announced and how many bytes are on disk.
struct Reporter<'a> {
    file: &'a HubFile,
    folder: &'a Path,
    on_event: &'a mut dyn FnMut(DownloadEvent<'_>),
    size: Option<u64>,
    done: u64,
}

impl hf_hub::api::Progress for &mut Reporter<'_> {
    fn init(&mut self, size: usize, _filename: &str) {
        // hf-hub announces the download once before it opens the body and again when it does;
        // each time the count starts over from what is already on disk.
        let first = self.size.is_none();
        self.size = Some(size as u64);
        self.done = 0;
        if first {
            (self.on_event)(DownloadEvent::Started {
                file: self.file,
                size: size as u64,
                resumed_at: partial_bytes(self.folder),
                into: self.folder,
            });
        }
    }

    fn update(&mut self, bytes: usize) {
        self.done += bytes as u64;
        (self.on_event)(DownloadEvent::Advanced { done: self.done });
    }

    fn finish(&mut self) {
        (self.on_event)(DownloadEvent::Finished);
    }
}

/// The bytes of the largest partial download (`blobs/*.part`, hf-hub's resumable files) in a
/// repository's cache folder.
fn partial_bytes(folder: &Path) -> u64 {
    let Ok(dir) = std::fs::read_dir(folder.join("blobs")) else {
        return 0;
    };
    dir.flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "part"))
        .filter_map(|e| e.metadata().ok().map(|m| m.len()))
        .max()
        .unwrap_or(0)
}
