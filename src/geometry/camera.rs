//! Camera conventions for exports: camera-to-world, quaternions, OpenCV ↔ OpenGL axes.
