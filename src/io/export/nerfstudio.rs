//! `transforms.json` for nerfstudio and Gaussian-splatting tools (gsplat, brush, instant-ngp
//! style loaders): per frame a camera-to-world `transform_matrix` in OpenGL camera axes (the
//! OpenCV camera-to-world with its y and z columns negated; the world frame is unchanged, so
//! `points.ply` lies in the same frame), with intrinsics at the original photo size in nerfstudio's
//! pixel convention (pixel centres at index + 0.5, as COLMAP).
//!
//! `file_path` is relative to the folder the json is written in, so a results folder moved
//! together with its photos (or shared beside them) still finds them; the loaders resolve it
//! against the json's folder.

use std::path::Path;

use anyhow::Result;
use serde_json::{Value, json};

use crate::geometry::camera;
use crate::scene::{FrameRead, Reconstruction};

/// The document for a `transforms.json` written into `json_dir`.
pub fn transforms_json<F: FrameRead>(
    recon: &Reconstruction<F>,
    json_dir: &Path,
    ply_file_path: Option<&str>,
) -> Result<Value> {
    let n = recon.frames.frame_count();
    let mut frames = Vec::with_capacity(n);
    for (i, p) in recon.photos.iter().enumerate().take(n) {
        let f = recon.frames.read_frame(i)?;
        let k = p
            .window
            .intrinsics_to_original(&f.camera.intrinsics)
            .to_edge_convention();
        frames.push(json!({
            "file_path": file_path(&p.source, json_dir),
            "transform_matrix": camera::camera_to_world_opengl(&f.camera.extrinsic),
            "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy,
            "w": p.original_size.0, "h": p.original_size.1,
            "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0,
        }));
    }
    let mut doc = json!({
        "camera_model": "OPENCV",
        "frames": frames,
    });
    if let Some(p) = ply_file_path {
        doc["ply_file_path"] = json!(p);
    }
    Ok(doc)
}

/// `source` relative to `json_dir` when it names a file (`../photos/a.jpg`); a source that is
/// no file (a frame given as a tensor) or shares no root with the folder stays as named.
fn file_path(source: &str, json_dir: &Path) -> String {
    let src = Path::new(source);
    if !src.is_file() {
        return source.to_string();
    }
    let (Ok(src), Ok(dir)) = (std::path::absolute(src), std::path::absolute(json_dir)) else {
        return source.to_string();
    };
    match pathdiff::diff_paths(&src, &dir) {
        // JSON readers on every platform take forward slashes.
        Some(rel) => rel.to_string_lossy().replace('\\', "/"),
        None => source.to_string(),
    }
}
