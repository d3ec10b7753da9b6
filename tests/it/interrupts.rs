//! Nothing left behind: SIGINT and SIGTERM sent to a real `reconstruct` while it exports remove
//! its staging folder, temporary files and lock; what a SIGKILL leaves is reclaimed by the next
//! run to the same output, and a live run's lock is never taken.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};

use davggt::io::atomic::{self, OutputLock};

use crate::common;

fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample")
}

/// `reconstruct` with the tiny model into `out`, paused for a minute after the export's first
/// file when `pause`; returns the child once it is paused (its staging folder exists).
fn start(out: &Path, pause: bool) -> Option<Child> {
    let (cfg, w) = common::tiny()?;
    let mut cmd = common::davggt_cmd();
    cmd.args(["reconstruct", &samples().display().to_string()])
        .args(["--config", &cfg.display().to_string()])
        .args(["--weights", &w.display().to_string()])
        .args(["--out", &out.display().to_string()])
        .args([
            "--size",
            "56",
            "--device",
            "cpu",
            "--chunk-size",
            "4",
            "--no-progress",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if pause {
        cmd.env("DAVGGT_TEST_EXPORT_PAUSE_MS", "60000");
    }
    let mut child = cmd.spawn().expect("starting davggt");
    if pause {
        let stderr = child.stderr.take().unwrap();
        let mut lines = BufReader::new(stderr).lines();
        loop {
            let line = lines
                .next()
                .expect("davggt ended before pausing in the export")
                .unwrap();
            if line.starts_with("test hook: export paused") {
                break;
            }
        }
        // Keep draining stderr so the child never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
    }
    Some(child)
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: sends a signal to our own child.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0);
}

fn staged(parent: &Path) -> Vec<String> {
    common::listing(parent)
        .into_iter()
        .filter(|n| n.starts_with(".out."))
        .collect()
}

#[test]
fn sigint_and_sigterm_during_the_export_leave_nothing() {
    for (sig, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("out");
        let Some(mut child) = start(&out, true) else {
            return;
        };
        let during = staged(t.path());
        assert!(
            during.iter().any(|n| n.starts_with(".out.partial-"))
                && during.contains(&".out.lock".to_string()),
            "{during:?}"
        );
        signal(&child, sig);
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(code), "signal {sig}");
        assert!(
            common::listing(t.path()).is_empty(),
            "signal {sig} left {:?}",
            common::listing(t.path())
        );
    }
}

#[test]
fn a_killed_run_is_reclaimed_by_the_next_and_a_live_one_is_not() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("out");
    let Some(mut child) = start(&out, true) else {
        return;
    };
    // While it runs, a second run to the same output is refused and takes nothing.
    let mut second = start(&out, false).unwrap();
    let o = second.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut second.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!o.success());
    assert!(
        err.contains(&format!("another davggt run (pid {})", child.id())),
        "{err}"
    );
    let left = staged(t.path());
    assert!(
        left.iter().any(|n| n.starts_with(".out.partial-")),
        "{left:?}"
    );

    // SIGKILL cannot be caught: the staging folder and the lock stay ...
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(staged(t.path()), left);
    // ... until the next run to that output, which reclaims them and completes.
    let next = start(&out, false).unwrap().wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&next.stderr);
    assert!(next.status.success(), "{err}");
    assert!(err.contains("note: removed .out.partial-"), "{err}");
    assert_eq!(common::listing(t.path()), vec!["out"]);
    assert!(out.join("cameras.json").is_file());
}

#[test]
fn results_set_aside_by_a_killed_run_are_put_back() {
    let t = tempfile::tempdir().unwrap();
    // A run killed after moving the old results aside, before the new ones were in place.
    let aside = t.path().join(".r.old-abc").join(atomic::MOVED_ASIDE);
    std::fs::create_dir_all(&aside).unwrap();
    std::fs::write(aside.join("cameras.json"), b"old").unwrap();
    std::fs::create_dir(t.path().join(".r.partial-xyz")).unwrap();
    std::fs::write(t.path().join(".r.lock"), b"999999999").unwrap();
    let (lock, reclaimed) = OutputLock::acquire(t.path(), "r").unwrap();
    assert_eq!(reclaimed, vec![".r.old-abc", ".r.partial-xyz"]);
    assert_eq!(
        std::fs::read(t.path().join("r/cameras.json")).unwrap(),
        b"old"
    );
    drop(lock);
    assert_eq!(common::listing(t.path()), vec!["r"]);
}
