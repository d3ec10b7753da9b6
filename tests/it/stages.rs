//! The staged route (`davggt plan`, `run-chunk`, `merge`) on the tiny fixture model over the
//! sample photos: the same bytes as `reconstruct`, whatever the chunks' order, and every refusal
//! naming what it refuses.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

use crate::common::{davggt, json, tiny, tree};

pub(crate) fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample")
}

/// 8 frames in chunks of 2: K = 4 chunks, three of them run apart from the plan.
pub(crate) const SETTINGS: [&str; 8] = [
    "--size",
    "56",
    "--device",
    "cpu",
    "--chunk-size",
    "2",
    "--seed",
    "7",
];

/// `--config` and `--weights` of the tiny model, or `None` (a loud skip) without fixtures.
pub(crate) fn model() -> Option<Vec<String>> {
    let (cfg, w) = tiny()?;
    Some(vec![
        "--config".into(),
        cfg.display().to_string(),
        "--weights".into(),
        w.display().to_string(),
    ])
}

fn run(args: &[&str], model: &[String], extra: &[&str]) -> Output {
    let mut all: Vec<&str> = args.to_vec();
    all.extend(model.iter().map(String::as_str));
    all.extend_from_slice(extra);
    davggt(&all)
}

pub(crate) fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "davggt failed: {err}");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The failure's stderr; panics if the command succeeded.
fn refused(o: &Output) -> String {
    assert!(
        !o.status.success(),
        "davggt should have refused: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn plan(images: &Path, work: &Path, model: &[String], extra: &[&str]) -> Output {
    let (i, w) = (images.display().to_string(), work.display().to_string());
    run(
        &[
            &["plan", &i, "--work", &w, "--no-progress"],
            &SETTINGS[..],
            extra,
        ]
        .concat(),
        model,
        &[],
    )
}

fn run_chunks(work: &Path, model: &[String], which: &[&str]) -> Output {
    let w = work.display().to_string();
    run(
        &[&["run-chunk", &w][..], which].concat(),
        model,
        &["--device", "cpu"],
    )
}

fn merge(work: &Path, out: &Path) -> Output {
    davggt(&[
        "merge",
        &work.display().to_string(),
        "--out",
        &out.display().to_string(),
        "--no-progress",
    ])
}

/// A chunk result's tensors (name → dtype, shape, bytes), its record (which holds seconds) left
/// out.
fn predictions_of(bytes: &[u8]) -> Vec<(String, String, Vec<usize>, Vec<u8>)> {
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let mut v: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| {
            (
                n,
                format!("{:?}", t.dtype()),
                t.shape().to_vec(),
                t.data().to_vec(),
            )
        })
        .collect();
    v.sort();
    assert!(
        v.len() >= 4,
        "a chunk result holds cameras, depth and confidence"
    );
    v
}

fn predictions(p: &Path) -> Vec<(String, String, Vec<usize>, Vec<u8>)> {
    predictions_of(&std::fs::read(p).unwrap())
}

/// The summary without its wall-clock figures.
fn timeless(mut v: Value) -> Value {
    let o = v.as_object_mut().unwrap();
    o.remove("seconds");
    o.remove("total_seconds");
    v
}

/// Every file of two results directories equal byte for byte, `summary.json` but for its
/// seconds.
pub(crate) fn assert_same_results(a: &Path, b: &Path) {
    let (ta, tb) = (tree(a), tree(b));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    let summary = Path::new("summary.json");
    for (k, v) in &ta {
        if k != summary {
            assert!(v == &tb[k], "{} differs", k.display());
        }
    }
    assert_eq!(
        timeless(json(&a.join(summary))),
        timeless(json(&b.join(summary)))
    );
}

#[test]
fn staged_route_gives_reconstructs_bytes_in_any_order_and_at_once() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let direct = t.join("direct");
    let d = direct.display().to_string();
    let s = samples().display().to_string();
    ok(&run(
        &[
            &["reconstruct", &s, "--out", &d, "--no-progress"],
            &SETTINGS[..],
        ]
        .concat(),
        &m,
        &[],
    ));
    assert_eq!(json(&direct.join("summary.json"))["chunk_count"], 4);

    // Chunks in reverse order, one job each.
    let (w1, w2) = (t.join("w1"), t.join("w2"));
    let out = ok(&plan(&samples(), &w1, &m, &[]));
    assert!(out.contains("4 chunk(s)"), "{out}");
    let planned = json(&w1.join("plan.json"));
    assert_eq!(planned["format"], "davggt-work/1");
    assert_eq!(planned["provenance"]["inputs"].as_array().unwrap().len(), 8);
    assert!(
        w1.join("chunks/0.safetensors").is_file(),
        "the plan runs chunk 0"
    );
    for k in ["3", "2", "1"] {
        ok(&run_chunks(&w1, &m, &["--chunk", k]));
    }
    let staged = t.join("staged");
    ok(&merge(&w1, &staged));
    assert_same_results(&direct, &staged);

    // Every chunk at once, chunk 2 twice over: the same predictions, byte for byte.
    ok(&plan(&samples(), &w2, &m, &[]));
    let w = w2.display().to_string();
    let jobs: Vec<_> = ["1", "2", "3", "2"]
        .iter()
        .map(|k| {
            crate::common::davggt_cmd()
                .args(["run-chunk", &w, "--chunk", k, "--device", "cpu"])
                .args(&m)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for j in jobs {
        ok(&j.wait_with_output().unwrap());
    }
    let again = ok(&run_chunks(&w2, &m, &["--chunks", "1-3"]));
    assert_eq!(again.matches("already done").count(), 3, "{again}");
    let left: Vec<_> = std::fs::read_dir(w2.join("chunks"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| !n.ends_with(".safetensors"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    assert_eq!(json(&w2.join("plan.json"))["plan_id"], planned["plan_id"]);
    for k in 0..4 {
        let f = format!("chunks/{k}.safetensors");
        assert!(
            predictions(&w1.join(&f)) == predictions(&w2.join(&f)),
            "chunk {k}'s predictions depend on the order the chunks ran in"
        );
    }
}

#[test]
fn run_chunk_and_plan_twice_are_no_ops() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let w = tmp.path().join("w");
    ok(&plan(&samples(), &w, &m, &[]));
    let plan_ino = std::fs::metadata(w.join("plan.json")).unwrap().ino();
    let again = ok(&plan(&samples(), &w, &m, &[]));
    assert!(again.contains("already holds this plan"), "{again}");
    assert_eq!(
        std::fs::metadata(w.join("plan.json")).unwrap().ino(),
        plan_ino
    );

    ok(&run_chunks(&w, &m, &["--chunk", "2"]));
    let file = w.join("chunks/2.safetensors");
    let (ino, bytes) = (
        std::fs::metadata(&file).unwrap().ino(),
        std::fs::read(&file).unwrap(),
    );
    let second = ok(&run_chunks(&w, &m, &["--chunk", "2"]));
    assert!(second.contains("chunk 2: already done"), "{second}");
    // Not written again: an atomic rewrite would be a new inode.
    assert_eq!(std::fs::metadata(&file).unwrap().ino(), ino);
    // `--force` runs it again, to the same bytes.
    let forced = ok(&run_chunks(&w, &m, &["--chunk", "2", "--force"]));
    assert!(!forced.contains("already done"), "{forced}");
    assert_ne!(std::fs::metadata(&file).unwrap().ino(), ino);
    assert!(
        std::fs::read(&file).unwrap() != bytes,
        "its record (seconds) is new"
    );
    assert!(predictions(&file) == predictions_of(&bytes));

    let e = refused(&run_chunks(&w, &m, &["--chunk", "4"]));
    assert!(e.contains("no chunk 4") && e.contains("0..3"), "{e}");
}

#[test]
fn merge_names_missing_and_stale_chunks_and_writes_nothing() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let w = tmp.path().join("w");
    let out = tmp.path().join("out");
    ok(&plan(&samples(), &w, &m, &[]));
    ok(&run_chunks(&w, &m, &["--chunks", "1,3"]));
    let e = refused(&merge(&w, &out));
    assert!(e.contains("chunk 2 is missing"), "{e}");
    assert!(!e.contains("chunk 1 ") && !e.contains("chunk 3 "), "{e}");
    assert!(!out.exists());
    let beside: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(beside, ["w"], "the refused merge left {beside:?}");

    // Planned again under another seed: every earlier result is another plan's.
    ok(&plan(&samples(), &w, &m, &["--iters", "0", "--force"]));
    let stale = std::fs::read(w.join("chunks/1.safetensors")).unwrap();
    let e = refused(&merge(&w, &out));
    for k in ["chunk 1 is stale", "chunk 2 is missing", "chunk 3 is stale"] {
        assert!(e.contains(k), "{k}: {e}");
    }
    assert!(!out.exists());
    // A stale chunk is not "done": run-chunk replaces it.
    let o = ok(&run_chunks(&w, &m, &["--chunks", "1-3"]));
    assert!(!o.contains("already done"), "{o}");
    assert!(std::fs::read(w.join("chunks/1.safetensors")).unwrap() != stale);
    ok(&merge(&w, &out));
    assert!(out.join("cameras.json").is_file());
}

#[test]
fn changed_inputs_or_model_are_refused_by_name() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let photos = tmp.path().join("photos");
    std::fs::create_dir(&photos).unwrap();
    for e in std::fs::read_dir(samples()).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, photos.join(p.file_name().unwrap())).unwrap();
    }
    let w = tmp.path().join("w");
    ok(&plan(&photos, &w, &m, &[]));
    ok(&run_chunks(&w, &m, &["--chunks", "1-3"]));

    // Another model: the weights and the description are both checked.
    let e = refused(&run(
        &[
            "run-chunk",
            &w.display().to_string(),
            "--chunk",
            "1",
            "--force",
        ],
        &m[..2],
        &["--random-weights", "--device", "cpu"],
    ));
    assert!(e.contains("the weights differ"), "{e}");
    assert!(e.contains(&m[3]), "the plan's weights are named: {e}");

    // One photo of chunk 1 (not the anchor) changed, its size kept.
    let planned = json(&w.join("plan.json"));
    let frame = planned["layout"]["chunks"][1][1].as_u64().unwrap() as usize;
    let input = planned["provenance"]["inputs"][frame]["absolute"]
        .as_str()
        .unwrap()
        .to_string();
    let mut bytes = std::fs::read(&input).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&input, &bytes).unwrap();
    let e = refused(&run_chunks(&w, &m, &["--chunk", "1", "--force"]));
    assert!(
        e.contains(&input) && e.contains("changed since the plan"),
        "{e}"
    );
    let out = tmp.path().join("out");
    let e = refused(&merge(&w, &out));
    assert!(
        e.contains(&input) && e.contains("changed since the plan"),
        "{e}"
    );
    assert!(!out.exists());
}

#[test]
fn work_of_another_format_is_refused() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let w = tmp.path().join("w");
    ok(&plan(&samples(), &w, &m, &[]));
    let p = w.join("plan.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, text.replace("\"davggt-work/1\"", "\"davggt-work/0\"")).unwrap();
    let e = refused(&run_chunks(&w, &m, &["--chunk", "1"]));
    assert!(
        e.contains("\"davggt-work/0\"") && e.contains("\"davggt-work/1\""),
        "{e}"
    );
    let out = tmp.path().join("out");
    let e = refused(&merge(&w, &out));
    assert!(e.contains("\"davggt-work/0\""), "{e}");
    assert!(!out.exists());
    // A plan over it must be asked for.
    let e = refused(&plan(&samples(), &w, &m, &[]));
    assert!(e.contains("--force"), "{e}");
    ok(&plan(&samples(), &w, &m, &["--force"]));
    assert_eq!(json(&p)["format"], "davggt-work/1");

    let e = refused(&merge(&tmp.path().join("nowhere"), &out));
    assert!(
        e.contains("holds no plan") && e.contains("davggt plan"),
        "{e}"
    );
}
