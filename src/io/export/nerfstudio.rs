//! `transforms.json` for nerfstudio and Gaussian-splatting tools (gsplat, brush, instant-ngp
//! style loaders): per frame a camera-to-world `transform_matrix` in OpenGL camera axes (the
//! OpenCV camera-to-world with its y and z columns negated; the world frame is unchanged, so
//! `points.ply` lies in the same frame), with intrinsics at the original photo size in nerfstudio's
//! pixel convention (pixel centres at index + 0.5, as COLMAP).

use anyhow::Result;
use serde_json::{Value, json};

use super::scene::Reconstruction;
use crate::geometry::camera;

pub fn transforms_json(recon: &Reconstruction, ply_file_path: Option<&str>) -> Result<Value> {
    let mut frames = Vec::with_capacity(recon.frames.len());
    for f in &recon.frames {
        let k = f.intrinsics_original()?.to_edge_convention();
        frames.push(json!({
            "file_path": f.source,
            "transform_matrix": camera::camera_to_world_opengl(&f.extrinsic),
            "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy,
            "w": f.original_size.0, "h": f.original_size.1,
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
