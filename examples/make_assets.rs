//! Renders the sample photos in `assets/sample/` (a small textured scene seen from an arc of
//! viewpoints), so the README's commands have inputs without shipping third-party images.
//! Run: `cargo run --example make_assets`. `-- N DIR` renders N views of the same arc into DIR
//! instead (distinct frames for scaling benchmarks).

use glam::DVec3;

struct Sphere {
    c: DVec3,
    r: f64,
    col: [f64; 3],
}

fn hash(x: i64, y: i64) -> f64 {
    let mut h =
        (x as u64).wrapping_mul(0x9E3779B97F4A7C15) ^ (y as u64).wrapping_mul(0xC2B2AE3D27D4EB4F);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58476D1CE4E5B9);
    h ^= h >> 29;
    (h % 1000) as f64 / 1000.0
}

fn shade(o: DVec3, d: DVec3, spheres: &[Sphere]) -> [f64; 3] {
    let light = DVec3::new(-0.4, 1.0, -0.3).normalize();
    let mut best = f64::INFINITY;
    let mut hit: Option<(DVec3, DVec3, [f64; 3])> = None;
    for s in spheres {
        let oc = o - s.c;
        let b = oc.dot(d);
        let c = oc.dot(oc) - s.r * s.r;
        let disc = b * b - c;
        if disc > 0.0 {
            let t = -b - disc.sqrt();
            if t > 1e-3 && t < best {
                best = t;
                let p = o + d * t;
                let n = (p - s.c).normalize();
                // Latitude stripes give the spheres texture to match across views.
                let stripe = if ((n.y * 6.0).floor() as i64) % 2 == 0 {
                    1.0
                } else {
                    0.7
                };
                hit = Some((
                    p,
                    n,
                    [s.col[0] * stripe, s.col[1] * stripe, s.col[2] * stripe],
                ));
            }
        }
    }
    // Ground plane y = 0 with a noisy checker texture.
    if d.y < -1e-6 {
        let t = -o.y / d.y;
        if t > 1e-3 && t < best {
            best = t;
            let p = o + d * t;
            let (cx, cz) = ((p.x * 2.0).floor() as i64, (p.z * 2.0).floor() as i64);
            let base = if (cx + cz) % 2 == 0 { 0.85 } else { 0.35 };
            let n = 0.15 * hash((p.x * 16.0).floor() as i64, (p.z * 16.0).floor() as i64);
            hit = Some((p, DVec3::Y, [base + n, base * 0.9 + n, base * 0.75 + n]));
        }
    }
    // Back wall z = 4 with coloured tiles.
    if d.z > 1e-6 {
        let t = (4.0 - o.z) / d.z;
        if t > 1e-3 && t < best {
            let p = o + d * t;
            let (cx, cy) = ((p.x * 1.5).floor() as i64, (p.y * 1.5).floor() as i64);
            let h = hash(cx, cy);
            hit = Some((
                p,
                -DVec3::Z,
                [
                    0.3 + 0.6 * h,
                    0.4 + 0.4 * hash(cy, cx),
                    0.5 + 0.3 * (1.0 - h),
                ],
            ));
        }
    }
    match hit {
        None => [0.6, 0.75, 0.95],
        Some((p, n, col)) => {
            let mut lit = n.dot(light).max(0.0);
            // Hard shadows from the spheres.
            for s in spheres {
                let oc = p + n * 1e-3 - s.c;
                let b = oc.dot(light);
                let c = oc.dot(oc) - s.r * s.r;
                if b * b - c > 0.0 && -b - (b * b - c).sqrt() > 0.0 {
                    lit *= 0.3;
                }
            }
            let k = 0.35 + 0.65 * lit;
            [col[0] * k, col[1] * k, col[2] * k]
        }
    }
}

fn main() {
    let spheres = [
        Sphere {
            c: DVec3::new(0.0, 0.6, 1.5),
            r: 0.6,
            col: [0.9, 0.25, 0.2],
        },
        Sphere {
            c: DVec3::new(-1.3, 0.4, 2.2),
            r: 0.4,
            col: [0.2, 0.7, 0.3],
        },
        Sphere {
            c: DVec3::new(1.2, 0.5, 2.5),
            r: 0.5,
            col: [0.25, 0.35, 0.9],
        },
    ];
    let (w, h) = (224u32, 168u32);
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args
        .first()
        .map_or(8, |v| v.parse().expect("N: a number of views"));
    let out = match args.get(1) {
        Some(d) => std::path::PathBuf::from(d),
        None => std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sample"),
    };
    std::fs::create_dir_all(&out).unwrap();
    let target = DVec3::new(0.0, 0.5, 2.0);
    for i in 0..n {
        let a = -0.6 + 1.2 * i as f64 / (n - 1) as f64;
        let eye = target + DVec3::new(a.sin() * 3.5, 1.2 + 0.2 * (i % 2) as f64, -a.cos() * 3.5);
        let fwd = (target - eye).normalize();
        let right = fwd.cross(DVec3::Y).normalize() * -1.0;
        let up = right.cross(fwd) * -1.0;
        let f = 0.9 * w as f64;
        let mut img = image::RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                // 2×2 supersampling keeps edges photo-like rather than aliased.
                let mut acc = [0.0; 3];
                for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let u = (x as f64 + sx - w as f64 / 2.0) / f;
                    let v = (y as f64 + sy - h as f64 / 2.0) / f;
                    let d = (fwd + right * u - up * v).normalize();
                    let c = shade(eye, d, &spheres);
                    for k in 0..3 {
                        acc[k] += c[k] / 4.0;
                    }
                }
                img.put_pixel(
                    x,
                    y,
                    image::Rgb(acc.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)),
                );
            }
        }
        img.save(out.join(format!("view_{i}.png"))).unwrap();
    }
    println!("wrote {n} views to {}", out.display());
}
