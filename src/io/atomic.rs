//! Atomic file writes: a temporary file beside the target, then a rename, so a failed run never
//! leaves a half-written output.
//!
//! Every temporary path a run is writing (these files, and the exporters' staging folders) is
//! registered while it exists. A caller that handles SIGINT or SIGTERM calls
//! [`remove_in_progress`] before it exits, so an interrupted run leaves nothing behind; the library
//! installs no handler itself.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};

static IN_PROGRESS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Set once [`remove_in_progress`] ran: nothing new may be created after it, or a write racing
/// the signal handler would recreate the folder it just removed.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// A temporary file or folder registered for removal on interruption while this guard lives.
pub struct InProgress(PathBuf);

impl InProgress {
    /// Registers a path that already exists.
    pub fn new(path: &Path) -> InProgress {
        lock().push(path.to_path_buf());
        InProgress(path.to_path_buf())
    }

    /// Creates something with `create` (which returns it and its path) and registers it in one
    /// step, so an interruption never finds it created but unregistered; refused once the run
    /// was interrupted.
    pub fn create<T>(create: impl FnOnce() -> Result<(T, PathBuf)>) -> Result<(T, InProgress)> {
        let mut v = lock();
        if INTERRUPTED.load(Ordering::SeqCst) {
            anyhow::bail!("interrupted");
        }
        let (t, path) = create()?;
        v.push(path.clone());
        Ok((t, InProgress(path)))
    }
}

impl Drop for InProgress {
    fn drop(&mut self) {
        let mut v = lock();
        if let Some(i) = v.iter().rposition(|p| *p == self.0) {
            v.remove(i);
        }
    }
}

fn lock() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    // A panic elsewhere must not stop the cleanup.
    IN_PROGRESS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every registered temporary file and folder (newest first) and refuses new ones from
/// then on; for a signal handler about to exit. Returns how many were removed.
pub fn remove_in_progress() -> usize {
    let mut guard = lock();
    INTERRUPTED.store(true, Ordering::SeqCst);
    let v = std::mem::take(&mut *guard);
    let mut n = 0;
    for p in v.iter().rev() {
        let removed = if p.is_dir() {
            std::fs::remove_dir_all(p)
        } else {
            std::fs::remove_file(p)
        };
        n += usize::from(removed.is_ok());
    }
    n
}

pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_streamed(path, &mut |f| {
        f.write_all(bytes)
            .with_context(|| format!("writing {}", path.display()))
    })
}

/// As [`write_bytes`], the contents written by `fill` into the temporary file (in order, or at
/// offsets), so a file of any size never has to be in memory; renamed into place only when
/// `fill` succeeds, removed otherwise.
pub fn write_streamed(
    path: &Path,
    fill: &mut dyn FnMut(&mut std::fs::File) -> Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let (mut tmp, _guard) = InProgress::create(|| {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let tmp = output_temp_file(dir)
            .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
        let p = tmp.path().to_path_buf();
        Ok((tmp, p))
    })?;
    fill(tmp.as_file_mut())?;
    tmp.as_file().sync_all().ok();
    tmp.persist(path)
        .with_context(|| format!("renaming into {}", path.display()))?;
    Ok(())
}

/// A temporary file for an output: created with the permissions an ordinary file gets (0666
/// less the umask, so 0644 under the usual 022) rather than a temporary file's private 0600,
/// because it is renamed into place as a result others read.
fn output_temp_file(dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let mut b = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(0o666));
    }
    b.tempfile_in(dir)
}

/// The lock a run holds while it writes `parent/leaf`: `parent/.{leaf}.lock` with its pid. It
/// keeps two runs from writing one output, and tells a later run whether the staging folders it
/// finds beside the output belong to a live run or to a killed one.
pub struct OutputLock {
    path: PathBuf,
    _registered: InProgress,
}

impl OutputLock {
    /// Takes the lock, first reclaiming what a killed run left: a lock whose pid no longer runs
    /// and the `.{leaf}.partial-*` / `.{leaf}.old-*` folders beside it. Returns the lock and the
    /// names of the folders removed. Fails if a live run holds the lock.
    pub fn acquire(parent: &Path, leaf: &str) -> Result<(OutputLock, Vec<String>)> {
        let path = parent.join(format!(".{leaf}.lock"));
        for _ in 0..2 {
            let created = InProgress::create(|| {
                let f = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&path)?;
                Ok((f, path.clone()))
            });
            match created {
                Ok((mut f, registered)) => {
                    write!(f, "{}", std::process::id())
                        .with_context(|| format!("writing {}", path.display()))?;
                    let lock = OutputLock {
                        path: path.clone(),
                        _registered: registered,
                    };
                    return Ok((lock, reclaim_abandoned(parent, leaf)));
                }
                Err(e)
                    if e.downcast_ref::<std::io::Error>()
                        .is_some_and(|e| e.kind() == std::io::ErrorKind::AlreadyExists) =>
                {
                    let owner = std::fs::read_to_string(&path).ok();
                    match owner.as_deref().map(str::trim).map(str::parse::<u32>) {
                        Some(Ok(pid)) if process_alive(pid) => anyhow::bail!(
                            "another davggt run (pid {pid}) is writing {}; wait for it or stop it (its lock is {})",
                            parent.join(leaf).display(),
                            path.display()
                        ),
                        // A killed run's lock: take it over.
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err(e.context(format!("creating {}", path.display()))),
            }
        }
        anyhow::bail!("could not take the lock {}", path.display())
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(unix)]
fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    // Signal 0 checks existence; EPERM means it exists under another user.
    // SAFETY: kill with signal 0 sends nothing.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

#[cfg(not(unix))]
fn process_alive(_pid: u32) -> bool {
    // Without a cheap check, assume the owner lives: a folder is never taken from a live run.
    true
}

/// The name, inside a `.{leaf}.old-*` folder, of the previous results set aside while new ones
/// replace them.
pub const MOVED_ASIDE: &str = "d";

/// Removes the staging and backup folders (`.{leaf}.partial-*`, `.{leaf}.old-*`) beside
/// `parent/leaf`; only called with the output's lock held, so none belongs to a live run. A
/// run killed after setting the old results aside and before putting the new ones in place left
/// no output: those old results go back first.
fn reclaim_abandoned(parent: &Path, leaf: &str) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return Vec::new();
    };
    let (partial, old) = (format!(".{leaf}.partial-"), format!(".{leaf}.old-"));
    let out_dir = parent.join(leaf);
    let mut found: Vec<(String, PathBuf)> = entries
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .filter(|(n, p)| (n.starts_with(&partial) || n.starts_with(&old)) && p.is_dir())
        .collect();
    found.sort();
    let mut out = Vec::new();
    for (name, p) in found {
        let aside = p.join(MOVED_ASIDE);
        if name.starts_with(&old) && aside.is_dir() && !out_dir.exists() {
            let _ = std::fs::rename(&aside, &out_dir);
        }
        if std::fs::remove_dir_all(&p).is_ok() {
            out.push(name);
        }
    }
    out
}
