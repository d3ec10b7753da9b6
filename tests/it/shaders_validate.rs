//! Every WGSL file in `shaders/` parses and validates with naga (the same front end wgpu uses),
//! so a broken shader fails here with its message instead of at a first dispatch.
use std::path::PathBuf;

#[test]
fn every_shader_parses_and_validates() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no shaders in {}", dir.display());
    let mut failures = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).unwrap();
        let module = match naga::front::wgsl::parse_str(&src) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!(
                    "{}: parse error\n{}",
                    f.display(),
                    e.emit_to_string(&src)
                ));
                continue;
            }
        };
        let mut v = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        );
        if let Err(e) = v.validate(&module) {
            failures.push(format!(
                "{}: validation error\n{}",
                f.display(),
                e.emit_to_string(&src)
            ));
        }
        eprintln!("validated {}", f.display());
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
