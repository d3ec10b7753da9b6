//! Hub references: `owner/name[@revision][/file]`, `hf://…`, and telling them from local paths.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow};
use hf_hub::{Repo, RepoType};

/// The official VGGT checkpoint.
pub const DEFAULT_REPO: &str = "facebook/VGGT-1B";
/// The file a reference that names only a repository means.
pub const DEFAULT_FILE: &str = "model.safetensors";
/// The revision a reference without `@revision` means.
pub const DEFAULT_REVISION: &str = "main";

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

    pub(super) fn repo(&self) -> Repo {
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
