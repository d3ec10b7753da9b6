//! Results out: cameras.json, PLY, GLB, COLMAP, transforms.json, depth maps.
