//! Output files: each command writes the formats named here, chosen by the output's extension. An extension
//! that names a format the command does not write is an error before anything is written (one line, exit 1);
//! an output without an extension (`/dev/null`, a name without a dot) gets the command's first format.

use std::path::Path;

/// `export --out`, `replay --export` without `--character`: the performer's take.
pub const TAKE_EXPORT: &[&str] = &["bvh", "fbx"];
/// `retarget --out`, `replay --character … --export`, `run`/`demo --export`: a take on a character.
pub const CHARACTER_EXPORT: &[&str] = &["glb", "gltf", "bvh", "fbx", "vrm"];
/// `synth --out`, `replay --out`, `run`/`demo --record`: takes.
pub const TAKE: &[&str] = &["mcap"];
/// `calibrate --out`: a glove calibration.
pub const CALIBRATION: &[&str] = &["json"];

/// The output's format (its lower-cased extension, or `formats[0]` when it has none), or an error naming the
/// file, the flag and the formats it takes.
pub fn check(path: &Path, formats: &[&'static str], flag: &str) -> anyhow::Result<&'static str> {
    let Some(ext) = path.extension() else {
        return Ok(formats[0]);
    };
    let ext = ext.to_string_lossy().to_ascii_lowercase();
    if let Some(f) = formats.iter().find(|f| **f == ext) {
        return Ok(f);
    }
    anyhow::bail!(
        "{}: {flag} writes {}; .{ext} is not a format mocapd writes there",
        path.display(),
        list(formats)
    )
}

/// `.a, .b or .c`.
pub fn list(formats: &[&str]) -> String {
    let dotted: Vec<String> = formats.iter().map(|f| format!(".{f}")).collect();
    match dotted.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => dotted.join(""),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions_pick_a_format_or_fail() {
        let cases: &[(&str, &[&'static str], Option<&str>)] = &[
            ("a.bvh", TAKE_EXPORT, Some("bvh")),
            ("a.FBX", TAKE_EXPORT, Some("fbx")),
            ("a.glb", TAKE_EXPORT, None),
            ("a.glb", CHARACTER_EXPORT, Some("glb")),
            ("a.obj", CHARACTER_EXPORT, None),
            ("/dev/null", TAKE, Some("mcap")),
            ("take.mcap", TAKE, Some("mcap")),
            ("take.bvh", TAKE, None),
            ("g.json", CALIBRATION, Some("json")),
            ("g.toml", CALIBRATION, None),
        ];
        for (path, formats, want) in cases {
            let got = check(Path::new(path), formats, "--out");
            match want {
                Some(w) => assert_eq!(got.unwrap(), *w, "{path}"),
                None => {
                    let e = got.unwrap_err().to_string();
                    assert!(e.starts_with(path) && e.contains(&list(formats)), "{e}");
                }
            }
        }
        assert_eq!(list(CHARACTER_EXPORT), ".glb, .gltf, .bvh, .fbx or .vrm");
        assert_eq!(list(TAKE), ".mcap");
    }
}
