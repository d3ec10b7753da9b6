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
use crate::scene::{Camera, FramePrediction, Reconstruction, WorldFrame};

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

/// The exported points' count and extent, gathered frame by frame before the GLB is written
/// (its JSON comes first and names both).
#[derive(Clone, Debug)]
pub struct PointExtent {
    pub count: usize,
    /// World (OpenCV) bounds, for the frustum depth.
    lo: DVec3,
    hi: DVec3,
    /// Bounds of the f32 glTF positions, for the POSITION accessor.
    gltf_lo: [f32; 3],
    gltf_hi: [f32; 3],
}

impl Default for PointExtent {
    fn default() -> Self {
        PointExtent {
            count: 0,
            lo: DVec3::splat(f64::INFINITY),
            hi: DVec3::splat(f64::NEG_INFINITY),
            gltf_lo: [f32::INFINITY; 3],
            gltf_hi: [f32::NEG_INFINITY; 3],
        }
    }
}

impl PointExtent {
    pub fn add(&mut self, pc: &PointCloud) {
        self.count += pc.len();
        for p in &pc.xyz {
            let d = DVec3::from_array(*p);
            self.lo = self.lo.min(d);
            self.hi = self.hi.max(d);
            for (i, g) in gltf_position(*p).into_iter().enumerate() {
                self.gltf_lo[i] = self.gltf_lo[i].min(g);
                self.gltf_hi[i] = self.gltf_hi[i].max(g);
            }
        }
    }
}

fn gltf_position(p: [f64; 3]) -> [f32; 3] {
    let q = camera::opencv_to_gltf(DVec3::from_array(p));
    [q.x as f32, q.y as f32, q.z as f32]
}

/// The depth at which frustums are drawn: 5% of the extent of the points and camera centres.
pub fn default_frustum_depth(recon: &Reconstruction, pc: &PointCloud) -> f64 {
    let mut e = PointExtent::default();
    e.add(pc);
    frustum_depth_for(&e, recon.frames.iter().map(|f| f.camera.center()))
}

/// [`default_frustum_depth`] from the points' extent and the camera centres.
pub fn frustum_depth_for(points: &PointExtent, centres: impl IntoIterator<Item = DVec3>) -> f64 {
    let (mut lo, mut hi) = (points.lo, points.hi);
    for c in centres {
        lo = lo.min(c);
        hi = hi.max(c);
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
    frustum_vertices_of(&f.camera, f.width, f.height, depth)
}

/// [`frustum_vertices`] of a `width × height` frame seen by `cam`.
pub fn frustum_vertices_of(cam: &Camera, width: usize, height: usize, depth: f64) -> [DVec3; 5] {
    let (w, h) = (width as f64, height as f64);
    // Image corners in edge convention, moved to the index convention K uses.
    let corner = |x: f64, y: f64| {
        let c = DVec2::new(x - 0.5, y - 0.5);
        camera::opencv_to_gltf(cam.unproject(c.x, c.y, depth))
    };
    [
        camera::opencv_to_gltf(cam.center()),
        corner(0.0, 0.0),
        corner(w, 0.0),
        corner(w, h),
        corner(0.0, h),
    ]
}

/// The binary chunk as it is laid out: views of bytes the caller writes later (the points, all
/// first) and views of bytes held here (the frustums, after them).
struct Builder {
    /// Bytes of the binary chunk so far.
    len: usize,
    /// The held bytes, from `held_from` on.
    held: Vec<u8>,
    held_from: Option<usize>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn pad(&mut self) {
        while !self.len.is_multiple_of(4) {
            self.len += 1;
            if self.held_from.is_some() {
                self.held.push(0);
            }
        }
    }

    fn push_view(&mut self, len: usize, target: u32) -> usize {
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.len, "byteLength": len, "target": target
        }));
        self.len += len;
        self.views.len() - 1
    }

    /// A view whose `len` bytes the caller writes at its offset; only before any held view.
    fn reserved_view(&mut self, len: usize, target: u32) -> (usize, usize) {
        assert!(self.held_from.is_none(), "reserved views come first");
        self.pad();
        let offset = self.len;
        (self.push_view(len, target), offset)
    }

    fn view(&mut self, bytes: &[u8], target: u32) -> usize {
        self.pad();
        self.held_from.get_or_insert(self.len);
        self.held.extend_from_slice(bytes);
        self.push_view(bytes.len(), target)
    }

    fn accessor(
        &mut self,
        view: usize,
        count: usize,
        bounds: Option<([f32; 3], [f32; 3])>,
    ) -> usize {
        let mut acc = json!({
            "bufferView": view, "componentType": FLOAT, "count": count, "type": "VEC3"
        });
        if let Some((lo, hi)) = bounds {
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn vec3(&mut self, v: &[[f32; 3]], with_bounds: bool) -> usize {
        let bytes: Vec<u8> = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, ARRAY_BUFFER);
        let bounds = with_bounds.then(|| {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in v {
                for i in 0..3 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
            (lo, hi)
        });
        self.accessor(view, v.len(), bounds)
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

/// A `scene.glb` laid out before its points are written: its bytes but the points', and where
/// those go. The points' positions and colours are two views at the start of the binary chunk.
pub struct GlbLayout {
    /// The GLB header, the JSON chunk and the binary chunk's header.
    pub head: Vec<u8>,
    /// The frustums' bytes, at the end.
    pub tail: Vec<u8>,
    pub points: usize,
}

impl GlbLayout {
    /// The layout for `points` and one frustum per camera (`(camera, width, height)` of each
    /// frame, in frame order) at `frustum_depth`.
    pub fn new(
        world_frame: &WorldFrame,
        units: &str,
        points: &PointExtent,
        cameras: &[(Camera, usize, usize)],
        frustum_depth: f64,
    ) -> anyhow::Result<GlbLayout> {
        let mut b = Builder {
            len: 0,
            held: Vec::new(),
            held_from: None,
            views: Vec::new(),
            accessors: Vec::new(),
        };
        let mut meshes = Vec::new();
        let mut nodes = Vec::new();
        // glTF forbids accessors with count 0, so an empty cloud has no points mesh at all.
        if points.count > 0 {
            let (v_pos, _) = b.reserved_view(12 * points.count, ARRAY_BUFFER);
            let a_pos = b.accessor(v_pos, points.count, Some((points.gltf_lo, points.gltf_hi)));
            let (v_col, _) = b.reserved_view(12 * points.count, ARRAY_BUFFER);
            let a_col = b.accessor(v_col, points.count, None);
            meshes.push(json!({"name": "points", "primitives": [{
                "attributes": {"POSITION": a_pos, "COLOR_0": a_col}, "mode": MODE_POINTS
            }]}));
            nodes.push(json!({"name": "points", "mesh": meshes.len() - 1}));
        }
        let n = cameras.len();
        let mut pos = Vec::with_capacity(5 * n);
        let mut col = Vec::with_capacity(5 * n);
        let mut idx = Vec::with_capacity(16 * n);
        for (i, (cam, w, h)) in cameras.iter().enumerate() {
            let base = pos.len() as u32;
            for v in frustum_vertices_of(cam, *w, *h, frustum_depth) {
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
        b.pad();

        let doc = json!({
            "asset": {"version": "2.0", "generator": "davggt",
                "extras": {"axes": "positions are VGGT's OpenCV world (x right, y down, z forward) \
                    turned to glTF's y up, -z forward: (x, y, z) -> (x, -y, -z)",
                    "world_frame": world_frame.describe(), "units": units}},
            "scene": 0,
            "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
            "nodes": nodes,
            "meshes": meshes,
            "buffers": [{"byteLength": b.len}],
            "bufferViews": b.views,
            "accessors": b.accessors,
        });
        let mut json_bytes = serde_json::to_vec(&doc)?;
        while !json_bytes.len().is_multiple_of(4) {
            json_bytes.push(b' ');
        }
        let total = 12 + 8 + json_bytes.len() + 8 + b.len;
        if total > u32::MAX as usize {
            anyhow::bail!(
                "scene.glb would be {total} bytes, over GLB's 4 GiB limit; cap the points"
            );
        }
        let mut head = Vec::with_capacity(12 + 8 + json_bytes.len() + 8);
        head.extend_from_slice(b"glTF");
        head.extend_from_slice(&2u32.to_le_bytes());
        head.extend_from_slice(&(total as u32).to_le_bytes());
        head.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
        head.extend_from_slice(b"JSON");
        head.extend_from_slice(&json_bytes);
        head.extend_from_slice(&(b.len as u32).to_le_bytes());
        head.extend_from_slice(b"BIN\0");
        Ok(GlbLayout {
            head,
            tail: b.held,
            points: points.count,
        })
    }

    /// File offsets of the points' positions and colours.
    pub fn point_offsets(&self) -> (u64, u64) {
        let at = self.head.len() as u64;
        (at, at + 12 * self.points as u64)
    }

    /// File offset of [`Self::tail`].
    pub fn tail_offset(&self) -> u64 {
        self.head.len() as u64 + 24 * self.points as u64
    }
}

/// The positions (glTF axes) and linear colours of `pc`, as the GLB's two point views hold them.
pub fn point_bytes(pc: &PointCloud) -> (Vec<u8>, Vec<u8>) {
    let pos = pc
        .xyz
        .iter()
        .flat_map(|p| gltf_position(*p))
        .flat_map(f32::to_le_bytes)
        .collect();
    let col = pc
        .rgb
        .iter()
        .flat_map(|c| c.map(srgb_to_linear))
        .flat_map(f32::to_le_bytes)
        .collect();
    (pos, col)
}

pub fn glb_bytes(
    recon: &Reconstruction,
    pc: &PointCloud,
    frustum_depth: f64,
) -> anyhow::Result<Vec<u8>> {
    let mut extent = PointExtent::default();
    extent.add(pc);
    let cameras: Vec<(Camera, usize, usize)> = recon
        .frames
        .iter()
        .map(|f| (f.camera, f.width, f.height))
        .collect();
    let layout = GlbLayout::new(
        &recon.world_frame,
        &recon.units,
        &extent,
        &cameras,
        frustum_depth,
    )?;
    let (pos, col) = point_bytes(pc);
    let mut out = layout.head;
    if !pc.is_empty() {
        out.extend_from_slice(&pos);
        out.extend_from_slice(&col);
    }
    out.extend_from_slice(&layout.tail);
    Ok(out)
}
