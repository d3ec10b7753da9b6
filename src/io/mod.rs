//! Images in (official preprocessing), results out (cameras.json, PLY, GLB, COLMAP, depth maps).

pub mod atomic;
pub mod tensorfile;
