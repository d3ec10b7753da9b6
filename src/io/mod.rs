//! Images in (official preprocessing), results out (cameras.json, PLY, GLB, COLMAP, depth maps).

pub mod atomic;
pub mod export;
pub mod fingerprint;
pub mod hub;
pub mod images;
pub mod point_tracks;
pub mod preprocess;
pub mod query_points;
pub mod tensorfile;
