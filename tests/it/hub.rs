//! `--weights owner/name`: the built binary against a local stand-in for the Hugging Face Hub (a
//! plain HTTP/1.1 server on 127.0.0.1 in the Hub's `/{owner}/{name}/resolve/{rev}/{file}`
//! layout), serving the tiny fixture checkpoint: the cache layout, no request once cached,
//! resume after a cut connection, offline use, gated repositories and truncated files.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common;

const REPO: &str = "owner/tiny";
const FILE: &str = "model.safetensors";
const COMMIT: &str = "0123456789abcdef0123456789abcdef01234567";
const ETAG: &str = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08";

/// What the stand-in serves for `/owner/tiny/resolve/main/model.safetensors`.
#[derive(Clone)]
struct Served {
    body: Vec<u8>,
    /// The size announced in `Content-Range` (normally the body's).
    announced: u64,
    /// The first full-body answer stops after this many bytes and closes the connection.
    cut_after: Option<usize>,
    /// Requests without `Authorization: Bearer <token>` get 401.
    token: Option<String>,
}

impl Served {
    fn file(body: Vec<u8>) -> Served {
        Served {
            announced: body.len() as u64,
            body,
            cut_after: None,
            token: None,
        }
    }
}

/// One request the stand-in saw.
#[derive(Debug, Clone)]
struct Seen {
    path: String,
    range: Option<(u64, Option<u64>)>,
    auth: Option<String>,
}

struct StandIn {
    url: String,
    seen: Arc<Mutex<Vec<Seen>>>,
}

impl StandIn {
    fn start(served: Served) -> StandIn {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("http://{}", listener.local_addr().unwrap());
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = seen.clone();
        // Serves until the test binary exits; one connection at a time, each closed after its
        // answer (`Connection: close`), so no client keeps one open.
        std::thread::spawn(move || {
            let mut cut_after = served.cut_after;
            for conn in listener.incoming().flatten() {
                let _ = answer(conn, &served, &mut cut_after, &log);
            }
        });
        StandIn { url, seen }
    }

    fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

fn answer(
    mut conn: TcpStream,
    served: &Served,
    cut_after: &mut Option<usize>,
    log: &Mutex<Vec<Seen>>,
) -> std::io::Result<()> {
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut line = String::new();
    reader.read_line(&mut line)?;
    let path = line.split_whitespace().nth(1).unwrap_or("").to_string();
    let (mut range, mut auth) = (None, None);
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h.trim().is_empty() {
            break;
        }
        let Some((name, value)) = h.trim().split_once(':') else {
            continue;
        };
        let value = value.trim();
        match name.to_ascii_lowercase().as_str() {
            "range" => {
                let (a, b) = value
                    .strip_prefix("bytes=")
                    .unwrap()
                    .split_once('-')
                    .unwrap();
                range = Some((a.parse().unwrap(), b.parse().ok()));
            }
            "authorization" => auth = Some(value.to_string()),
            _ => {}
        }
    }
    log.lock().unwrap().push(Seen {
        path: path.clone(),
        range,
        auth: auth.clone(),
    });
    let refuse = |conn: &mut TcpStream, status: &str, code: &str| {
        let head = format!(
            "HTTP/1.1 {status}\r\nx-error-code: {code}\r\nContent-Length: 0\r\n\
             Connection: close\r\n\r\n"
        );
        conn.write_all(head.as_bytes())
    };
    if let Some(t) = &served.token
        && auth.as_deref() != Some(&format!("Bearer {t}"))
    {
        // The Hub's answer to a gated repository without access carries no more than this.
        let head = "HTTP/1.1 401 Unauthorized\r\nContent-Length: 0\r\nConnection: close\r\n\r\n";
        return conn.write_all(head.as_bytes());
    }
    if !path.starts_with(&format!("/{REPO}/")) {
        return refuse(&mut conn, "404 Not Found", "RepoNotFound");
    }
    if path != format!("/{REPO}/resolve/main/{FILE}") {
        return refuse(&mut conn, "404 Not Found", "EntryNotFound");
    }
    let body = &served.body;
    let (status, start, end) = match range {
        Some((a, b)) => {
            let end = b.unwrap_or(served.announced - 1).min(body.len() as u64 - 1);
            ("206 Partial Content", a as usize, end as usize)
        }
        None => ("200 OK", 0, body.len() - 1),
    };
    let slice = &body[start..=end];
    let mut head = format!(
        "HTTP/1.1 {status}\r\nContent-Length: {}\r\nx-repo-commit: {COMMIT}\r\n\
         etag: \"{ETAG}\"\r\nConnection: close\r\n",
        slice.len()
    );
    if range.is_some() {
        head += &format!(
            "Content-Range: bytes {start}-{}/{}\r\n",
            start + slice.len() - 1,
            served.announced
        );
    }
    head += "\r\n";
    conn.write_all(head.as_bytes())?;
    // A full body (not the `bytes=0-0` probe) is cut once if asked.
    let whole = range.is_none_or(|(_, b)| b.is_none());
    match cut_after.take_if(|_| whole && start == 0) {
        Some(n) => {
            conn.write_all(&slice[..n])?;
            conn.flush()?;
            conn.shutdown(std::net::Shutdown::Both)
        }
        None => conn.write_all(slice),
    }
}

/// `davggt` pointed at `endpoint` with the cache in `hf_home`, allowed on the network.
fn cmd(endpoint: &str, hf_home: &Path) -> Command {
    let mut c = common::davggt_cmd();
    c.env("HF_ENDPOINT", endpoint)
        .env("HF_HOME", hf_home)
        .env_remove("HF_HUB_OFFLINE");
    c
}

/// `infer` with the tiny config and `--weights weights` but no input: it resolves, downloads
/// and verifies the weights against the config, then stops at the missing input. That stop
/// (and no earlier one) says the weights step passed, without running the model.
fn weights_only(c: &mut Command, weights: &str) -> Output {
    let (cfg, _) = common::tiny().unwrap();
    c.args(["infer", "--device", "cpu", "--config"])
        .arg(&cfg)
        .args(["--weights", weights])
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The stop [`weights_only`] expects once the weights are in place.
fn assert_weights_passed(o: &Output) {
    let err = stderr(o);
    assert!(!o.status.success());
    assert!(
        err.contains("give --images"),
        "the weights step failed: {err}"
    );
}

fn assert_failed_with(o: &Output, needles: &[&str]) -> String {
    let err = stderr(o);
    assert!(!o.status.success(), "succeeded: {err}");
    for n in needles {
        assert!(err.contains(n), "no {n:?} in: {err}");
    }
    assert!(
        !err.contains("Error {") && !err.contains("Status("),
        "Debug text: {err}"
    );
    err
}

/// The snapshot entry the Hub cache layout puts the file at.
fn snapshot(hf_home: &Path) -> PathBuf {
    hf_home.join(format!("hub/models--owner--tiny/snapshots/{COMMIT}/{FILE}"))
}

fn fixture_bytes() -> Option<Vec<u8>> {
    let (_, w) = common::tiny()?;
    Some(std::fs::read(w).unwrap())
}

#[test]
fn downloads_into_the_hub_cache_once_then_runs_from_it() {
    let Some(bytes) = fixture_bytes() else { return };
    let Some(fx) = common::fixtures("vggt-tiny") else {
        return;
    };
    let hub = StandIn::start(Served::file(bytes.clone()));
    let home = tempfile::tempdir().unwrap();
    let run = || {
        cmd(&hub.url, home.path())
            .args(["infer", "--device", "cpu", "--weights", REPO, "--config"])
            .arg(fx.join("config.json"))
            .arg("--input-tensor")
            .arg(fx.join("expected.safetensors"))
            .output()
            .unwrap()
    };
    let o = run();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let cached = snapshot(home.path());
    assert_eq!(
        std::fs::read(&cached).unwrap(),
        bytes,
        "{}",
        cached.display()
    );
    // The refs file the Python tools read, and the blob the snapshot links to.
    let folder = home.path().join("hub/models--owner--tiny");
    assert_eq!(
        std::fs::read_to_string(folder.join("refs/main")).unwrap(),
        COMMIT
    );
    assert_eq!(
        std::fs::canonicalize(&cached).unwrap(),
        std::fs::canonicalize(folder.join("blobs").join(ETAG)).unwrap()
    );
    let line = format!(
        "downloading owner/tiny model.safetensors ({}) into {}",
        format_args!("{:.1} MB", bytes.len() as f64 / 1e6),
        folder.display()
    );
    assert!(err.contains(&line), "no {line:?} in: {err}");
    assert!(
        !err.contains('\x1b'),
        "ANSI codes on a non-terminal stderr: {err:?}"
    );
    let first = hub.seen().len();
    assert!(first >= 2, "{:?}", hub.seen());
    // From the cache: no request, no download line, the same run.
    let o = run();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(hub.seen().len(), first, "{:?}", hub.seen());
    assert!(!err.contains("downloading"), "{err}");
    // Offline, the cached file still resolves.
    let o = weights_only(cmd(&hub.url, home.path()).env("HF_HUB_OFFLINE", "1"), REPO);
    assert_weights_passed(&o);
    assert_eq!(hub.seen().len(), first);
    // The other spellings of the same file resolve to it without a request too.
    for r in [
        "owner/tiny/model.safetensors",
        "hf://owner/tiny",
        "owner/tiny@main",
    ] {
        assert_weights_passed(&weights_only(&mut cmd(&hub.url, home.path()), r));
    }
    assert_eq!(hub.seen().len(), first);
    // DAVGGT_WEIGHTS takes a Hub reference as --weights does.
    let (cfg, _) = common::tiny().unwrap();
    let o = cmd(&hub.url, home.path())
        .env("DAVGGT_WEIGHTS", REPO)
        .args(["infer", "--device", "cpu", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_weights_passed(&o);
}

#[test]
fn a_cut_download_resumes_where_it_stopped() {
    let Some(bytes) = fixture_bytes() else { return };
    let cut = 1_000_000;
    let hub = StandIn::start(Served {
        cut_after: Some(cut),
        ..Served::file(bytes.clone())
    });
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(&mut cmd(&hub.url, home.path()), REPO);
    let stopped = format!("stopped after {cut} of {} bytes", bytes.len());
    assert_failed_with(
        &o,
        &["owner/tiny/model.safetensors", &stopped, "again to resume"],
    );
    assert!(!snapshot(home.path()).exists());
    let part = home
        .path()
        .join(format!("hub/models--owner--tiny/blobs/{ETAG}.part"));
    assert_eq!(std::fs::metadata(&part).unwrap().len(), cut as u64);
    let before = hub.seen().len();
    let o = weights_only(&mut cmd(&hub.url, home.path()), REPO);
    assert_weights_passed(&o);
    assert!(
        stderr(&o).contains("resuming after 1.0 MB"),
        "{}",
        stderr(&o)
    );
    let resumed: Vec<_> = hub.seen()[before..]
        .iter()
        .filter_map(|s| s.range)
        .filter(|r| r.0 > 0)
        .collect();
    assert_eq!(resumed, vec![(cut as u64, None)], "{:?}", hub.seen());
    assert_eq!(std::fs::read(snapshot(home.path())).unwrap(), bytes);
    assert!(!part.exists());
}

#[test]
fn offline_and_unreachable_endpoints_are_named_quickly() {
    let Some(bytes) = fixture_bytes() else { return };
    let hub = StandIn::start(Served::file(bytes));
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(cmd(&hub.url, home.path()).env("HF_HUB_OFFLINE", "1"), REPO);
    assert_failed_with(
        &o,
        &[
            "HF_HUB_OFFLINE",
            "owner/tiny/model.safetensors",
            "hf download owner/tiny model.safetensors",
            "--weights PATH",
        ],
    );
    assert!(hub.seen().is_empty(), "{:?}", hub.seen());
    // A port nothing listens on.
    let closed = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        format!("http://{}", l.local_addr().unwrap())
    };
    let t = Instant::now();
    let o = weights_only(&mut cmd(&closed, home.path()), REPO);
    assert_failed_with(
        &o,
        &[
            &format!("could not reach {closed} to download owner/tiny/model.safetensors"),
            "--weights PATH",
            "HF_HUB_OFFLINE",
        ],
    );
    assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());
}

#[test]
fn the_default_is_facebook_vggt_1b() {
    let tmp = tempfile::tempdir().unwrap();
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample");
    let out = tmp.path().join("r");
    let args = [
        "reconstruct".as_ref(),
        samples.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    // Offline (as every test runs) with an empty cache.
    let o = common::davggt_cmd().args(args).output().unwrap();
    assert_failed_with(
        &o,
        &[
            "facebook/VGGT-1B/model.safetensors",
            "HF_HUB_OFFLINE",
            "5.03 GB",
            "CC BY-NC 4.0",
        ],
    );
    // Online, that is the file asked for (this Hub has no such repository).
    let Some(bytes) = fixture_bytes() else { return };
    let hub = StandIn::start(Served::file(bytes));
    let o = cmd(&hub.url, tmp.path()).args(args).output().unwrap();
    assert_failed_with(&o, &["has no repository facebook/VGGT-1B"]);
    let paths: Vec<_> = hub.seen().into_iter().map(|s| s.path).collect();
    assert_eq!(
        paths,
        vec!["/facebook/VGGT-1B/resolve/main/model.safetensors"]
    );
    assert!(!out.exists());
    // Its weights fit VGGT-1B only: another model's config needs them named, and nothing is
    // asked of the Hub.
    let before = hub.seen().len();
    let (cfg, _) = common::tiny().unwrap();
    let o = cmd(&hub.url, tmp.path())
        .args(["infer", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_failed_with(
        &o,
        &[
            "no VGGT weights given for the model of --config",
            "--weights",
        ],
    );
    assert_eq!(hub.seen().len(), before);
}

#[test]
fn gated_repositories_need_hf_token() {
    let Some(bytes) = fixture_bytes() else { return };
    let hub = StandIn::start(Served {
        token: Some("T".into()),
        ..Served::file(bytes.clone())
    });
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(cmd(&hub.url, home.path()).env_remove("HF_TOKEN"), REPO);
    assert_failed_with(
        &o,
        &["401", "licence", "HF_TOKEN", &format!("{}/{REPO}", hub.url)],
    );
    let o = weights_only(cmd(&hub.url, home.path()).env("HF_TOKEN", "wrong"), REPO);
    assert_failed_with(&o, &["401", "was refused", "HF_TOKEN"]);
    let o = weights_only(cmd(&hub.url, home.path()).env("HF_TOKEN", "T"), REPO);
    assert_weights_passed(&o);
    assert_eq!(std::fs::read(snapshot(home.path())).unwrap(), bytes);
    assert!(
        hub.seen()
            .iter()
            .rev()
            .take(2)
            .all(|s| s.auth.as_deref() == Some("Bearer T")),
        "{:?}",
        hub.seen()
    );
    // The token file of the cache (`huggingface-cli login`) serves as well.
    let home = tempfile::tempdir().unwrap();
    std::fs::write(home.path().join("token"), "T\n").unwrap();
    let o = weights_only(cmd(&hub.url, home.path()).env_remove("HF_TOKEN"), REPO);
    assert_weights_passed(&o);
}

#[test]
fn missing_repositories_and_files_are_named() {
    let Some(bytes) = fixture_bytes() else { return };
    let hub = StandIn::start(Served::file(bytes));
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(&mut cmd(&hub.url, home.path()), "owner/none");
    assert_failed_with(&o, &["has no repository owner/none", "404"]);
    let o = weights_only(
        &mut cmd(&hub.url, home.path()),
        "owner/tiny/other.safetensors",
    );
    assert_failed_with(&o, &["has no file other.safetensors in owner/tiny", "404"]);
}

#[test]
fn a_short_file_is_refused_by_its_size() {
    let Some(bytes) = fixture_bytes() else { return };
    let full = bytes.len();
    // The server's own size agrees with the short body: only the safetensors header knows.
    let short = full - 1000;
    let hub = StandIn::start(Served::file(bytes[..short].to_vec()));
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(&mut cmd(&hub.url, home.path()), REPO);
    let err = assert_failed_with(
        &o,
        &[
            &format!("is {short} bytes but its safetensors header describes {full}"),
            &snapshot(home.path()).display().to_string(),
            "delete",
        ],
    );
    assert!(err.contains(&format!("blobs/{ETAG}")), "{err}");
    // A server announcing more than it sends.
    let hub = StandIn::start(Served {
        announced: full as u64 + 10,
        ..Served::file(bytes)
    });
    let home = tempfile::tempdir().unwrap();
    let o = weights_only(&mut cmd(&hub.url, home.path()), REPO);
    assert_failed_with(
        &o,
        &[&format!(
            "is {full} bytes but the server announced {}",
            full + 10
        )],
    );
}
