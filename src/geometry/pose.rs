//! Pose encoding (absT_quaR_FoV) ↔ extrinsic/intrinsic, and depth unprojection, as the official code.
