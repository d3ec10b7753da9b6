//! Results out: `cameras.json`, `points.ply`, `scene.glb`, COLMAP `sparse/0`, `transforms.json`,
//! and per-frame depth and confidence maps, from a [`Reconstruction`] of host arrays.
//!
//! [`export_all`] writes the whole results directory or nothing: every file goes (atomically)
//! into a hidden staging directory beside `out_dir`, which is renamed into place at the end.
//!
//! Pixel conventions (details in [`crate::geometry::camera`]): VGGT's intrinsics and the depth maps
//! use integer pixel indices as pixel centres; COLMAP and nerfstudio put centres at index + 0.5, and
//! their intrinsics are shifted accordingly. Everything projects back onto the original photo
//! through each frame's [`FrameWindow`].

pub mod colmap;
pub mod glb;
pub mod maps;
pub mod nerfstudio;
pub mod order_stats;
pub mod ply;
pub mod points;
pub mod tracks;

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use crate::geometry::camera;
use crate::io::atomic;

pub use colmap::ColmapTracks;
pub use points::{
    ConfFilter, PointCloud, PointPlan, PointSelection, PointSource, plan_points, select_points,
};

use crate::scene::{FrameRead, Reconstruction};

/// What to write, and how points are chosen.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub cameras_json: bool,
    pub ply: bool,
    pub glb: bool,
    /// `sparse/0/*.txt`.
    pub colmap_text: bool,
    /// `sparse/0/*.bin` (COLMAP reads `.bin` first when both exist; they hold the same model).
    pub colmap_binary: bool,
    /// What the COLMAP images observe: multi-view tracks, each point's own frame, or nothing.
    pub colmap_tracks: ColmapTracks,
    pub transforms_json: bool,
    /// `depth/NNNN.{png,npy}`.
    pub depth_maps: bool,
    /// `conf/NNNN.{png,npy}` (depth confidence).
    pub conf_maps: bool,
    pub point_source: PointSource,
    pub conf_filter: ConfFilter,
    pub min_depth: Option<f32>,
    pub max_points: Option<usize>,
    pub seed: u64,
    /// Frustum depth in `scene.glb`, world units; `None`: 5% of the scene's extent.
    pub frustum_depth: Option<f64>,
    /// Replace an existing non-empty `out_dir`.
    pub overwrite: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            cameras_json: true,
            ply: true,
            glb: true,
            colmap_text: true,
            colmap_binary: false,
            colmap_tracks: ColmapTracks::Geometric,
            transforms_json: true,
            depth_maps: true,
            conf_maps: true,
            point_source: PointSource::DepthUnprojection,
            // VGGT's demo default keeps the upper half by confidence.
            conf_filter: ConfFilter::Percentile(50.0),
            min_depth: Some(1e-8),
            max_points: None,
            seed: 0,
            frustum_depth: None,
            overwrite: false,
        }
    }
}

/// What [`export_all`] wrote.
#[derive(Clone, Debug)]
pub struct ExportSummary {
    pub out_dir: PathBuf,
    /// Paths relative to `out_dir`, in writing order.
    pub files: Vec<PathBuf>,
    pub frames: usize,
    pub points: usize,
    /// The confidence threshold applied to the points (a percentile resolved to a value).
    pub conf_threshold: Option<f32>,
    /// Staging folders an interrupted (killed) earlier run left beside `out_dir`, removed.
    pub reclaimed: Vec<String>,
    /// What the user should know about the files (e.g. a name one format had to change).
    pub notes: Vec<String>,
}

/// Mean, median and percentiles of the finite values; `null` when there are none (JSON has no NaN).
pub fn conf_summary(values: &[f32]) -> Value {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return Value::Null;
    }
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
    let mut pct = |p: f64| points::percentile(&mut v, p).map(|x| x as f64);
    json!({
        "count": values.len(),
        "finite": values.iter().filter(|x| x.is_finite()).count(),
        "mean": mean,
        "min": pct(0.0), "p5": pct(5.0), "p25": pct(25.0), "median": pct(50.0),
        "p75": pct(75.0), "p95": pct(95.0), "max": pct(100.0),
    })
}

fn map_name(i: usize) -> String {
    format!("{i:04}")
}

/// A rectangle `[x0, y0, x1, y1]` with its corners named.
fn rect_json(r: [f64; 4]) -> Value {
    json!({"x0": r[0], "y0": r[1], "x1": r[2], "y1": r[3]})
}

/// `cameras.json`: every frame's cameras and windows, with the conventions spelled out.
pub fn cameras_json<F: FrameRead>(
    recon: &Reconstruction<F>,
    depth_scales: &[f64],
    conf_scales: &[f64],
) -> Result<Value> {
    let n = recon.frames.frame_count();
    let mut frames = Vec::with_capacity(n);
    for (i, p) in recon.photos.iter().enumerate().take(n) {
        let f = recon.frames.read_frame(i)?;
        let k = f.camera.intrinsics;
        let ko = p.window.intrinsics_to_original(&k);
        let e = &f.camera.extrinsic;
        let r = camera::rotation(e);
        frames.push(json!({
            "index": i,
            "source": p.source,
            "original_size": {"width": p.original_size.0, "height": p.original_size.1},
            "model_size": {"width": f.width, "height": f.height},
            "window": p.window,
            "content_rect_model": rect_json(p.window.content_rect_model(p.original_size)),
            "extrinsic": e,
            "camera_to_world": camera::to_homogeneous(&camera::camera_to_world(e)),
            "quaternion_wxyz": camera::rotation_to_quat_wxyz(r),
            "camera_center": f.camera.center().to_array(),
            "intrinsic_model": k.to_matrix(),
            "intrinsic_original": ko.to_matrix(),
            "depth_conf": conf_summary(&f.depth_conf),
            "files": {
                "depth_npy": depth_scales.get(i).map(|_| format!("depth/{}.npy", map_name(i))),
                "depth_png": depth_scales.get(i).map(|_| format!("depth/{}.png", map_name(i))),
                "conf_npy": conf_scales.get(i).map(|_| format!("conf/{}.npy", map_name(i))),
                "conf_png": conf_scales.get(i).map(|_| format!("conf/{}.png", map_name(i))),
            },
            "depth_png_scale": depth_scales.get(i),
            "conf_png_scale": conf_scales.get(i),
        }));
    }
    Ok(json!({
        "generator": "davggt",
        "world_frame": recon.world_frame.describe(),
        "units": recon.units,
        "conventions": {
            "extrinsic": "camera-from-world [R|t], OpenCV camera axes (x right, y down, z forward): x_cam = R x_world + t",
            "camera_to_world": "inverse of the extrinsic, [R^T | -R^T t; 0 0 0 1], OpenCV camera axes",
            "quaternion_wxyz": "Hamilton unit quaternion of R (camera-from-world), w first, w >= 0 (COLMAP)",
            "pixels": "intrinsic_model and intrinsic_original use integer pixel indices as pixel centres (VGGT's unprojection); COLMAP and transforms.json add 0.5 to cx, cy because their pixel centres are at index + 0.5",
            "window": "x_model = scale_x * x_original + offset_x (likewise y), continuous coordinates where pixel i covers [i, i+1)",
            "intrinsic_original": "intrinsic_model composed with the inverse window: fx / scale_x, (cx + 0.5 - offset_x) / scale_x - 0.5",
            "maps": "depth/NNNN and conf/NNNN (each frame's `files` names those written; null: not written) are at the model size, row-major [height, width]; .npy float32; .png 16-bit grey with value = round(x * scale), so x = value / depth_png_scale (or conf_png_scale), 0 also meaning invalid; pixels on padding (outside content_rect_model, where the photo does not reach) are 0 in both",
            "sizes": "original_size and model_size are {width, height} in pixels; content_rect_model is the photo's extent in model pixels, corners (x0, y0) and (x1, y1), continuous coordinates",
        },
        "frames": frames,
    }))
}

/// Writes a results directory: all requested outputs or none. Refuses an existing non-empty
/// `out_dir` unless `opts.overwrite`; refuses a path that exists and is not a directory. The
/// frames are read one at a time (several passes), so a scene whose frames are on disk is
/// written without holding them all; only COLMAP's geometric tracks, which match every point
/// against the frames around it, read the whole scene into memory.
pub fn export_all<F: FrameRead + 'static>(
    recon: &Reconstruction<F>,
    out_dir: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary> {
    export_all_with(recon, out_dir, opts, &mut |_| Ok(()))
}

/// As [`export_all`], calling `written` with each file's path (relative to the results) once it
/// is staged: for progress, or to cancel (an error stops the export and nothing is written).
pub fn export_all_with<F: FrameRead + 'static>(
    recon: &Reconstruction<F>,
    out_dir: &Path,
    opts: &ExportOptions,
    written: &mut dyn FnMut(&Path) -> Result<()>,
) -> Result<ExportSummary> {
    validate(recon)?;
    if out_dir.exists() && !out_dir.is_dir() {
        bail!("output {} exists and is not a directory", out_dir.display());
    }
    let parent = match out_dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let leaf = out_dir
        .file_name()
        .with_context(|| format!("output {} has no directory name", out_dir.display()))?
        .to_string_lossy()
        .into_owned();
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("creating the parent of {}", out_dir.display()))?;
    // Taking the lock first reclaims what a killed run left (and puts back results it had moved
    // aside), so the checks below see the output as it really is.
    let (_lock, reclaimed) = atomic::OutputLock::acquire(&parent, &leaf)?;
    if out_dir.exists() {
        let non_empty = std::fs::read_dir(out_dir)
            .with_context(|| format!("reading {}", out_dir.display()))?
            .next()
            .is_some();
        if non_empty && !opts.overwrite {
            bail!(
                "output directory {} exists and is not empty (pass overwrite to replace it)",
                out_dir.display()
            );
        }
    }
    let (staging, registered) = atomic::InProgress::create(|| {
        let d = tempfile::Builder::new()
            .prefix(&format!(".{leaf}.partial-"))
            .tempdir_in(&parent)
            .with_context(|| format!("creating a staging directory in {}", parent.display()))?;
        let p = d.path().to_path_buf();
        Ok((d, p))
    })?;

    let summary = write_into_with(recon, staging.path(), opts, written)?;
    commit_dir(staging.path(), out_dir, &parent, &leaf)?;
    drop(registered);
    // The staging path no longer exists; nothing left to clean.
    let _ = staging.keep();
    Ok(ExportSummary {
        out_dir: out_dir.to_path_buf(),
        reclaimed,
        ..summary
    })
}

/// Moves the finished staging directory to `out_dir`, replacing whatever is there.
fn commit_dir(staging: &Path, out_dir: &Path, parent: &Path, leaf: &str) -> Result<()> {
    if !out_dir.exists() {
        return std::fs::rename(staging, out_dir)
            .with_context(|| format!("moving results into {}", out_dir.display()));
    }
    // Set the old directory aside first so a failed rename can put it back.
    let old = tempfile::Builder::new()
        .prefix(&format!(".{leaf}.old-"))
        .tempdir_in(parent)
        .with_context(|| format!("creating a directory in {}", parent.display()))?;
    // Not registered for removal on interruption: until the new results are in place this is
    // the only copy of the old ones (a later run's lock puts it back).
    let old_path = old.path().join(atomic::MOVED_ASIDE);
    std::fs::rename(out_dir, &old_path)
        .with_context(|| format!("moving the old {} aside", out_dir.display()))?;
    if let Err(e) = std::fs::rename(staging, out_dir) {
        let _ = std::fs::rename(&old_path, out_dir);
        return Err(e).with_context(|| format!("moving results into {}", out_dir.display()));
    }
    // The new results are in place: the old ones are now only garbage to remove, even if the
    // run is interrupted here.
    let _registered = atomic::InProgress::new(old.path());
    drop(old);
    Ok(())
}

/// Where each frame's share of a streamed COLMAP model goes.
type FrameShareSink<'a> = dyn FnMut(&colmap::FrameShare) -> Result<()> + 'a;

/// Writes every requested file into `dir` (which the caller discards on error).
pub fn write_into<F: FrameRead + 'static>(
    recon: &Reconstruction<F>,
    dir: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary> {
    validate(recon)?;
    write_into_with(recon, dir, opts, &mut |_| Ok(()))
}

/// [`Reconstruction::validate`] one frame at a time.
fn validate<F: FrameRead>(recon: &Reconstruction<F>) -> Result<()> {
    recon.validate_counts()?;
    for i in 0..recon.frames.frame_count() {
        let f = recon.frames.read_frame(i)?;
        recon.validate_frame(i, &f)?;
    }
    Ok(())
}

/// The scene with every frame in memory: borrowed when it already is.
fn whole_scene<F: FrameRead + 'static>(
    recon: &Reconstruction<F>,
) -> Result<std::borrow::Cow<'_, Reconstruction>> {
    match (recon as &dyn std::any::Any).downcast_ref::<Reconstruction>() {
        Some(r) => Ok(std::borrow::Cow::Borrowed(r)),
        None => Ok(std::borrow::Cow::Owned(recon.to_in_memory()?)),
    }
}

fn write_into_with<F: FrameRead + 'static>(
    recon: &Reconstruction<F>,
    dir: &Path,
    opts: &ExportOptions,
    written: &mut dyn FnMut(&Path) -> Result<()>,
) -> Result<ExportSummary> {
    let mut files = Vec::new();
    let mut notes = Vec::new();
    let mut done = |rel: &str| -> Result<()> {
        written(Path::new(rel))?;
        files.push(PathBuf::from(rel));
        Ok(())
    };
    let put = |done: &mut dyn FnMut(&str) -> Result<()>, rel: &str, bytes: &[u8]| -> Result<()> {
        atomic::write_bytes(&dir.join(rel), bytes)?;
        done(rel)
    };
    let n = recon.frames.frame_count();
    let need_points = opts.ply || opts.glb || opts.colmap_text || opts.colmap_binary;
    let selection = PointSelection {
        source: opts.point_source,
        filter: opts.conf_filter,
        min_depth: opts.min_depth,
        max_points: opts.max_points,
        seed: opts.seed,
    };
    let plan = if need_points {
        Some(points::plan_points(recon, &selection)?)
    } else {
        None
    };

    let mut depth_scales = Vec::new();
    let mut conf_scales = Vec::new();
    let mut cameras = Vec::with_capacity(n);
    for (i, photo) in recon.photos.iter().enumerate().take(n) {
        let f = recon.frames.read_frame(i)?;
        cameras.push((f.camera, f.width, f.height));
        let (w, h) = (f.width, f.height);
        let shape = [h, w];
        if opts.depth_maps {
            let depth = points::zero_padding(&f.depth, w, photo);
            let ds = maps::png16_scale(&depth);
            put(
                &mut done,
                &format!("depth/{}.npy", map_name(i)),
                &maps::npy_f32(&shape, &depth),
            )?;
            put(
                &mut done,
                &format!("depth/{}.png", map_name(i)),
                &maps::png16(w as u32, h as u32, &depth, ds)?,
            )?;
            depth_scales.push(ds);
        }
        if opts.conf_maps {
            let conf = points::zero_padding(&f.depth_conf, w, photo);
            let cs = maps::png16_scale(&conf);
            put(
                &mut done,
                &format!("conf/{}.npy", map_name(i)),
                &maps::npy_f32(&shape, &conf),
            )?;
            put(
                &mut done,
                &format!("conf/{}.png", map_name(i)),
                &maps::png16(w as u32, h as u32, &conf, cs)?,
            )?;
            conf_scales.push(cs);
        }
    }
    // Each frame's points, computed again on every pass that needs them.
    let frame_points = |i: usize| -> Result<PointCloud> {
        let plan = plan.as_ref().expect("planned when points are exported");
        let f = recon.frames.read_frame(i)?;
        Ok(points::frame_points(
            plan,
            &selection,
            i,
            &f,
            &recon.photos[i],
        ))
    };
    if opts.ply {
        let comment = format!(
            "davggt points; world: {}; units: {}",
            recon.world_frame.describe(),
            recon.units
        );
        let count = plan.as_ref().map_or(0, |p| p.len());
        atomic::write_streamed(&dir.join("points.ply"), &mut |file| {
            let mut out = std::io::BufWriter::new(file);
            out.write_all(ply::ply_header(count, &comment).as_bytes())?;
            let mut buf = Vec::new();
            for i in 0..n {
                buf.clear();
                ply::ply_vertices(&frame_points(i)?, &mut buf);
                out.write_all(&buf)?;
            }
            out.flush()?;
            Ok(())
        })
        .context("writing points.ply")?;
        done("points.ply")?;
    }
    if opts.glb {
        let mut extent = glb::PointExtent::default();
        for i in 0..n {
            extent.add(&frame_points(i)?);
        }
        let depth = opts.frustum_depth.unwrap_or_else(|| {
            glb::frustum_depth_for(&extent, cameras.iter().map(|(c, _, _)| c.center()))
        });
        let layout =
            glb::GlbLayout::new(&recon.world_frame, &recon.units, &extent, &cameras, depth)?;
        atomic::write_streamed(&dir.join("scene.glb"), &mut |file| {
            use std::os::unix::fs::FileExt;
            file.write_all_at(&layout.head, 0)?;
            let (mut at_pos, mut at_col) = layout.point_offsets();
            for i in 0..n {
                let (pos, col) = glb::point_bytes(&frame_points(i)?);
                file.write_all_at(&pos, at_pos)?;
                file.write_all_at(&col, at_col)?;
                at_pos += pos.len() as u64;
                at_col += col.len() as u64;
            }
            file.write_all_at(&layout.tail, layout.tail_offset())?;
            Ok(())
        })
        .context("writing scene.glb")?;
        done("scene.glb")?;
    }
    if (opts.colmap_text || opts.colmap_binary) && colmap::streams(recon, opts.colmap_tracks) {
        let plan = plan.as_ref().expect("planned when points are exported");
        let (model, intr) = colmap::frame_model(recon)?;
        let observed = if opts.colmap_tracks == ColmapTracks::Omitted {
            0
        } else {
            plan.len()
        };
        // Frame by frame: its image's 2-D points and its 3-D points, ids counted on.
        let mut each_frame = |write: &mut FrameShareSink| -> Result<()> {
            let mut next_id = 1u64;
            for (i, (image, k)) in model.images.iter().zip(&intr).enumerate() {
                let f = recon.frames.read_frame(i)?;
                let pc = points::frame_points(plan, &selection, i, &f, &recon.photos[i]);
                let (points2d, points) = colmap::frame_observations(
                    image,
                    k,
                    &f,
                    &recon.photos[i],
                    &pc,
                    next_id,
                    opts.colmap_tracks,
                );
                next_id += pc.len() as u64;
                write(&colmap::FrameShare {
                    frame: i,
                    points2d,
                    points,
                })?;
            }
            Ok(())
        };
        let mut stream = |rel: &str,
                          head: &[u8],
                          each_frame: &mut dyn FnMut(&mut FrameShareSink) -> Result<()>,
                          body: &dyn Fn(&colmap::FrameShare, &mut Vec<u8>)|
         -> Result<()> {
            atomic::write_streamed(&dir.join(rel), &mut |file| {
                let mut out = std::io::BufWriter::new(file);
                out.write_all(head)?;
                let mut buf = Vec::new();
                each_frame(&mut |share| {
                    buf.clear();
                    body(share, &mut buf);
                    out.write_all(&buf)?;
                    Ok(())
                })?;
                out.flush()?;
                Ok(())
            })
            .with_context(|| format!("writing {rel}"))?;
            done(rel)
        };
        let no_frames = &mut |_: &mut FrameShareSink| Ok(());
        if opts.colmap_text {
            notes.extend(colmap::text_name_notes(&model));
            let names = colmap::text_names(&model);
            let head = colmap::cameras_txt(&model);
            stream(
                "sparse/0/cameras.txt",
                head.as_bytes(),
                no_frames,
                &|_, _| {},
            )?;
            let head = colmap::images_txt_header(n, observed);
            stream(
                "sparse/0/images.txt",
                head.as_bytes(),
                &mut each_frame,
                &|sh, b| {
                    let mut s = String::new();
                    let i = sh.frame;
                    colmap::image_txt(&model.images[i], &names[i], &sh.points2d, &mut s);
                    b.extend_from_slice(s.as_bytes());
                },
            )?;
            let head = colmap::points3d_txt_header(plan.len(), observed);
            stream(
                "sparse/0/points3D.txt",
                head.as_bytes(),
                &mut each_frame,
                &|sh, b| {
                    let mut s = String::new();
                    sh.points.iter().for_each(|p| colmap::point_txt(p, &mut s));
                    b.extend_from_slice(s.as_bytes());
                },
            )?;
        }
        if opts.colmap_binary {
            let head = colmap::cameras_bin(&model);
            stream("sparse/0/cameras.bin", &head, no_frames, &|_, _| {})?;
            let head = (n as u64).to_le_bytes();
            stream("sparse/0/images.bin", &head, &mut each_frame, &|sh, b| {
                colmap::image_bin(&model.images[sh.frame], &sh.points2d, b);
            })?;
            let head = (plan.len() as u64).to_le_bytes();
            stream("sparse/0/points3D.bin", &head, &mut each_frame, &|sh, b| {
                sh.points.iter().for_each(|p| colmap::point_bin(p, b));
            })?;
        }
    } else if opts.colmap_text || opts.colmap_binary {
        let whole = whole_scene(recon)?;
        let pc = select_points(&*whole, &selection)?;
        let model = colmap::build_model(&whole, &pc, &selection, opts.colmap_tracks)?;
        drop(pc);
        drop(whole);
        if opts.colmap_text {
            notes.extend(colmap::text_name_notes(&model));
            put(
                &mut done,
                "sparse/0/cameras.txt",
                colmap::cameras_txt(&model).as_bytes(),
            )?;
            put(
                &mut done,
                "sparse/0/images.txt",
                colmap::images_txt(&model).as_bytes(),
            )?;
            put(
                &mut done,
                "sparse/0/points3D.txt",
                colmap::points3d_txt(&model).as_bytes(),
            )?;
        }
        if opts.colmap_binary {
            put(
                &mut done,
                "sparse/0/cameras.bin",
                &colmap::cameras_bin(&model),
            )?;
            put(
                &mut done,
                "sparse/0/images.bin",
                &colmap::images_bin(&model),
            )?;
            put(
                &mut done,
                "sparse/0/points3D.bin",
                &colmap::points3d_bin(&model),
            )?;
        }
    }
    if opts.transforms_json {
        let ply_path = opts.ply.then_some("points.ply");
        // `dir` is the staging folder, a sibling of the results folder: paths relative to it
        // hold for the results folder too.
        let doc = nerfstudio::transforms_json(recon, dir, ply_path)?;
        put(
            &mut done,
            "transforms.json",
            &serde_json::to_vec_pretty(&doc)?,
        )?;
    }
    if opts.cameras_json {
        let doc = cameras_json(recon, &depth_scales, &conf_scales)?;
        put(&mut done, "cameras.json", &serde_json::to_vec_pretty(&doc)?)?;
    }
    Ok(ExportSummary {
        out_dir: dir.to_path_buf(),
        files,
        frames: n,
        points: plan.as_ref().map_or(0, |p| p.len()),
        conf_threshold: plan.as_ref().and_then(|p| p.threshold),
        reclaimed: Vec::new(),
        notes,
    })
}
