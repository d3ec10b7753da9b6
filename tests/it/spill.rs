//! `--host-memory`: runs forced to spill their merged frames (and tokens) to disk give the bytes
//! of the in-memory runs, leave no spill file behind however they end, and a budget below one
//! chunk's working set is refused up front; the streaming percentile equals the sorting one bit
//! for bit; the frame store reads back bit for bit.

use std::path::Path;
use std::process::Output;

use davggt::io::export::order_stats::streaming_percentile;
use davggt::io::export::points::percentile;
use davggt::pipeline::FrameStore;
use davggt::scene::{Camera, FramePrediction, FrameRead, Intrinsics};
use rand::{RngExt, SeedableRng};
use serde_json::Value;

use crate::common::{davggt, davggt_cmd, json, listing, tree};
use crate::stages::{SETTINGS, model, ok, samples};

fn streamed(values: &[f32], p: f64) -> Option<f32> {
    streaming_percentile(
        &mut |feed| {
            values.iter().for_each(|&x| feed(x));
            Ok(())
        },
        p,
    )
    .unwrap()
}

fn assert_same_percentile(values: &[f32], p: f64) {
    let sorted = percentile(&mut values.to_vec(), p);
    let s = streamed(values, p);
    assert_eq!(
        sorted.map(f32::to_bits),
        s.map(f32::to_bits),
        "p = {p} over {} values: sorting gives {sorted:?}, streaming {s:?}",
        values.len()
    );
}

/// Values of every kind the sort orders: ties, negatives, signed zeros, infinities, NaNs of
/// both signs, subnormals, and values whose keys share their top 16 bits but not the rest.
fn hostile_values(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let specials = [
        0.0,
        -0.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
        f32::MIN_POSITIVE / 4.0,
        1.0,
        -1.0,
        1.0 + f32::EPSILON,
    ];
    (0..n)
        .map(|_| match rng.random_range(0..4) {
            0 => specials[rng.random_range(0..specials.len())],
            // Few distinct values: many ties.
            1 => rng.random_range(-3i32..4) as f32 * 0.5,
            // Neighbours in one high bin.
            2 => f32::from_bits(0x3f80_0000 + rng.random_range(0..64)),
            _ => f32::from_bits(rng.random()),
        })
        .collect()
}

#[test]
fn streaming_percentile_equals_the_sorting_one_bit_for_bit() {
    assert_eq!(streamed(&[], 50.0), None);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (k, n) in [1usize, 2, 3, 4, 7, 10, 101, 1000, 4097]
        .into_iter()
        .enumerate()
    {
        let values = hostile_values(n, k as u64);
        let finite: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
        // Confidences as the export sees them: finite and positive, with ties.
        let conf: Vec<f32> = (0..n)
            .map(|_| 1.0 + (rng.random_range(0..50) as f32).exp2() / 7.0)
            .collect();
        let mut ps = vec![0.0, 100.0, 50.0, 25.0, 33.3, 99.9, 0.1, -5.0, 250.0];
        ps.extend((0..8).map(|_| rng.random_range(0.0..100.0)));
        for &p in &ps {
            assert_same_percentile(&values, p);
            assert_same_percentile(&finite, p);
            assert_same_percentile(&conf, p);
        }
    }
}

fn frame(seed: u64, with_points: bool) -> FramePrediction {
    let (w, h) = (5, 3);
    let v = hostile_values(w * h * 5, seed);
    FramePrediction {
        width: w,
        height: h,
        camera: Camera {
            extrinsic: [
                [1.0, 0.0, 0.0, 0.1 + seed as f64],
                [0.0, 1.0, 0.0, -0.2],
                [0.0, 0.0, 1.0, 1.0 / 3.0],
            ],
            intrinsics: Intrinsics {
                fx: 7.5,
                fy: 7.25,
                cx: 2.0,
                cy: 1.5,
            },
        },
        depth: v[..15].to_vec(),
        depth_conf: v[15..30].to_vec(),
        world_points: with_points.then(|| {
            v[30..75]
                .chunks_exact(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect()
        }),
        world_points_conf: with_points.then(|| v[..15].iter().map(|x| x * 2.0).collect()),
    }
}

/// Two frames equal bit for bit (NaNs included).
fn same_bits(a: &FramePrediction, b: &FramePrediction) -> bool {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let pts = |p: &Option<Vec<[f32; 3]>>| p.as_ref().map(|v| bits(v.as_flattened()));
    (a.width, a.height) == (b.width, b.height)
        && a.camera == b.camera
        && bits(&a.depth) == bits(&b.depth)
        && bits(&a.depth_conf) == bits(&b.depth_conf)
        && pts(&a.world_points) == pts(&b.world_points)
        && a.world_points_conf.as_deref().map(bits) == b.world_points_conf.as_deref().map(bits)
}

#[test]
fn frame_store_spills_past_its_budget_and_reads_back_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let frames: Vec<FramePrediction> = (0..5).map(|i| frame(i, i % 2 == 0)).collect();
    // Room for the first frame only (it has points: 24 bytes a pixel).
    let mut store = FrameStore::new(5, 15 * 24, Some(dir.path().to_path_buf()));
    for (i, f) in frames.iter().enumerate().rev() {
        assert!(!store.contains(i));
        store.put(i, f.clone()).unwrap();
    }
    let e = store.put(2, frames[2].clone()).unwrap_err();
    assert!(
        format!("{e:#}").contains("frame 2 was stored twice"),
        "{e:#}"
    );
    let stats = store.stats();
    assert_eq!((stats.frames, stats.frames_spilled), (5, 4), "{stats:?}");
    for (i, f) in frames.iter().enumerate() {
        let back = store.read_frame(i).unwrap();
        assert!(same_bits(&back, f), "frame {i} came back changed");
    }
    assert!(store.read_frame(5).is_err());
    // The spill file is anonymous: nothing in its folder, even while it is open.
    assert!(listing(dir.path()).is_empty(), "{:?}", listing(dir.path()));
}

/// `--host-memory 1` is refused, naming the least budget that works; returns it.
fn least_budget(o: &Output) -> u64 {
    assert!(!o.status.success(), "a 1-byte budget should be refused");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--host-memory") && err.contains("working set"),
        "{err}"
    );
    let at = err
        .find("allow at least ")
        .expect("the least budget is named")
        + 15;
    err[at..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|_| panic!("{err}"))
}

fn reconstruct(out: &Path, m: &[String], extra: &[&str]) -> Output {
    let (s, o) = (samples().display().to_string(), out.display().to_string());
    let mut args = vec!["reconstruct", &s, "--out", &o, "--no-progress"];
    args.extend_from_slice(&SETTINGS);
    args.extend(m.iter().map(String::as_str));
    args.extend_from_slice(extra);
    davggt(&args)
}

/// Exports equal byte for byte and `summary.json` equal but for times and where the frames and
/// tokens were kept.
fn assert_same_exports(a: &Path, b: &Path) {
    let (ta, tb) = (tree(a), tree(b));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    let summary = Path::new("summary.json");
    for (k, v) in &ta {
        if k != summary {
            assert!(v == &tb[k], "{} differs", k.display());
        }
    }
    let strip = |mut v: Value| {
        let o = v.as_object_mut().unwrap();
        for k in ["seconds", "total_seconds", "frame_store", "token_cache"] {
            o.remove(k);
        }
        v
    };
    assert_eq!(strip(json(&a.join(summary))), strip(json(&b.join(summary))));
}

#[test]
fn spilled_runs_give_the_in_memory_bytes_and_leave_nothing_behind() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    // Every results folder at the same depth: transforms.json names the photos relative to it.
    let memory = t.join("memory/out");
    ok(&reconstruct(&memory, &m, &["--colmap-binary"]));
    let kept = json(&memory.join("summary.json"));
    assert_eq!(kept["frame_store"]["frames_spilled"], 0, "{kept}");

    // Refused before the model runs, nothing written.
    let refused = t.join("refused");
    let least = least_budget(&reconstruct(&refused, &m, &["--host-memory", "1"]));
    assert!(!refused.exists());

    // The least budget holds one chunk and nothing more: every frame and token spills.
    let spill_parent = t.join("spilled-here");
    std::fs::create_dir(&spill_parent).unwrap();
    let spilled = spill_parent.join("out");
    let budget = least.to_string();
    ok(&reconstruct(
        &spilled,
        &m,
        &["--colmap-binary", "--host-memory", &budget],
    ));
    let s = json(&spilled.join("summary.json"));
    assert_eq!(s["frame_store"]["frames_spilled"], 8, "{s}");
    assert_eq!(s["token_cache"]["frames_spilled"], 8, "{s}");
    assert_same_exports(&memory, &spilled);
    assert_eq!(listing(&spill_parent), ["out"], "left beside the results");

    // The staged route, its merge spilling into the work folder.
    let work = t.join("work");
    let (smp, w) = (samples().display().to_string(), work.display().to_string());
    let mut plan = vec!["plan", &smp, "--work", &w, "--no-progress"];
    plan.extend_from_slice(&SETTINGS);
    plan.extend(m.iter().map(String::as_str));
    ok(&davggt(&plan));
    let mut chunks = vec!["run-chunk", &w, "--chunks", "1-3", "--device", "cpu"];
    chunks.extend(m.iter().map(String::as_str));
    ok(&davggt(&chunks));
    let before = listing(&work);
    let merge = |out: &Path, budget: &str| {
        let o = out.display().to_string();
        davggt(&[
            "merge",
            &w,
            "--out",
            &o,
            "--no-progress",
            "--colmap-binary",
            "--host-memory",
            budget,
        ])
    };
    let staged = t.join("staged/out");
    let least_merge = least_budget(&merge(&staged, "1"));
    assert!(!staged.exists());
    ok(&merge(&staged, &least_merge.to_string()));
    assert_eq!(
        json(&staged.join("summary.json"))["frame_store"]["frames_spilled"],
        8
    );
    assert_same_exports(&memory, &staged);
    assert_eq!(
        listing(&work),
        before,
        "the merge left files in the work folder"
    );
}

#[test]
fn a_failed_or_killed_spilling_run_leaves_no_spill_file() {
    let Some(m) = model() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let parent = tmp.path().join("p");
    std::fs::create_dir(&parent).unwrap();
    let out = parent.join("out");
    let least = least_budget(&reconstruct(&out, &m, &["--host-memory", "1"]));

    // A live run holding the output's lock makes the export fail, after every frame spilled.
    let lock = parent.join(".out.lock");
    std::fs::write(&lock, std::process::id().to_string()).unwrap();
    let o = reconstruct(&out, &m, &["--host-memory", &least.to_string()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another davggt run"), "{err}");
    assert_eq!(listing(&parent), [".out.lock"]);
    std::fs::remove_file(&lock).unwrap();

    // Killed while exporting: the spill file was open in the results' folder, and is gone.
    let (s, od) = (samples().display().to_string(), out.display().to_string());
    let mut child = davggt_cmd()
        .args(["reconstruct", &s, "--out", &od, "--no-progress"])
        .args(SETTINGS)
        .args(&m)
        .args(["--host-memory", &least.to_string()])
        .env("DAVGGT_TEST_EXPORT_PAUSE_MS", "20000")
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        let n = std::io::BufRead::read_line(&mut stderr, &mut line).unwrap();
        assert!(n > 0, "the run ended before its export paused");
        if line.contains("test hook: export paused") {
            break;
        }
    }
    let open_spills: Vec<String> = std::fs::read_dir(format!("/proc/{}/fd", child.id()))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .map(|p| p.display().to_string())
        .filter(|p| p.starts_with(&parent.display().to_string()) && p.ends_with("(deleted)"))
        .collect();
    assert!(
        !open_spills.is_empty(),
        "no unlinked spill file open in {}",
        parent.display()
    );
    child.kill().unwrap();
    child.wait().unwrap();
    // What an interrupted export leaves (its staging folder and lock, reclaimed by the next
    // run), and no spill file.
    for name in listing(&parent) {
        assert!(
            name.starts_with(".out.partial-") || name == ".out.lock",
            "{name} left in {}",
            parent.display()
        );
    }
}

/// The scene of the COLMAP tests with its frames in a store that spilled every one.
fn spilled_scene(
    dir: &Path,
) -> (
    davggt::scene::Reconstruction,
    davggt::pipeline::StoredReconstruction,
) {
    let recon = crate::colmap_tracks::plane_scene();
    let mut store = FrameStore::new(recon.frames.len(), 0, Some(dir.to_path_buf()));
    for (i, f) in recon.frames.iter().enumerate() {
        store.put(i, f.clone()).unwrap();
    }
    assert_eq!(store.stats().frames_spilled, recon.frames.len());
    let stored = recon.clone().with_frames(store);
    (recon, stored)
}

#[test]
fn exports_of_spilled_frames_equal_the_whole_scene_writers() {
    use davggt::io::export::{self, ColmapTracks, ExportOptions, PointSelection, colmap};
    let tmp = tempfile::tempdir().unwrap();
    let (recon, stored) = spilled_scene(tmp.path());
    for tracks in [
        ColmapTracks::Geometric,
        ColmapTracks::SourceFrame,
        ColmapTracks::Omitted,
    ] {
        for max_points in [None, Some(37)] {
            let opts = ExportOptions {
                colmap_binary: true,
                colmap_tracks: tracks,
                max_points,
                seed: 5,
                ..Default::default()
            };
            let (a, b) = (tmp.path().join("a/out"), tmp.path().join("b/out"));
            let wa = export::export_all(&recon, &a, &opts).unwrap();
            let wb = export::export_all(&stored, &b, &opts).unwrap();
            assert_eq!(
                (wa.points, wa.conf_threshold),
                (wb.points, wb.conf_threshold)
            );
            match max_points {
                Some(cap) => assert_eq!(wa.points, cap, "the cap must bite"),
                None => assert!(wa.points > 37, "the cap must bite"),
            }
            assert!(
                tree(&a) == tree(&b),
                "{tracks:?}, cap {max_points:?}: files differ"
            );

            // Against the model built whole, from every point at once.
            let sel = PointSelection {
                source: opts.point_source,
                filter: opts.conf_filter,
                min_depth: opts.min_depth,
                max_points,
                seed: 5,
            };
            let pc = export::select_points(&recon, &sel).unwrap();
            let model = colmap::build_model(&recon, &pc, &sel, tracks).unwrap();
            let files: [(&str, Vec<u8>); 6] = [
                ("cameras.txt", colmap::cameras_txt(&model).into_bytes()),
                ("images.txt", colmap::images_txt(&model).into_bytes()),
                ("points3D.txt", colmap::points3d_txt(&model).into_bytes()),
                ("cameras.bin", colmap::cameras_bin(&model)),
                ("images.bin", colmap::images_bin(&model)),
                ("points3D.bin", colmap::points3d_bin(&model)),
            ];
            for (name, bytes) in files {
                let written = std::fs::read(b.join("sparse/0").join(name)).unwrap();
                assert!(
                    written == bytes,
                    "{tracks:?}, cap {max_points:?}: {name} differs"
                );
            }
            let ply = export::ply::ply_bytes(
                &pc,
                &format!(
                    "davggt points; world: {}; units: {}",
                    recon.world_frame.describe(),
                    recon.units
                ),
            );
            assert!(
                std::fs::read(b.join("points.ply")).unwrap() == ply,
                "points.ply differs"
            );
            let depth = export::glb::default_frustum_depth(&recon, &pc);
            let glb = export::glb::glb_bytes(&recon, &pc, depth).unwrap();
            assert!(
                std::fs::read(b.join("scene.glb")).unwrap() == glb,
                "scene.glb differs"
            );
            std::fs::remove_dir_all(tmp.path().join("a")).unwrap();
            std::fs::remove_dir_all(tmp.path().join("b")).unwrap();
        }
    }
}
