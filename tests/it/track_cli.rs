//! `davggt infer` with a track head (the dump against the official fixture) and `davggt track`
//! (tracks in photo pixels, the picture, refusals).

use std::path::{Path, PathBuf};

use davggt::io::tensorfile;

use crate::common::{self, davggt};

fn sample(i: usize) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("assets/sample/view_{i}.png"))
        .display()
        .to_string()
}

/// The tiny model and the fixture's track head, as command-line arguments.
fn model_args() -> Option<Vec<String>> {
    let (cfg, weights) = common::tiny()?;
    let t = common::fixtures("vggt-track")?;
    Some(
        [
            "--config".into(),
            cfg.display().to_string(),
            "--weights".into(),
            weights.display().to_string(),
            "--track-config".into(),
            t.join("config.json").display().to_string(),
            "--track-weights".into(),
            t.join("track_head.safetensors").display().to_string(),
            "--device".into(),
            "cpu".into(),
        ]
        .to_vec(),
    )
}

#[test]
fn infer_dumps_the_official_track_outputs_and_taps() {
    let Some(margs) = model_args() else { return };
    let t = common::fixtures("vggt-track").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let dump = dir.path().join("d.safetensors");
    let mut args: Vec<String> = vec!["infer".into(), "--input-tensor".into()];
    args.push(t.join("inputs.safetensors").display().to_string());
    args.extend(["--dump".into(), dump.display().to_string()]);
    args.extend(margs);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = davggt(&refs);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("track head: 24 point(s) over 3 frame(s), 2 iteration(s)"),
        "{stderr}"
    );
    let (got, _) = tensorfile::read(&dump).unwrap();
    let (want, _) = tensorfile::read(&t.join("expected.safetensors")).unwrap();
    let tol = common::json(&t.join("tolerances.json"));
    for (name, w) in &want {
        let g = got
            .get(name)
            .unwrap_or_else(|| panic!("the dump lacks {name}"));
        assert_eq!(g.shape, w.shape, "{name}: shape");
        let tt = &tol["tensors"][name];
        common::assert_close(
            &format!("dump {name}"),
            &g.data,
            &w.data,
            tt["atol"].as_f64().unwrap() as f32,
            tt["rtol"].as_f64().unwrap() as f32,
        );
    }
}

fn track(out: &Path, extra: &[&str]) -> std::process::Output {
    let margs = model_args().unwrap();
    let mut args: Vec<String> = vec!["track".into(), sample(0), sample(1), sample(2)];
    args.extend([
        "--size".into(),
        "224".into(),
        "--out".into(),
        out.display().to_string(),
    ]);
    args.extend(margs);
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    davggt(&refs)
}

#[test]
fn track_writes_tracks_in_photo_pixels_and_a_picture() {
    if model_args().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tracks");
    let queries = [[10.0f64, 20.0], [150.5, 90.25], [223.0, 167.0], [0.0, 0.0]];
    let spec: Vec<String> = queries
        .iter()
        .map(|q| format!("{},{}", q[0], q[1]))
        .collect();
    let o = track(&out, &["--points", &spec.join(";")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = common::json(&out.join("tracks.json"));
    assert_eq!(j["format"], "davggt-tracks/1");
    let frames = j["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    let (pw, ph) = (
        frames[0]["width"].as_u64().unwrap(),
        frames[0]["height"].as_u64().unwrap(),
    );
    let img = image::open(sample(0)).unwrap();
    assert_eq!((pw, ph), (img.width() as u64, img.height() as u64));
    let points = j["points"].as_array().unwrap();
    assert_eq!(points.len(), queries.len());
    for (p, q) in points.iter().zip(&queries) {
        let track = p["track"].as_array().unwrap();
        assert_eq!(track.len(), 3);
        // Frame 0 is the query (through the photo ↔ model map and back, in f32).
        for (k, want) in q.iter().enumerate() {
            let got = track[0][k].as_f64().unwrap();
            assert!((got - want).abs() < 1e-3, "frame 0 {got} vs query {want}");
            assert_eq!(p["query"][k].as_f64().unwrap(), got);
        }
        for v in p["vis"]
            .as_array()
            .unwrap()
            .iter()
            .chain(p["conf"].as_array().unwrap())
        {
            let v = v.as_f64().unwrap();
            assert!(v > 0.0 && v < 1.0);
        }
    }
    let csv = std::fs::read_to_string(out.join("tracks.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "point,frame,file,x,y,vis,conf");
    assert_eq!(lines.len(), 1 + 3 * queries.len());
    let cols: Vec<&str> = lines[2].split(',').collect();
    assert_eq!((cols[0], cols[1]), ("0", "1"));
    assert_eq!(
        cols[3].parse::<f64>().unwrap(),
        points[0]["track"][1][0].as_f64().unwrap()
    );
    // The picture: the three 224-wide model inputs side by side, 4-pixel gaps.
    let pic = image::open(out.join("tracks.png")).unwrap();
    assert_eq!(pic.width(), 3 * 224 + 2 * 4);
    let o = String::from_utf8_lossy(&o.stdout);
    assert!(o.contains("tracked 4 point(s) over 3 frame(s)"), "{o}");
}

#[test]
fn a_grid_is_tracked_too() {
    if model_args().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("g");
    let o = track(&out, &["--grid", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = common::json(&out.join("tracks.json"));
    assert_eq!(j["points"].as_array().unwrap().len(), 9);
}

#[test]
fn bad_points_are_refused_before_the_model_and_nothing_is_written() {
    if model_args().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    for (extra, needle) in [
        (
            vec!["--points", "5000,10"],
            "point 0 (5000, 10) lies outside the first photo",
        ),
        (
            vec!["--points", "10,10;-3,4"],
            "point 1 (-3, 4) lies outside the first photo",
        ),
        (
            vec!["--points", "NaN,4"],
            "point 0 (NaN, 4) is not a finite number",
        ),
        (vec!["--points", ";"], "no points to track"),
        (vec!["--points", "1,x"], "\"x\" is not a number"),
        (vec!["--grid", "0"], "--grid 0: give 1 to 64"),
        (vec![], "give the points to track"),
    ] {
        let t0 = std::time::Instant::now();
        let o = track(&out, &extra);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(needle), "{extra:?}: {e}");
        assert!(
            t0.elapsed().as_secs_f64() < 5.0,
            "{extra:?} was refused late"
        );
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
}

/// `reconstruct --tracks`: the grid of the anchor frame tracked through both chunks adds
/// multi-view points to the COLMAP model (the fixture head's random weights give low
/// probabilities, so the filters are opened); everything else is unchanged.
#[test]
fn reconstruct_with_tracks_adds_track_points_to_the_colmap_model() {
    let Some(margs) = model_args() else { return };
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample");
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &Path, tracks: bool| {
        let mut args: Vec<String> = vec!["reconstruct".into(), samples.display().to_string()];
        args.extend(
            [
                "--size",
                "112",
                "--chunk-size",
                "4",
                "--no-progress",
                "--colmap-binary",
            ]
            .map(String::from),
        );
        args.extend(["--out".into(), out.display().to_string()]);
        // The model's flags, without the track head's unless tracking.
        let keep = if tracks { 8 } else { 4 };
        args.extend(margs[..keep].iter().cloned());
        args.extend(["--device".into(), "cpu".into()]);
        if tracks {
            args.extend(
                [
                    "--tracks",
                    "--track-grid",
                    "4",
                    "--track-min-vis",
                    "0",
                    "--track-min-conf",
                    "0",
                ]
                .map(String::from),
            );
        }
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = davggt(&refs);
        let e = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{e}");
        e
    };
    let plain = dir.path().join("plain");
    let tracked = dir.path().join("tracked");
    run(&plain, false);
    let e = run(&tracked, true);
    let line = e
        .lines()
        .find(|l| l.starts_with("track head:"))
        .unwrap_or_else(|| panic!("{e}"));
    // With the filters open every grid point is seen in every frame of both chunks.
    assert!(line.contains("16 of 16 grid points kept"), "{line}");
    assert!(
        line.contains(&format!("({} observations)", 16 * 8)),
        "{line}"
    );
    let a = crate::common::readers::read_colmap_text(&plain.join("sparse/0"));
    let b = crate::common::readers::read_colmap_text(&tracked.join("sparse/0"));
    assert_eq!(
        b,
        crate::common::readers::read_colmap_bin(&tracked.join("sparse/0"))
    );
    assert_eq!(a.cams, b.cams);
    assert_eq!(
        a.pts[..],
        b.pts[..a.pts.len()],
        "the geometric points are unchanged"
    );
    let added = &b.pts[a.pts.len()..];
    // Grid points on confident anchor pixels (the export's selection) became points.
    assert!(
        !added.is_empty() && added.len() <= 16,
        "{} added",
        added.len()
    );
    for p in added {
        assert!(p.track.len() >= 2);
        let imgs: std::collections::HashSet<u32> = p.track.iter().map(|t| t.0).collect();
        assert_eq!(imgs.len(), p.track.len(), "one observation per image");
        for &(img, idx) in &p.track {
            assert_eq!(b.imgs[img as usize - 1].pts[idx as usize].2, p.id as i64);
        }
    }
    // The PLY and the other files are the same bytes.
    for f in ["points.ply", "cameras.json"] {
        assert_eq!(
            std::fs::read(plain.join(f)).unwrap(),
            std::fs::read(tracked.join(f)).unwrap(),
            "{f}"
        );
    }
    // The head's options need --tracks.
    let o = davggt(&[
        "reconstruct",
        samples.to_str().unwrap(),
        "--random-weights",
        "--track-iters",
        "2",
        "--out",
        dir.path().join("never").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("apply with --tracks"));
}
