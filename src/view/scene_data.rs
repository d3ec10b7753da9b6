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
        Self::open_sampled(dir, None)
    }

    /// [`SceneData::open`] with at most `max_points` of the points, spread evenly over the file
    /// ([`read_ply_sampled`]).
    pub fn open_sampled(dir: &Path, max_points: Option<usize>) -> Result<SceneData> {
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
        let points = read_ply_sampled(&ply, max_points)?;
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
    read_ply_sampled(path, None)
}

/// Vertex records read per block: the file is streamed, never held whole.
const RECORDS_PER_READ: usize = 1 << 16;

/// [`read_ply`], keeping every k-th vertex (k = ⌈count / max⌉, the first one included) when
/// the file holds more than `max_points`: at most `max_points` come back, spread evenly over
/// the file. The file is read in blocks, and each value goes straight to its column.
pub fn read_ply_sampled(path: &Path, max_points: Option<usize>) -> Result<Points> {
    use std::io::{Read, Seek, SeekFrom};
    let name = path.display();
    let mut file =
        std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let file_len = file
        .metadata()
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    // The header: read until its end line (or the end of the file).
    let end = b"end_header\n";
    let mut head: Vec<u8> = Vec::new();
    let mut buf = vec![0u8; 1 << 16];
    let hdr_end = loop {
        let got = file
            .read(&mut buf)
            .with_context(|| format!("reading {}", path.display()))?;
        let from = head.len().saturating_sub(end.len() - 1);
        head.extend_from_slice(&buf[..got]);
        if head.len() >= 4 && !head.starts_with(b"ply\n") && !head.starts_with(b"ply\r\n") {
            bail!("{name} is not a PLY file (it does not start with \"ply\")");
        }
        if let Some(p) = head[from..].windows(end.len()).position(|w| w == end) {
            break from + p + end.len();
        }
        if got == 0 {
            if !head.starts_with(b"ply\n") && !head.starts_with(b"ply\r\n") {
                bail!("{name} is not a PLY file (it does not start with \"ply\")");
            }
            bail!("{name} is truncated: its header has no end_header line");
        }
    };
    let header = std::str::from_utf8(&head[..hdr_end])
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
    let file_len = usize::try_from(file_len).unwrap_or(usize::MAX);
    let body = file_len.saturating_sub(offset);
    let need = v.count.saturating_mul(v.stride);
    if body < need || offset > file_len {
        bail!(
            "{name} is truncated: its header declares {} vertices ({need} bytes) but {body} bytes follow",
            v.count
        );
    }
    let prop = |p: &str| {
        v.props
            .iter()
            .find(|(n, ..)| n == p)
            .map(|&(_, s, o)| (s, o))
    };
    let (Some(x), Some(y), Some(z)) = (prop("x"), prop("y"), prop("z")) else {
        bail!("{name}: the vertices lack x, y or z");
    };
    let colour = match (prop("red"), prop("green"), prop("blue")) {
        (Some(r), Some(g), Some(b)) => Some([r, g, b]),
        _ => None,
    };
    let (conf_p, frame_p) = (prop("confidence"), prop("frame"));
    let step = max_points.map_or(1, |m| v.count.div_ceil(m.max(1)).max(1));
    let kept = v.count.div_ceil(step);
    let mut xyz = Vec::with_capacity(kept);
    // Colours as read; integer colours are 0–255, float ones (some programs write them) 0–1,
    // which only the whole column tells, so they are scaled at the end.
    let mut rgb_read: Vec<[f64; 3]> = Vec::with_capacity(if colour.is_some() { kept } else { 0 });
    let mut conf = conf_p.map(|_| Vec::with_capacity(kept));
    let mut frame = frame_p.map(|_| Vec::with_capacity(kept));
    file.seek(SeekFrom::Start(offset as u64))
        .with_context(|| format!("reading {}", path.display()))?;
    let mut block = vec![0u8; RECORDS_PER_READ * v.stride];
    let mut first = 0usize;
    while first < v.count {
        let records = RECORDS_PER_READ.min(v.count - first);
        let bytes = &mut block[..records * v.stride];
        file.read_exact(bytes)
            .with_context(|| format!("reading {}", path.display()))?;
        // The first record of this block that the sampling keeps.
        let mut r = (step - first % step) % step;
        while r < records {
            let rec = &bytes[r * v.stride..(r + 1) * v.stride];
            let at = |p: (Scalar, usize)| p.0.read(&rec[p.1..]);
            xyz.push([at(x) as f32, at(y) as f32, at(z) as f32]);
            if let Some([cr, cg, cb]) = colour {
                rgb_read.push([at(cr), at(cg), at(cb)]);
            }
            if let (Some(c), Some(p)) = (conf.as_mut(), conf_p) {
                c.push(at(p) as f32);
            }
            if let (Some(f), Some(p)) = (frame.as_mut(), frame_p) {
                let value = at(p);
                if value < 0.0 || value.fract() != 0.0 {
                    bail!("{name}: a vertex's frame is {value}, not a frame index");
                }
                f.push(value as u32);
            }
            r += step;
        }
        first += records;
    }
    let rgb = match colour {
        Some([r, ..]) => {
            let float = matches!(r.0, Scalar::F32 | Scalar::F64)
                && rgb_read.iter().all(|c| c.iter().all(|&v| v <= 1.0));
            let to_u8 = |c: f64| {
                let c = if float { c * 255.0 } else { c };
                c.round().clamp(0.0, 255.0) as u8
            };
            rgb_read
                .iter()
                .map(|c| [to_u8(c[0]), to_u8(c[1]), to_u8(c[2])])
                .collect()
        }
        None => vec![[200, 200, 200]; kept],
    };
    Ok(Points {
        xyz,
        rgb,
        conf,
        frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PLY of `n` vertices: float x y z, uchar colours, float confidence, int frame.
    fn write_ply(path: &Path, n: usize) {
        let mut b = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
             property float confidence\nproperty int frame\nend_header\n"
        )
        .into_bytes();
        for i in 0..n {
            for v in [i as f32, -(i as f32) * 0.5, 1.0 / (i as f32 + 1.0)] {
                b.extend_from_slice(&v.to_le_bytes());
            }
            b.extend_from_slice(&[(i % 251) as u8, (i % 7) as u8, 255]);
            b.extend_from_slice(&(i as f32 * 0.25).to_le_bytes());
            b.extend_from_slice(&((i / 3) as i32).to_le_bytes());
        }
        std::fs::write(path, b).unwrap();
    }

    #[test]
    fn a_sampled_read_keeps_every_kth_vertex_across_blocks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("points.ply");
        // More vertices than one block holds, and not a multiple of it or of the step.
        let n = 2 * RECORDS_PER_READ + 12_345;
        write_ply(&path, n);
        let all = read_ply(&path).unwrap();
        assert_eq!(all.len(), n);
        for i in [0, 1, RECORDS_PER_READ - 1, RECORDS_PER_READ, n - 1] {
            assert_eq!(
                all.xyz[i],
                [i as f32, -(i as f32) * 0.5, 1.0 / (i as f32 + 1.0)]
            );
            assert_eq!(all.rgb[i], [(i % 251) as u8, (i % 7) as u8, 255]);
            assert_eq!(all.conf.as_ref().unwrap()[i], i as f32 * 0.25);
            assert_eq!(all.frame.as_ref().unwrap()[i], (i / 3) as u32);
        }
        for max in [1, 1000, n - 1, n, n + 5] {
            let some = read_ply_sampled(&path, Some(max)).unwrap();
            let step = n.div_ceil(max);
            assert_eq!(some.len(), n.div_ceil(step), "max {max}");
            assert!(some.len() <= max);
            for (k, p) in some.xyz.iter().enumerate() {
                assert_eq!(*p, all.xyz[k * step], "max {max}, kept vertex {k}");
            }
            let (c, f) = (some.conf.unwrap(), some.frame.unwrap());
            for k in 0..some.rgb.len() {
                assert_eq!(some.rgb[k], all.rgb[k * step]);
                assert_eq!(c[k], all.conf.as_ref().unwrap()[k * step]);
                assert_eq!(f[k], all.frame.as_ref().unwrap()[k * step]);
            }
        }
        // A file cut short inside the vertices is refused before anything is read.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let err = read_ply(&path).unwrap_err().to_string();
        assert!(err.contains("is truncated"), "{err}");
    }
}
