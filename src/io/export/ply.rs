//! `points.ply`: binary little-endian, `x y z` float, `red green blue` uchar, `confidence` float,
//! `frame` uint (the input index of the frame the point came from, so a viewer can colour or
//! pick by frame). MeshLab, CloudCompare, Blender and brush read it; unknown properties are
//! ignored by viewers.

use super::points::PointCloud;

/// Bytes per vertex: 3 f32 + 3 u8 + 1 f32 + 1 u32.
pub const VERTEX_BYTES: usize = 12 + 3 + 4 + 4;

pub fn ply_bytes(pc: &PointCloud, comment: &str) -> Vec<u8> {
    let mut out = ply_header(pc.len(), comment).into_bytes();
    out.reserve(pc.len() * VERTEX_BYTES);
    ply_vertices(pc, &mut out);
    out
}

/// The header of a file of `count` vertices; the vertices follow it.
pub fn ply_header(count: usize, comment: &str) -> String {
    let comment = comment.replace(['\n', '\r'], " ");
    format!(
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {count}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float confidence\nproperty uint frame\nend_header\n"
    )
}

/// The vertices of `pc` appended to `out`, as [`ply_header`] announces them.
pub fn ply_vertices(pc: &PointCloud, out: &mut Vec<u8>) {
    for i in 0..pc.len() {
        for c in pc.xyz[i] {
            out.extend_from_slice(&(c as f32).to_le_bytes());
        }
        out.extend_from_slice(&pc.rgb[i]);
        out.extend_from_slice(&pc.conf[i].to_le_bytes());
        out.extend_from_slice(&pc.frame[i].to_le_bytes());
    }
}
