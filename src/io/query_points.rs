//! Query points as a user writes them: `x,y;x,y;…` on the command line, or a file with one
//! `x,y` (or `x y`) pair per line (`#` starts a comment), or a JSON list of `[x, y]` pairs.

use std::path::Path;

use anyhow::{Context, Result, bail};

/// Parses `x,y;x,y;…`.
pub fn parse_inline(spec: &str) -> Result<Vec<[f32; 2]>> {
    let mut out = Vec::new();
    for (i, item) in spec.split(';').enumerate() {
        let item = item.trim();
        if item.is_empty() {
            continue;
        }
        out.push(pair(item).with_context(|| format!("query point {i} ({item:?})"))?);
    }
    Ok(out)
}

fn pair(item: &str) -> Result<[f32; 2]> {
    let parts: Vec<&str> = item
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .collect();
    if parts.len() != 2 {
        bail!("expected two numbers \"x,y\"");
    }
    let num = |s: &str| -> Result<f32> {
        s.parse::<f32>()
            .with_context(|| format!("{s:?} is not a number"))
    };
    Ok([num(parts[0])?, num(parts[1])?])
}

/// Reads a points file: JSON (`[[x, y], …]`) when it starts with `[`, else one pair per line.
pub fn read_file(path: &Path) -> Result<Vec<[f32; 2]>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if text.trim_start().starts_with('[') {
        let v: Vec<Vec<f64>> = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a JSON list of [x, y] pairs", path.display()))?;
        return v
            .iter()
            .enumerate()
            .map(|(i, p)| match p.as_slice() {
                [x, y] => Ok([*x as f32, *y as f32]),
                _ => bail!("{}: entry {i} is not an [x, y] pair", path.display()),
            })
            .collect();
    }
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        out.push(pair(line).with_context(|| format!("{} line {}", path.display(), n + 1))?);
    }
    Ok(out)
}

/// `--points`: a file when one exists at that path, else the inline form.
pub fn from_arg(arg: &str) -> Result<Vec<[f32; 2]>> {
    let p = Path::new(arg);
    if p.is_file() {
        read_file(p)
    } else if arg.contains(',') || arg.contains(';') {
        parse_inline(arg)
    } else {
        bail!("query points {arg:?} are neither a file nor \"x,y;x,y;…\"")
    }
}

/// `n × n` points at the centres of an even grid over the rectangle `[x0, x1) × [y0, y1)`
/// (pixel-centre coordinates), row by row.
pub fn grid(n: usize, rect: [f64; 4]) -> Vec<[f32; 2]> {
    let [x0, y0, x1, y1] = rect;
    let mut out = Vec::with_capacity(n * n);
    for r in 0..n {
        for c in 0..n {
            let x = x0 + (x1 - x0) * (c as f64 + 0.5) / n as f64 - 0.5;
            let y = y0 + (y1 - y0) * (r as f64 + 0.5) / n as f64 - 0.5;
            out.push([x as f32, y as f32]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inline_points_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_inline("1,2; 3.5 ,4;").unwrap(),
            vec![[1.0, 2.0], [3.5, 4.0]]
        );
        let e = format!("{:#}", parse_inline("1,2;x,3").unwrap_err());
        assert!(
            e.contains("query point 1") && e.contains("\"x\" is not a number"),
            "{e}"
        );
        assert!(parse_inline("1,2,3").is_err());
        // NaN parses (the model's check names it); so does an empty list (also refused there).
        assert!(parse_inline("NaN,1").unwrap()[0][0].is_nan());
        assert!(parse_inline("").unwrap().is_empty());
    }

    #[test]
    fn point_files_parse_as_lines_or_json() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.txt");
        std::fs::write(&a, "# x y\n1 2\n3,4 # trailing\n\n").unwrap();
        assert_eq!(read_file(&a).unwrap(), vec![[1.0, 2.0], [3.0, 4.0]]);
        let b = dir.path().join("b.json");
        std::fs::write(&b, "[[1, 2], [3.25, 4]]").unwrap();
        assert_eq!(
            from_arg(b.to_str().unwrap()).unwrap(),
            vec![[1.0, 2.0], [3.25, 4.0]]
        );
        std::fs::write(&b, "[[1, 2, 3]]").unwrap();
        assert!(read_file(&b).unwrap_err().to_string().contains("entry 0"));
        assert!(from_arg("nofile").is_err());
    }

    #[test]
    fn a_grid_covers_the_rectangle_evenly() {
        let g = grid(2, [0.0, 0.0, 10.0, 20.0]);
        assert_eq!(g, vec![[2.0, 4.5], [7.0, 4.5], [2.0, 14.5], [7.0, 14.5]]);
    }
}
