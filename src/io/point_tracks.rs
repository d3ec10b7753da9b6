//! Point tracks in the photos' own pixels, and the files `davggt track` writes: `tracks.json`,
//! `tracks.csv` and a picture of the tracks on the frames.
//!
//! Coordinates are pixel-centre ("index") coordinates of each original photo (after EXIF
//! orientation): `(0, 0)` is the centre of the top-left pixel, the convention of the track head
//! itself (`grid_sample` with `align_corners = True`) carried through each frame's crop/resize.

use glam::DVec2;
use serde_json::{Value, json};

use crate::io::preprocess::FrameInfo;
use crate::model::TrackOutputs;

/// The format tag of `tracks.json`.
pub const FORMAT: &str = "davggt-tracks/1";

#[derive(Debug, Clone)]
pub struct PointTracks {
    pub files: Vec<String>,
    /// `[width, height]` of each photo.
    pub sizes: Vec<[usize; 2]>,
    /// `[frame][point]` positions in that frame's photo pixels.
    pub positions: Vec<Vec<[f64; 2]>>,
    /// `[frame][point]` visibility and confidence probabilities.
    pub vis: Vec<Vec<f32>>,
    pub conf: Option<Vec<Vec<f32>>>,
}

/// A photo pixel (index convention) of `frame` → its model-input pixel.
pub fn photo_to_model(frame: &FrameInfo, p: [f64; 2]) -> [f32; 2] {
    let m = frame
        .window()
        .original_to_model(DVec2::new(p[0] + 0.5, p[1] + 0.5));
    [(m.x - 0.5) as f32, (m.y - 0.5) as f32]
}

impl PointTracks {
    /// The head's outputs (model-input pixels) mapped into each frame's photo.
    pub fn from_model(out: &TrackOutputs, frames: &[FrameInfo]) -> PointTracks {
        let n = out.points;
        let per_frame = |v: &[f32], s: usize| v[s * n..(s + 1) * n].to_vec();
        PointTracks {
            files: frames
                .iter()
                .map(|f| f.path.display().to_string())
                .collect(),
            sizes: frames.iter().map(|f| f.original_size).collect(),
            positions: frames
                .iter()
                .enumerate()
                .map(|(s, f)| {
                    let w = f.window();
                    (0..n)
                        .map(|i| {
                            let at = (s * n + i) * 2;
                            let p = w.model_index_to_original_index(
                                out.track[at] as f64,
                                out.track[at + 1] as f64,
                            );
                            [p.x, p.y]
                        })
                        .collect()
                })
                .collect(),
            vis: (0..out.frames).map(|s| per_frame(&out.vis, s)).collect(),
            conf: out
                .conf
                .as_ref()
                .map(|c| (0..out.frames).map(|s| per_frame(c, s)).collect()),
        }
    }

    pub fn points(&self) -> usize {
        self.positions.first().map_or(0, Vec::len)
    }

    pub fn to_json(&self) -> Value {
        let frames: Vec<Value> = self
            .files
            .iter()
            .zip(&self.sizes)
            .map(|(f, s)| json!({"file": f, "width": s[0], "height": s[1]}))
            .collect();
        let points: Vec<Value> = (0..self.points())
            .map(|i| {
                let mut p = json!({
                    "query": self.positions[0][i],
                    "track": self.positions.iter().map(|f| f[i]).collect::<Vec<_>>(),
                    "vis": self.vis.iter().map(|f| f[i]).collect::<Vec<_>>(),
                });
                if let Some(c) = &self.conf {
                    p["conf"] = json!(c.iter().map(|f| f[i]).collect::<Vec<_>>());
                }
                p
            })
            .collect();
        json!({
            "format": FORMAT,
            "coordinates": "pixels of each original photo; (0, 0) is the centre of its top-left pixel",
            "frames": frames,
            "points": points,
        })
    }

    /// One row per point and frame: `point,frame,file,x,y,vis,conf`.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("point,frame,file,x,y,vis,conf\n");
        for i in 0..self.points() {
            for (f, pos) in self.positions.iter().enumerate() {
                let conf = self
                    .conf
                    .as_ref()
                    .map_or(String::new(), |c| c[f][i].to_string());
                s.push_str(&format!(
                    "{i},{f},{},{},{},{},{conf}\n",
                    csv_field(&self.files[f]),
                    pos[i][0],
                    pos[i][1],
                    self.vis[f][i],
                ));
            }
        }
        s
    }
}

/// A CSV field, quoted when it holds a separator, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A distinct colour per point (golden-ratio hues).
fn colour(i: usize) -> [u8; 3] {
    let h = (i as f64 * 0.618_033_988_75).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as usize {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// The model-input frames side by side (`images` `[S, 3, H, W]` in [0, 1]) with each point
/// drawn where the head tracks it: a filled disc where it is visible (vis ≥ 0.5), a ring where
/// not, the same colour in every frame.
pub fn picture(images: &[f32], shape: [usize; 4], out: &TrackOutputs) -> image::RgbaImage {
    let [s, _, h, w] = shape;
    let gap = 4;
    let width = s * w + (s.saturating_sub(1)) * gap;
    let mut img = image::RgbaImage::from_pixel(width as u32, h as u32, image::Rgba([0, 0, 0, 255]));
    for f in 0..s {
        let x0 = f * (w + gap);
        for y in 0..h {
            for x in 0..w {
                let px = |c: usize| {
                    (images[((f * 3 + c) * h + y) * w + x].clamp(0.0, 1.0) * 255.0).round() as u8
                };
                img.put_pixel(
                    (x0 + x) as u32,
                    y as u32,
                    image::Rgba([px(0), px(1), px(2), 255]),
                );
            }
        }
        for i in 0..out.points {
            let at = (f * out.points + i) * 2;
            let (cx, cy) = (out.track[at], out.track[at + 1]);
            let visible = out.vis[f * out.points + i] >= 0.5;
            let [r, g, b] = colour(i);
            let radius = 3.5f32;
            for dy in -4i32..=4 {
                for dx in -4i32..=4 {
                    let (x, y) = (cx.round() as i32 + dx, cy.round() as i32 + dy);
                    if x < 0 || y < 0 || x >= w as i32 || y >= h as i32 {
                        continue;
                    }
                    let d = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
                    let on = if visible {
                        d <= radius
                    } else {
                        (d - radius).abs() <= 0.75
                    };
                    if on {
                        img.put_pixel(
                            (x0 as i32 + x) as u32,
                            y as u32,
                            image::Rgba([r, g, b, 255]),
                        );
                    }
                }
            }
        }
    }
    img
}
