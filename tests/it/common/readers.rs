//! Readers of what the exporters write (binary PLY, COLMAP text and binary, `.npy`), written from
//! the formats rather than from the library's writers, so that a writer's mistake cannot cancel
//! out in a round trip.

use std::path::Path;

pub struct PlyVertex {
    pub xyz: [f32; 3],
    pub rgb: [u8; 3],
    pub conf: f32,
    pub frame: u32,
}

pub fn read_ply(path: &Path) -> Vec<PlyVertex> {
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let hdr_end = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = std::str::from_utf8(&bytes[..hdr_end]).unwrap();
    let mut lines = header.lines();
    assert_eq!(lines.next(), Some("ply"));
    assert_eq!(lines.next(), Some("format binary_little_endian 1.0"));
    let mut count = None;
    let mut props = Vec::new();
    for l in lines {
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.as_slice() {
            ["element", "vertex", n] => count = Some(n.parse::<usize>().unwrap()),
            ["element", other, ..] => panic!("unexpected element {other}"),
            ["property", ty, name] => props.push((ty.to_string(), name.to_string())),
            _ => {}
        }
    }
    let expect: Vec<(String, String)> = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
        ("float", "confidence"),
        ("uint", "frame"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(props, expect);
    let n = count.unwrap();
    let body = &bytes[hdr_end..];
    assert_eq!(body.len(), n * 23, "PLY body size");
    let f32_at = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    (0..n)
        .map(|i| {
            let o = i * 23;
            PlyVertex {
                xyz: [f32_at(o), f32_at(o + 4), f32_at(o + 8)],
                rgb: [body[o + 12], body[o + 13], body[o + 14]],
                conf: f32_at(o + 15),
                frame: u32::from_le_bytes(body[o + 19..o + 23].try_into().unwrap()),
            }
        })
        .collect()
}

#[derive(Debug, PartialEq)]
pub struct CCam {
    pub id: u32,
    pub model: String,
    pub w: u64,
    pub h: u64,
    pub params: Vec<f64>,
}

#[derive(Debug, PartialEq)]
pub struct CImg {
    pub id: u32,
    pub q: [f64; 4],
    pub t: [f64; 3],
    pub cam: u32,
    pub name: String,
    pub pts: Vec<(f64, f64, i64)>,
}

#[derive(Debug, PartialEq)]
pub struct CPt {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub err: f64,
    pub track: Vec<(u32, u32)>,
}

#[derive(Debug, PartialEq)]
pub struct CModel {
    pub cams: Vec<CCam>,
    pub imgs: Vec<CImg>,
    pub pts: Vec<CPt>,
}

fn data_lines(text: &str) -> Vec<&str> {
    text.lines().filter(|l| !l.starts_with('#')).collect()
}

pub fn read_colmap_text(dir: &Path) -> CModel {
    let cams = data_lines(&std::fs::read_to_string(dir.join("cameras.txt")).unwrap())
        .into_iter()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            CCam {
                id: w[0].parse().unwrap(),
                model: w[1].to_string(),
                w: w[2].parse().unwrap(),
                h: w[3].parse().unwrap(),
                params: w[4..].iter().map(|x| x.parse().unwrap()).collect(),
            }
        })
        .collect();
    // Two lines per image; the second may be empty and must not be skipped.
    let images_txt = std::fs::read_to_string(dir.join("images.txt")).unwrap();
    let il = data_lines(&images_txt);
    assert_eq!(il.len() % 2, 0, "images.txt needs two lines per image");
    let imgs = il
        .chunks(2)
        .map(|c| {
            let w: Vec<&str> = c[0].split_whitespace().collect();
            assert_eq!(w.len(), 10, "image line {:?}", c[0]);
            let f = |i: usize| w[i].parse::<f64>().unwrap();
            let p: Vec<&str> = c[1].split_whitespace().collect();
            assert_eq!(p.len() % 3, 0);
            CImg {
                id: w[0].parse().unwrap(),
                q: [f(1), f(2), f(3), f(4)],
                t: [f(5), f(6), f(7)],
                cam: w[8].parse().unwrap(),
                name: w[9].to_string(),
                pts: p
                    .chunks(3)
                    .map(|t| {
                        (
                            t[0].parse().unwrap(),
                            t[1].parse().unwrap(),
                            t[2].parse().unwrap(),
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    let pts = data_lines(&std::fs::read_to_string(dir.join("points3D.txt")).unwrap())
        .into_iter()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            let f = |i: usize| w[i].parse::<f64>().unwrap();
            let b = |i: usize| w[i].parse::<u8>().unwrap();
            assert_eq!((w.len() - 8) % 2, 0);
            CPt {
                id: w[0].parse().unwrap(),
                xyz: [f(1), f(2), f(3)],
                rgb: [b(4), b(5), b(6)],
                err: f(7),
                track: w[8..]
                    .chunks(2)
                    .map(|t| (t[0].parse().unwrap(), t[1].parse().unwrap()))
                    .collect(),
            }
        })
        .collect();
    CModel { cams, imgs, pts }
}

struct Cursor<'a>(&'a [u8]);
impl Cursor<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take(8).try_into().unwrap())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take(8).try_into().unwrap())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take(4).try_into().unwrap())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take(8).try_into().unwrap())
    }
    fn u8(&mut self) -> u8 {
        self.take(1)[0]
    }
}

/// COLMAP's binary layout, as `read_write_model.py` reads it.
pub fn read_colmap_bin(dir: &Path) -> CModel {
    let cb = std::fs::read(dir.join("cameras.bin")).unwrap();
    let mut c = Cursor(&cb);
    let cams = (0..c.u64())
        .map(|_| {
            let id = c.i32() as u32;
            let model = c.i32();
            assert_eq!(model, 1, "PINHOLE model id");
            CCam {
                id,
                model: "PINHOLE".into(),
                w: c.u64(),
                h: c.u64(),
                params: (0..4).map(|_| c.f64()).collect(),
            }
        })
        .collect();
    assert!(c.0.is_empty());
    let ib = std::fs::read(dir.join("images.bin")).unwrap();
    let mut c = Cursor(&ib);
    let imgs = (0..c.u64())
        .map(|_| {
            let id = c.i32() as u32;
            let q = [c.f64(), c.f64(), c.f64(), c.f64()];
            let t = [c.f64(), c.f64(), c.f64()];
            let cam = c.i32() as u32;
            let mut name = Vec::new();
            loop {
                let b = c.u8();
                if b == 0 {
                    break;
                }
                name.push(b);
            }
            let n = c.u64();
            let pts = (0..n).map(|_| (c.f64(), c.f64(), c.i64())).collect();
            CImg {
                id,
                q,
                t,
                cam,
                name: String::from_utf8(name).unwrap(),
                pts,
            }
        })
        .collect();
    assert!(c.0.is_empty());
    let pb = std::fs::read(dir.join("points3D.bin")).unwrap();
    let mut c = Cursor(&pb);
    let pts = (0..c.u64())
        .map(|_| {
            let id = c.u64();
            let xyz = [c.f64(), c.f64(), c.f64()];
            let rgb = [c.u8(), c.u8(), c.u8()];
            let err = c.f64();
            let n = c.u64();
            let track = (0..n).map(|_| (c.i32() as u32, c.i32() as u32)).collect();
            CPt {
                id,
                xyz,
                rgb,
                err,
                track,
            }
        })
        .collect();
    assert!(c.0.is_empty());
    CModel { cams, imgs, pts }
}

pub fn read_npy(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!((10 + hl) % 64, 0, "npy header alignment");
    let h = std::str::from_utf8(&b[10..10 + hl]).unwrap();
    assert!(h.ends_with('\n'));
    assert!(
        h.contains("'descr': '<f4'") && h.contains("'fortran_order': False"),
        "{h}"
    );
    let s = &h[h.find("'shape': (").unwrap() + 10..];
    let s = &s[..s.find(')').unwrap()];
    let shape: Vec<usize> = s
        .split(',')
        .map(str::trim)
        .filter(|x| !x.is_empty())
        .map(|x| x.parse().unwrap())
        .collect();
    let data: Vec<f32> = b[10 + hl..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>());
    (shape, data)
}
