//! Checkpoints named by a Hugging Face Hub reference (`facebook/VGGT-1B`): resolved to a file of
//! the Hub cache the Python tools share (`$HF_HOME/hub/models--owner--name/…`), downloaded on
//! first use with `hf-hub`.
//!
//! The caller says where the cache is, which endpoint and token to use and whether the network
//! may be touched ([`HubAccess`]); this module reads no environment variable and draws nothing:
//! the download's progress comes out as [`DownloadEvent`]s.

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use hf_hub::api::sync::{ApiBuilder, ApiError};
use hf_hub::{Cache, Repo, RepoType};

/// The official VGGT checkpoint.
pub const DEFAULT_REPO: &str = "facebook/VGGT-1B";
/// The file a reference that names only a repository means.
pub const DEFAULT_FILE: &str = "model.safetensors";
/// The revision a reference without `@revision` means.
pub const DEFAULT_REVISION: &str = "main";
/// The public Hub.
pub const DEFAULT_ENDPOINT: &str = "https://huggingface.co";

/// One file of a model repository on the Hub at one revision.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HubFile {
    /// `owner/name`.
    pub repo: String,
    /// A branch, tag or commit.
    pub revision: String,
    /// The path inside the repository.
    pub file: String,
}

/// What a `--weights` value names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightsRef {
    Local(PathBuf),
    Hub(HubFile),
}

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

impl HubFile {
    /// The repository's default checkpoint: `model.safetensors` on `main`.
    pub fn new(repo: &str) -> HubFile {
        HubFile {
            repo: repo.to_string(),
            revision: DEFAULT_REVISION.to_string(),
            file: DEFAULT_FILE.to_string(),
        }
    }

    /// `owner/name`, `owner/name/path/to/file`, each with an optional `@revision` after the
    /// name (`owner/name@v1/file`, `owner/name@refs/pr/3`); `None` when `s` has not that shape.
    pub fn parse(s: &str) -> Option<HubFile> {
        let s = s.strip_suffix('/').unwrap_or(s);
        let segs: Vec<&str> = s.split('/').collect();
        if segs.len() < 2 {
            return None;
        }
        let owner = segs[0];
        let (name, revision) = match segs[1].split_once('@') {
            Some((n, r)) => (n, Some(r)),
            None => (segs[1], None),
        };
        let mut rest = &segs[2..];
        let revision = match revision {
            // The Hub's pull-request and conversion refs hold slashes of their own.
            Some("refs") if rest.len() >= 2 && matches!(rest[0], "pr" | "convert") => {
                let r = format!("refs/{}/{}", rest[0], rest[1]);
                rest = &rest[2..];
                r
            }
            Some(r) if !r.is_empty() && !r.contains(char::is_whitespace) => r.to_string(),
            Some(_) => return None,
            None => DEFAULT_REVISION.to_string(),
        };
        if !is_repo_part(owner) || !is_repo_part(name) {
            return None;
        }
        if rest
            .iter()
            .any(|c| c.is_empty() || *c == "." || *c == ".." || c.contains('\\'))
        {
            return None;
        }
        Some(HubFile {
            repo: format!("{owner}/{name}"),
            revision,
            file: if rest.is_empty() {
                DEFAULT_FILE.to_string()
            } else {
                rest.join("/")
            },
        })
    }

    /// `owner/name/file`, with `@revision` after the name unless it is `main`.
    pub fn label(&self) -> String {
        if self.revision == DEFAULT_REVISION {
            format!("{}/{}", self.repo, self.file)
        } else {
            format!("{}@{}/{}", self.repo, self.revision, self.file)
        }
    }

    /// The file's download URL on `endpoint` (the Hub's `resolve` layout).
    pub fn url(&self, endpoint: &str) -> String {
        format!(
            "{endpoint}/{}/resolve/{}/{}",
            self.repo,
            self.revision.replace('/', "%2F"),
            self.file
        )
    }

    fn repo(&self) -> Repo {
        Repo::with_revision(self.repo.clone(), RepoType::Model, self.revision.clone())
    }

    /// The repository's folder in the cache (`models--owner--name`).
    pub fn cache_folder(&self, cache_dir: &Path) -> PathBuf {
        cache_dir.join(self.repo().folder_name())
    }
}

/// An owner or repository name as the Hub allows it: letters, digits, `-`, `_`, `.`, starting
/// and ending with a letter, digit or `_`, without `--` or `..`, at most 96 characters.
fn is_repo_part(s: &str) -> bool {
    let edge = |c: char| c.is_ascii_alphanumeric() || c == '_';
    !s.is_empty()
        && s.len() <= 96
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        && s.starts_with(edge)
        && s.ends_with(edge)
        && !s.contains("--")
        && !s.contains("..")
}

impl WeightsRef {
    /// What `arg` names, from its spelling alone: `hf://…` is always the Hub; a value shaped
    /// like a local path (absolute, `./`, `../`, `~`, a drive or a backslash, one segment, or
    /// `dir/file.safetensors`) is local; `owner/name[@revision][/file]` is the Hub.
    pub fn parse(arg: &OsStr) -> Result<WeightsRef> {
        let Some(s) = arg.to_str() else {
            return Ok(WeightsRef::Local(PathBuf::from(arg)));
        };
        if let Some(rest) = s.strip_prefix("hf://") {
            return HubFile::parse(rest).map(WeightsRef::Hub).ok_or_else(|| {
                anyhow!(
                    "{s} is not a Hugging Face Hub reference: expected \
                     hf://owner/name[@revision][/path/to/file]"
                )
            });
        }
        let local = WeightsRef::Local(PathBuf::from(s));
        let path_shaped = s.starts_with(['/', '~', '\\'])
            || s.starts_with("./")
            || s.starts_with("../")
            || s == "."
            || s == ".."
            || s.contains(['\\', ':']);
        if path_shaped {
            return Ok(local);
        }
        Ok(match HubFile::parse(s) {
            // `weights/model.safetensors` is a folder and a file, not a repository.
            Some(_) if s.matches('/').count() == 1 && s.ends_with(".safetensors") => local,
            Some(h) => WeightsRef::Hub(h),
            None => local,
        })
    }

    /// [`WeightsRef::parse`], but an existing path always wins, and `dir/…/file.safetensors`
    /// whose first folder exists here is local too.
    pub fn from_arg(arg: &OsStr) -> Result<WeightsRef> {
        WeightsRef::from_arg_in(arg, Path::new("."))
    }

    /// [`WeightsRef::from_arg`] with relative paths taken from `cwd`.
    fn from_arg_in(arg: &OsStr, cwd: &Path) -> Result<WeightsRef> {
        let path = Path::new(arg);
        if cwd.join(path).exists() {
            return Ok(WeightsRef::Local(path.to_path_buf()));
        }
        let r = WeightsRef::parse(arg)?;
        if let WeightsRef::Hub(h) = &r
            && !arg.to_string_lossy().starts_with("hf://")
            && h.file.ends_with(".safetensors")
            && path
                .components()
                .next()
                .is_some_and(|c| cwd.join(c.as_os_str()).is_dir())
        {
            return Ok(WeightsRef::Local(path.to_path_buf()));
        }
        Ok(r)
    }
}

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

/// hf-hub's error as a sentence saying what failed and what to do.
fn explain(
    e: ApiError,
    access: &HubAccess,
    file: &HubFile,
    size: Option<u64>,
    done: u64,
) -> anyhow::Error {
    let label = file.label();
    let endpoint = &access.endpoint;
    let folder = file.cache_folder(&access.cache_dir);
    let elsewhere = "or download it where the Hub is reachable and pass `--weights PATH`";
    match e {
        ApiError::RequestError(e) => match *e {
            ureq::Error::Status(code, response) => {
                let hub_code = response.header("x-error-code").unwrap_or("").to_string();
                let hub_message = response
                    .header("x-error-message")
                    .map(|m| format!(" ({m})"))
                    .unwrap_or_default();
                let page = format!("{endpoint}/{}", file.repo);
                match (code, hub_code.as_str()) {
                    (_, "RepoNotFound") => anyhow!(
                        "{endpoint} has no repository {} (or it is private and needs HF_TOKEN): \
                         answered {code}{hub_message} for {label}",
                        file.repo
                    ),
                    (_, "RevisionNotFound") => anyhow!(
                        "{} has no revision {} on {endpoint}{hub_message}",
                        file.repo,
                        file.revision
                    ),
                    (_, "EntryNotFound") | (404, _) => anyhow!(
                        "{endpoint} has no file {} in {} at revision {} (answered \
                         {code}{hub_message}): check the name on {page}",
                        file.file,
                        file.repo,
                        file.revision
                    ),
                    (401 | 403, _) => {
                        let token = if access.token.is_some() {
                            "the token given (HF_TOKEN or the token file) was refused or its \
                             account has no access"
                        } else {
                            "no token was given"
                        };
                        anyhow!(
                            "{endpoint} refused {label} ({code}{hub_message}): the repository is \
                             gated or private and {token}. Accept the licence on the model page \
                             {page} and set HF_TOKEN to an access token of that account \
                             (https://huggingface.co/settings/tokens)"
                        )
                    }
                    _ => anyhow!(
                        "{endpoint} answered {code} {}{hub_message} for {}; try again later, \
                         {elsewhere}",
                        response.status_text(),
                        file.url(endpoint)
                    ),
                }
            }
            ureq::Error::Transport(t) => {
                let mut cause = t.kind().to_string();
                if let Some(m) = t.message() {
                    cause += &format!(": {m}");
                }
                if let Some(s) = std::error::Error::source(&t) {
                    cause += &format!(": {s}");
                }
                anyhow!(
                    "could not reach {endpoint} to download {label}: {cause}. Check the network \
                     connection (and HF_ENDPOINT, or a proxy in HTTPS_PROXY), {elsewhere}, or set \
                     HF_HUB_OFFLINE=1 to use only the Hugging Face cache"
                )
            }
        },
        ApiError::IoError(e) => match size {
            Some(size) => anyhow!(
                "downloading {label} from {endpoint} stopped after {done} of {size} bytes: {e}. \
                 Run the command again to resume (the partial file stays in {})",
                folder.join("blobs").display()
            ),
            None => anyhow!(
                "could not write the Hugging Face cache {} for {label}: {e} (set HF_HOME to a \
                 writable folder)",
                access.cache_dir.display()
            ),
        },
        ApiError::MissingHeader(h) | ApiError::InvalidHeader(h) => anyhow!(
            "{endpoint} does not answer like the Hugging Face Hub: its answer for {} has no valid \
             {h} header (check HF_ENDPOINT)",
            file.url(endpoint)
        ),
        ApiError::ParseIntError(_) => anyhow!(
            "{endpoint} does not answer like the Hugging Face Hub: its Content-Range for {} is not \
             a byte count (check HF_ENDPOINT)",
            file.url(endpoint)
        ),
        ApiError::InvalidResume => anyhow!(
            "the partial download of {label} in {} is larger than the file on {endpoint}: delete \
             the `.part` files there and run again",
            folder.join("blobs").display()
        ),
        ApiError::LockAcquisition(lock) => anyhow!(
            "another process is downloading {label} (it holds {}): wait for it to finish and run \
             again",
            lock.display()
        ),
        other => anyhow!("downloading {label} from {endpoint}: {other}"),
    }
}

/// `path` holds the whole file: as many bytes as the server announced (when it did) and as its
/// safetensors header describes (8 + header + the end of the last tensor's data).
fn check_complete(path: &Path, file: &HubFile, announced: Option<u64>) -> Result<()> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    // The snapshot entry is a link to the blob holding the bytes: both go.
    let blob = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let remove = if blob == path {
        format!("delete {}", path.display())
    } else {
        format!("delete {} and {}", blob.display(), path.display())
    };
    if let Some(n) = announced
        && n != len
    {
        bail!(
            "{} ({}) is {len} bytes but the server announced {n}: the download is incomplete; \
             {remove} and run again",
            path.display(),
            file.label()
        );
    }
    let described = safetensors_length(path).with_context(|| {
        format!(
            "{} ({}): {remove} and run again",
            path.display(),
            file.label()
        )
    })?;
    if described != len {
        bail!(
            "{} ({}) is {len} bytes but its safetensors header describes {described}: the file is \
             incomplete or damaged; {remove} and run again",
            path.display(),
            file.label()
        );
    }
    Ok(())
}

/// The length a safetensors file must have: 8 + its header's length + the largest end of the
/// tensors' `data_offsets`.
fn safetensors_length(path: &Path) -> Result<u64> {
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let mut n = [0u8; 8];
    f.read_exact(&mut n)
        .map_err(|_| anyhow!("it is {len} bytes, too short for a safetensors header"))?;
    let n = u64::from_le_bytes(n);
    if n > len - 8 {
        bail!("it is {len} bytes, shorter than its safetensors header of {n} bytes says");
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header)?;
    let header: serde_json::Value = serde_json::from_slice(&header)
        .map_err(|e| anyhow!("it is not a safetensors file (header: {e})"))?;
    let obj = header
        .as_object()
        .ok_or_else(|| anyhow!("it is not a safetensors file (the header is not an object)"))?;
    let mut end = 0u64;
    for (name, v) in obj {
        if name == "__metadata__" {
            continue;
        }
        let e = v
            .get("data_offsets")
            .and_then(|o| o.get(1))
            .and_then(|o| o.as_u64())
            .ok_or_else(|| anyhow!("its safetensors header gives {name} no data_offsets"))?;
        end = end.max(e);
    }
    Ok(8 + n + end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hub(repo: &str, revision: &str, file: &str) -> WeightsRef {
        WeightsRef::Hub(HubFile {
            repo: repo.into(),
            revision: revision.into(),
            file: file.into(),
        })
    }

    fn parse(s: &str) -> WeightsRef {
        WeightsRef::parse(OsStr::new(s)).unwrap()
    }

    fn local(s: &str) -> WeightsRef {
        WeightsRef::Local(PathBuf::from(s))
    }

    #[test]
    fn repository_alone_means_its_model_safetensors_on_main() {
        assert_eq!(
            parse("facebook/VGGT-1B"),
            hub("facebook/VGGT-1B", "main", "model.safetensors")
        );
        assert_eq!(
            parse("facebook/VGGT-1B/"),
            hub("facebook/VGGT-1B", "main", "model.safetensors")
        );
        assert_eq!(
            parse("hf://facebook/VGGT-1B"),
            hub("facebook/VGGT-1B", "main", "model.safetensors")
        );
    }

    #[test]
    fn files_and_revisions() {
        assert_eq!(
            parse("facebook/VGGT-1B/model.safetensors"),
            hub("facebook/VGGT-1B", "main", "model.safetensors")
        );
        assert_eq!(
            parse("owner/name/sub/dir/w.safetensors"),
            hub("owner/name", "main", "sub/dir/w.safetensors")
        );
        assert_eq!(
            parse("facebook/VGGT-1B@main"),
            hub("facebook/VGGT-1B", "main", "model.safetensors")
        );
        assert_eq!(
            parse("hf://a_b/c.d-e@v1.0/x.safetensors"),
            hub("a_b/c.d-e", "v1.0", "x.safetensors")
        );
        assert_eq!(
            parse("o/n@refs/pr/3/f.bin"),
            hub("o/n", "refs/pr/3", "f.bin")
        );
        let h = HubFile::parse("o/n@refs/pr/3").unwrap();
        assert_eq!(h.revision, "refs/pr/3");
        assert_eq!(
            h.url("http://x"),
            "http://x/o/n/resolve/refs%2Fpr%2F3/model.safetensors"
        );
        assert_eq!(h.label(), "o/n@refs/pr/3/model.safetensors");
        assert_eq!(HubFile::new("o/n").label(), "o/n/model.safetensors");
    }

    #[test]
    fn local_path_shapes_stay_local() {
        for s in [
            "model.safetensors",
            "weights/model.safetensors",
            "/abs/facebook/VGGT-1B",
            "./facebook/VGGT-1B",
            "../facebook/VGGT-1B",
            "~/models/VGGT-1B/model.safetensors",
            "C:\\models\\model.safetensors",
            "c:/models/x/model.safetensors",
            "facebook",
            ".",
            "..",
            "a//b",
            "-bad/name",
            "bad--owner/name",
            "owner/na..me",
            "owner/name/../escape",
            "owner/name@/file",
        ] {
            assert_eq!(parse(s), local(s), "{s}");
        }
    }

    #[test]
    fn malformed_hf_urls_are_refused() {
        for s in ["hf://", "hf://facebook", "hf://a//b", "hf://o/n@"] {
            let e = WeightsRef::parse(OsStr::new(s)).unwrap_err().to_string();
            assert!(e.contains(s) && e.contains("hf://owner/name"), "{s}: {e}");
        }
    }

    #[test]
    fn an_existing_path_or_folder_wins() {
        let dir = tempfile::tempdir().unwrap();
        let cwd = dir.path();
        std::fs::create_dir_all(cwd.join("runs/exp")).unwrap();
        std::fs::create_dir_all(cwd.join("owner/name")).unwrap();
        std::fs::write(cwd.join("owner/name/model.safetensors"), b"x").unwrap();
        let r = |s: &str| WeightsRef::from_arg_in(OsStr::new(s), cwd).unwrap();
        assert_eq!(
            r("owner/name/model.safetensors"),
            local("owner/name/model.safetensors")
        );
        assert_eq!(
            r("runs/exp/model.safetensors"),
            local("runs/exp/model.safetensors")
        );
        assert_eq!(r("runs/exp"), local("runs/exp"));
        assert_eq!(
            r("other/repo"),
            hub("other/repo", "main", "model.safetensors")
        );
        // Only the spelling decides for hf://.
        assert_eq!(
            r("hf://runs/exp/model.safetensors"),
            hub("runs/exp", "main", "model.safetensors")
        );
    }
}
