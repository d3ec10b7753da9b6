//! `transforms.json` for nerfstudio and Gaussian-splatting tools (gsplat, brush, instant-ngp
//! style loaders): per frame a camera-to-world `transform_matrix` in OpenGL camera axes (the
//! OpenCV camera-to-world with its y and z columns negated; the world frame is unchanged, so
//! `points.ply` lies in the same frame), with intrinsics at the original photo size in nerfstudio's
//! pixel convention (pixel centres at index + 0.5, as COLMAP).

use anyhow::Result;
use serde_json::{Value, json};

use crate::geometry::camera;
use crate::scene::Reconstruction;

pub fn transforms_json(recon: &Reconstruction, ply_file_path: Option<&str>) -> Result<Value> {
    let mut frames = Vec::with_capacity(recon.frames.len());
    for (f, p) in recon.iter() {
        let k = p
            .window
            .intrinsics_to_original(&f.camera.intrinsics)
            .to_edge_convention();
        frames.push(json!({
            "file_path": p.source,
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
