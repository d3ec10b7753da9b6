//! `scene.glb`: glTF 2.0 binary with the point cloud (a POINTS primitive, POSITION + COLOR_0) and
//! one camera frustum per frame (a LINES primitive: the centre joined to the four image corners,
//! and the image rectangle).
//!
//! Axes: the world is VGGT's OpenCV frame (x right, y down, z forward); glTF is y up, −z forward.
//! Every position is baked through [`camera::opencv_to_gltf`], `(x, y, z) → (x, −y, −z)`, so frame
//! 0 looks down −z with y up, as a glTF viewer's default camera expects. Colours are converted from
//! the model input's sRGB to linear, which is what glTF's `COLOR_0` holds.

use glam::{DVec2, DVec3};
use serde_json::{Value, json};

use super::points::PointCloud;
use crate::geometry::camera;
use crate::scene::{FramePrediction, Reconstruction};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const MODE_POINTS: u32 = 0;
const MODE_LINES: u32 = 1;

fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The depth at which frustums are drawn: 5% of the extent of the points and camera centres.
pub fn default_frustum_depth(recon: &Reconstruction, pc: &PointCloud) -> f64 {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let centres = recon.frames.iter().map(|f| f.camera.center());
    for p in pc.xyz.iter().map(|p| DVec3::from_array(*p)).chain(centres) {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let diag = (hi - lo).length();
    if diag.is_finite() && diag > 0.0 {
        0.05 * diag
    } else {
        0.1
    }
}

/// Frustum vertices of one frame in glTF axes: centre, then the four image corners at `depth`.
pub fn frustum_vertices(f: &FramePrediction, depth: f64) -> [DVec3; 5] {
    let (w, h) = (f.width as f64, f.height as f64);
    // Image corners in edge convention, moved to the index convention K uses.
    let corner = |x: f64, y: f64| {
        let c = DVec2::new(x - 0.5, y - 0.5);
        camera::opencv_to_gltf(f.camera.unproject(c.x, c.y, depth))
    };
    [
        camera::opencv_to_gltf(f.camera.center()),
        corner(0.0, 0.0),
        corner(w, 0.0),
        corner(w, h),
        corner(0.0, h),
    ]
}

struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8], target: u32) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(), "target": target
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn vec3(&mut self, v: &[[f32; 3]], with_bounds: bool) -> usize {
        let bytes: Vec<u8> = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, ARRAY_BUFFER);
        let mut acc = json!({
            "bufferView": view, "componentType": FLOAT, "count": v.len(), "type": "VEC3"
        });
        if with_bounds {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in v {
                for i in 0..3 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn indices(&mut self, idx: &[u32]) -> usize {
        let bytes: Vec<u8> = idx.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, ELEMENT_ARRAY_BUFFER);
        self.accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": idx.len(), "type": "SCALAR"
        }));
        self.accessors.len() - 1
    }
}

/// Frustum colour: frame 0 red (the world frame), the others along a blue-to-green ramp.
fn frustum_color(i: usize, n: usize) -> [f32; 3] {
    if i == 0 {
        return [1.0, 0.0, 0.0];
    }
    let t = if n > 2 {
        (i - 1) as f32 / (n - 2) as f32
    } else {
        0.0
    };
    [0.0, t, 1.0 - t]
}

pub fn glb_bytes(
    recon: &Reconstruction,
    pc: &PointCloud,
    frustum_depth: f64,
) -> anyhow::Result<Vec<u8>> {
    let mut b = Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let mut meshes = Vec::new();
    let mut nodes = Vec::new();
    // glTF forbids accessors with count 0, so an empty cloud has no points mesh at all.
    if !pc.is_empty() {
        let pos: Vec<[f32; 3]> = pc
            .xyz
            .iter()
            .map(|p| {
                let q = camera::opencv_to_gltf(DVec3::from_array(*p));
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let col: Vec<[f32; 3]> = pc.rgb.iter().map(|c| c.map(srgb_to_linear)).collect();
        let a_pos = b.vec3(&pos, true);
        let a_col = b.vec3(&col, false);
        meshes.push(json!({"name": "points", "primitives": [{
            "attributes": {"POSITION": a_pos, "COLOR_0": a_col}, "mode": MODE_POINTS
        }]}));
        nodes.push(json!({"name": "points", "mesh": meshes.len() - 1}));
    }
    let n = recon.frames.len();
    let mut pos = Vec::with_capacity(5 * n);
    let mut col = Vec::with_capacity(5 * n);
    let mut idx = Vec::with_capacity(16 * n);
    for (i, f) in recon.frames.iter().enumerate() {
        let base = pos.len() as u32;
        for v in frustum_vertices(f, frustum_depth) {
            pos.push([v.x as f32, v.y as f32, v.z as f32]);
            col.push(frustum_color(i, n));
        }
        for (a, c) in [
            (0, 1),
            (0, 2),
            (0, 3),
            (0, 4),
            (1, 2),
            (2, 3),
            (3, 4),
            (4, 1),
        ] {
            idx.push(base + a);
            idx.push(base + c);
        }
    }
    let a_pos = b.vec3(&pos, true);
    let a_col = b.vec3(&col, false);
    let a_idx = b.indices(&idx);
    meshes.push(json!({"name": "cameras", "primitives": [{
        "attributes": {"POSITION": a_pos, "COLOR_0": a_col}, "indices": a_idx, "mode": MODE_LINES
    }]}));
    nodes.push(json!({"name": "cameras", "mesh": meshes.len() - 1}));
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }

    let doc = json!({
        "asset": {"version": "2.0", "generator": "davggt",
            "extras": {"axes": "positions are VGGT's OpenCV world (x right, y down, z forward) \
                turned to glTF's y up, -z forward: (x, y, z) -> (x, -y, -z)",
                "world_frame": recon.world_frame.describe(), "units": recon.units}},
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": meshes,
        "buffers": [{"byteLength": b.bin.len()}],
        "bufferViews": b.views,
        "accessors": b.accessors,
    });
    let mut json_bytes = serde_json::to_vec(&doc)?;
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() + 8 + b.bin.len();
    if total > u32::MAX as usize {
        anyhow::bail!("scene.glb would be {total} bytes, over GLB's 4 GiB limit; cap the points");
    }
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(b.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b.bin);
    Ok(out)
}
