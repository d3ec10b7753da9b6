//! The results viewer's library half: a results folder read back (`scene_data`), the cameras a
//! picture is seen through (`camera`), what is drawn in which colours (`style`), the wgpu
//! pipelines that draw it into a caller's render pass or an offscreen image (`render`), the
//! interactive drawing whose style changes live (`live`) and the view that input moves
//! (`navigation`). `davggt view`'s window is a thin shell around the last two, in the binary.
//!
//! The device and queue are always the caller's; nothing here owns a window or an event loop.

pub mod camera;
pub mod live;
pub mod navigation;
pub mod render;
pub mod scene_data;
pub mod style;

pub use camera::{Bounds, Pinhole, ViewCamera};
pub use live::LiveScene;
pub use navigation::Navigator;
pub use render::{RenderOptions, Renderer, ViewChoice, png_bytes, render_image};
pub use scene_data::SceneData;
pub use style::{ColorMode, Drawing, Style, frame_color};
