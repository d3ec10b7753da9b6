//! `points.ply`: binary little-endian, `x y z` float, `red green blue` uchar, `confidence` float,
//! `frame` uint (the input index of the frame the point came from, so a viewer can colour or
//! pick by frame). MeshLab, CloudCompare, Blender and brush read it; unknown properties are
//! ignored by viewers.

use super::points::PointCloud;

/// Bytes per vertex: 3 f32 + 3 u8 + 1 f32 + 1 u32.
pub const VERTEX_BYTES: usize = 12 + 3 + 4 + 4;

pub fn ply_bytes(pc: &PointCloud, comment: &str) -> Vec<u8> {
    let comment = comment.replace(['\n', '\r'], " ");
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float confidence\nproperty uint frame\nend_header\n",
        pc.len()
    );
    let mut out = Vec::with_capacity(header.len() + pc.len() * VERTEX_BYTES);
    out.extend_from_slice(header.as_bytes());
    for i in 0..pc.len() {
        for c in pc.xyz[i] {
            out.extend_from_slice(&(c as f32).to_le_bytes());
        }
        out.extend_from_slice(&pc.rgb[i]);
        out.extend_from_slice(&pc.conf[i].to_le_bytes());
        out.extend_from_slice(&pc.frame[i].to_le_bytes());
    }
    out
}
