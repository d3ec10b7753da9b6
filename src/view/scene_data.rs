//! A results folder as the renderer needs it: the points of `points.ply` and the cameras of
//! `cameras.json`. Nothing else is read (the depth maps above all), so a folder of thousands of
//! frames opens in the time it takes to read those two files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use glam::{DMat3, DVec3};
use serde::Deserialize;

/// The point cloud of `points.ply`. `conf` and `frame` are `None` when the file lacks those
/// properties (a PLY from another program, or from a davggt before `frame` was written).
#[derive(Debug, Clone, Default)]
pub struct Points {
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[u8; 3]>,
    pub conf: Option<Vec<f32>>,
    pub frame: Option<Vec<u32>>,
}

impl Points {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
}

/// One frame's camera as `cameras.json` states it: camera-from-world `[R|t]` in OpenCV axes
/// (x right, y down, z forward) and the intrinsics on the original photo, whose pixel centres
/// are at integer coordinates (VGGT's convention; `conventions.pixels` in the file says so).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameCamera {
    pub rotation: DMat3,
    pub translation: DVec3,
    /// `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`, rows.
    pub intrinsic: [[f64; 3]; 3],
    pub width: u32,
    pub height: u32,
}

impl FrameCamera {
    /// The camera centre in world coordinates, `-Rᵀ t`.
    pub fn center(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// World → camera coordinates.
    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        self.rotation * x + self.translation
    }

    /// World point from camera coordinates.
    pub fn to_world(&self, c: DVec3) -> DVec3 {
        self.rotation.transpose() * (c - self.translation)
    }
}

/// A results folder's points and cameras.
#[derive(Debug, Clone)]
pub struct SceneData {
    pub dir: PathBuf,
    pub points: Points,
    pub cameras: Vec<FrameCamera>,
}

impl SceneData {
    /// Reads `dir/points.ply` and `dir/cameras.json`. Every failure names the file and what is
    /// wrong with it.
    pub fn open(dir: &Path) -> Result<SceneData> {
        if !dir.exists() {
            bail!("results folder {} does not exist", dir.display());
        }
        if !dir.is_dir() {
            bail!("{} is not a folder of results", dir.display());
        }
        let ply = dir.join("points.ply");
        let cams = dir.join("cameras.json");
        for f in [&ply, &cams] {
            if !f.is_file() {
                bail!(
                    "{} is missing: {} is not a davggt results folder",
                    f.display(),
                    dir.display()
                );
            }
        }
        let points = read_ply(&ply)?;
        let cameras = read_cameras(&cams)?;
        if let Some(frames) = &points.frame
            && let Some(&bad) = frames.iter().find(|&&f| f as usize >= cameras.len())
        {
            bail!(
                "{}: a point's frame is {bad}, but {} lists {} frame(s)",
                ply.display(),
                cams.display(),
                cameras.len()
            );
        }
        Ok(SceneData {
            dir: dir.to_path_buf(),
            points,
            cameras,
        })
    }
}

#[derive(Deserialize)]
struct CamerasFile {
    frames: Vec<CameraEntry>,
}

#[derive(Deserialize)]
struct CameraEntry {
    extrinsic: [[f64; 4]; 3],
    intrinsic_original: [[f64; 3]; 3],
    original_size: Size,
}

#[derive(Deserialize)]
struct Size {
    width: u32,
    height: u32,
}

/// The cameras of `cameras.json`, checked for what a render needs: finite values, a positive
/// focal length and photo size, an orthonormal rotation.
pub fn read_cameras(path: &Path) -> Result<Vec<FrameCamera>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let file: CamerasFile = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a davggt cameras.json", path.display()))?;
    if file.frames.is_empty() {
        bail!("{} lists no frames", path.display());
    }
    let mut out = Vec::with_capacity(file.frames.len());
    for (i, f) in file.frames.iter().enumerate() {
        let e = &f.extrinsic;
        let k = &f.intrinsic_original;
        let finite = e
            .iter()
            .flatten()
            .chain(k.iter().flatten())
            .all(|v| v.is_finite());
        if !finite {
            bail!(
                "{}: frame {i} has a non-finite camera value",
                path.display()
            );
        }
        if f.original_size.width == 0 || f.original_size.height == 0 {
            bail!("{}: frame {i} has an empty original_size", path.display());
        }
        if k[0][0] <= 0.0 || k[1][1] <= 0.0 {
            bail!(
                "{}: frame {i} has a non-positive focal length ({}, {})",
                path.display(),
                k[0][0],
                k[1][1]
            );
        }
        let rotation = DMat3::from_cols_array_2d(&[
            [e[0][0], e[1][0], e[2][0]],
            [e[0][1], e[1][1], e[2][1]],
            [e[0][2], e[1][2], e[2][2]],
        ]);
        let off = (rotation.transpose() * rotation - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0f64, |m, v| m.max(v.abs()));
        if off > 1e-4 {
            bail!(
                "{}: frame {i}'s extrinsic rotation is not orthonormal (RᵀR − I up to {off:.2e})",
                path.display()
            );
        }
        out.push(FrameCamera {
            rotation,
            translation: DVec3::new(e[0][3], e[1][3], e[2][3]),
            intrinsic: *k,
            width: f.original_size.width,
            height: f.original_size.height,
        });
    }
    Ok(out)
}

/// A scalar PLY property type and its size in bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// The little-endian value at the start of `b`.
    fn read(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }
}

struct Element {
    name: String,
    count: usize,
    /// Name, type and byte offset within one record.
    props: Vec<(String, Scalar, usize)>,
    stride: usize,
}

/// A binary little-endian PLY's vertices: `x y z` required, `red green blue`, `confidence` and
/// `frame` when present (any scalar type, any order). Elements before `vertex` are skipped;
/// list properties are refused (a point cloud has none).
pub fn read_ply(path: &Path) -> Result<Points> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.display();
    if !bytes.starts_with(b"ply\n") && !bytes.starts_with(b"ply\r\n") {
        bail!("{name} is not a PLY file (it does not start with \"ply\")");
    }
    let end = b"end_header\n";
    let Some(hdr_end) = bytes
        .windows(end.len())
        .position(|w| w == end)
        .map(|p| p + end.len())
    else {
        bail!("{name} is truncated: its header has no end_header line");
    };
    let header = std::str::from_utf8(&bytes[..hdr_end])
        .with_context(|| format!("{name}: the header is not text"))?;
    let mut elements: Vec<Element> = Vec::new();
    let mut format_ok = false;
    for (ln, line) in header.lines().enumerate().skip(1) {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", "binary_little_endian", _] => format_ok = true,
            ["format", other, ..] => {
                bail!("{name}: PLY format {other} is not supported (binary_little_endian only)")
            }
            ["element", el, n] => elements.push(Element {
                name: el.to_string(),
                count: n
                    .parse()
                    .with_context(|| format!("{name}: line {}: bad element count", ln + 1))?,
                props: Vec::new(),
                stride: 0,
            }),
            ["property", "list", ..] => {
                bail!(
                    "{name}: line {}: list properties are not supported in a point cloud",
                    ln + 1
                )
            }
            ["property", ty, prop] => {
                let Some(el) = elements.last_mut() else {
                    bail!("{name}: line {}: a property before any element", ln + 1);
                };
                let Some(s) = Scalar::parse(ty) else {
                    bail!("{name}: line {}: unknown property type {ty}", ln + 1);
                };
                el.props.push((prop.to_string(), s, el.stride));
                el.stride += s.size();
            }
            ["comment", ..] | ["obj_info", ..] | ["end_header"] | [] => {}
            _ => bail!("{name}: line {}: unexpected header line {line:?}", ln + 1),
        }
    }
    if !format_ok {
        bail!("{name}: the header has no format line");
    }
    let mut offset = hdr_end;
    let mut vertex = None;
    for el in &elements {
        if el.name == "vertex" {
            vertex = Some(el);
            break;
        }
        offset = offset.saturating_add(el.count.saturating_mul(el.stride));
    }
    let Some(v) = vertex else {
        bail!("{name} has no vertex element");
    };
    let body = bytes.len().saturating_sub(offset);
    let need = v.count.saturating_mul(v.stride);
    if body < need || offset > bytes.len() {
        bail!(
            "{name} is truncated: its header declares {} vertices ({need} bytes) but {body} bytes follow",
            v.count
        );
    }
    let data = &bytes[offset..offset + need];
    let prop = |p: &str| {
        v.props
            .iter()
            .find(|(n, ..)| n == p)
            .map(|&(_, s, o)| (s, o))
    };
    let column = |p: (Scalar, usize)| -> Vec<f64> {
        (0..v.count)
            .map(|i| p.0.read(&data[i * v.stride + p.1..]))
            .collect()
    };
    let (Some(x), Some(y), Some(z)) = (prop("x"), prop("y"), prop("z")) else {
        bail!("{name}: the vertices lack x, y or z");
    };
    let (xs, ys, zs) = (column(x), column(y), column(z));
    let xyz = (0..v.count)
        .map(|i| [xs[i] as f32, ys[i] as f32, zs[i] as f32])
        .collect();
    let rgb = match (prop("red"), prop("green"), prop("blue")) {
        (Some(r), Some(g), Some(b)) => {
            let (r, g, b) = (column(r), column(g), column(b));
            // Integer colours are 0–255; float colours (some programs write them) are 0–1.
            let float = r.iter().chain(&g).chain(&b).all(|c| *c <= 1.0)
                && matches!(prop("red").unwrap().0, Scalar::F32 | Scalar::F64);
            let to_u8 = |c: f64| {
                let c = if float { c * 255.0 } else { c };
                c.round().clamp(0.0, 255.0) as u8
            };
            (0..v.count)
                .map(|i| [to_u8(r[i]), to_u8(g[i]), to_u8(b[i])])
                .collect()
        }
        _ => vec![[200, 200, 200]; v.count],
    };
    let conf = prop("confidence").map(|c| column(c).into_iter().map(|c| c as f32).collect());
    let frame = match prop("frame") {
        Some(f) => {
            let col = column(f);
            if let Some(bad) = col.iter().find(|v| **v < 0.0 || v.fract() != 0.0) {
                bail!("{name}: a vertex's frame is {bad}, not a frame index");
            }
            Some(col.into_iter().map(|f| f as u32).collect())
        }
        None => None,
    };
    Ok(Points {
        xyz,
        rgb,
        conf,
        frame,
    })
}
