//! Hostile glTF/GLB characters: bad accessors, buffers, URIs and skins through every command that loads a character.

use super::fuzz::MESH_BAD_POSITION;
use super::*;
use std::path::Path;

fn character_commands(f: &Path) -> Vec<Vec<String>> {
    let f = f.to_str().unwrap();
    let take = small_take().to_str().unwrap().to_owned();
    vec![
        args(&[
            "retarget",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--character",
            f,
            "--out",
            &out("c.glb"),
        ]),
        args(&[
            "replay",
            &take,
            "--character",
            f,
            "--export",
            &out("c2.glb"),
        ]),
        args(&["eval", &take, "--character", f]),
    ]
}

fn b64(data: &[u8]) -> String {
    const B: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            s.push(if k <= c.len() {
                B[((n >> (18 - 6 * k)) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    s
}

/// A two-joint skinned glTF whose inverse bind matrix accessor and node tree are given.
fn skinned_gltf(accessor: &str, buffer_bytes: usize, nodes: &str) -> String {
    let buf = vec![0u8; buffer_bytes];
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
"nodes":{nodes},
"skins":[{{"joints":[0,1],"inverseBindMatrices":0}}],
"accessors":[{accessor}],
"bufferViews":[{{"buffer":0,"byteLength":{buffer_bytes}}}],
"buffers":[{{"byteLength":{buffer_bytes},"uri":"data:application/octet-stream;base64,{}"}}]}}"#,
        b64(&buf)
    )
}

/// The document with its buffer's data URI replaced by `uri`.
fn with_uri(doc: String, uri: &str) -> Vec<u8> {
    let start = doc.find("\"uri\":\"").unwrap() + 7;
    let end = start + doc[start..].find('"').unwrap();
    format!("{}{uri}{}", &doc[..start], &doc[end..]).into_bytes()
}

const TWO_NODES: &str =
    r#"[{"name":"hips","children":[1]},{"name":"spine","translation":[0,1,0]}]"#;
const MAT4_2: &str = r#"{"bufferView":0,"componentType":5126,"count":2,"type":"MAT4"}"#;

fn glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |n: usize| (4 - n % 4) % 4;
    let jl = json.len() + pad(json.len());
    let bl = bin.len() + pad(bin.len());
    let total = 12 + 8 + jl + if bin.is_empty() { 0 } else { 8 + bl };
    let mut v = Vec::new();
    v.extend_from_slice(b"glTF");
    v.extend_from_slice(&2u32.to_le_bytes());
    v.extend_from_slice(&(total as u32).to_le_bytes());
    v.extend_from_slice(&(jl as u32).to_le_bytes());
    v.extend_from_slice(b"JSON");
    v.extend_from_slice(json);
    v.extend(std::iter::repeat_n(b' ', pad(json.len())));
    if !bin.is_empty() {
        v.extend_from_slice(&(bl as u32).to_le_bytes());
        v.extend_from_slice(b"BIN\0");
        v.extend_from_slice(bin);
        v.extend(std::iter::repeat_n(0, pad(bin.len())));
    }
    v
}

fn hostile_gltf() -> Vec<(String, &'static str, Vec<u8>)> {
    let good = std::fs::read(character("RiggedSimple.glb")).unwrap();
    let mut v: Vec<(String, &'static str, Vec<u8>)> = vec![
        ("empty".into(), "glb", vec![]),
        ("empty .gltf".into(), "gltf", vec![]),
        ("wrong magic".into(), "glb", {
            let mut b = good.clone();
            b[..4].copy_from_slice(b"glTX");
            b
        }),
        ("GLB chunk length 2^32-1".into(), "glb", {
            let mut b = good.clone();
            b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
            b
        }),
        ("GLB total length 2^32-1".into(), "glb", {
            let mut b = good.clone();
            b[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
            b
        }),
        (
            "non-UTF-8 JSON".into(),
            "gltf",
            b"{\"asset\":{\"version\":\"2.0\xff\"}}".to_vec(),
        ),
        ("JSON nested 100000 deep".into(), "gltf", {
            let mut s = "{\"asset\":{\"version\":\"2.0\"},\"extras\":".to_string();
            s.push_str(&"[".repeat(100_000));
            s.push_str(&"]".repeat(100_000));
            s.push('}');
            s.into_bytes()
        }),
        (
            "not glTF 2.0".into(),
            "gltf",
            br#"{"asset":{"version":"1.0"}}"#.to_vec(),
        ),
        ("accessor count 2^31, 128-byte buffer".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2147483648,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor count 2^31 in a GLB".into(), "glb", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2147483648,"type":"MAT4"}"#;
            let json = format!(
                r#"{{"asset":{{"version":"2.0"}},"nodes":{TWO_NODES},"skins":[{{"joints":[0,1],"inverseBindMatrices":0}}],"accessors":[{acc}],"bufferViews":[{{"buffer":0,"byteLength":128}}],"buffers":[{{"byteLength":128}}]}}"#
            );
            glb(json.as_bytes(), &[0u8; 128])
        }),
        ("accessor count 0".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":0,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor SCALAR for matrices".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2,"type":"SCALAR"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor offset past the view".into(), "gltf", {
            let acc = r#"{"bufferView":0,"byteOffset":4000000000,"componentType":5126,"count":2,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("buffer view longer than its buffer".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(
                    r#""bufferViews":[{"buffer":0,"byteLength":128"#,
                    r#""bufferViews":[{"buffer":0,"byteLength":1099511627776"#,
                    1,
                )
                .into_bytes()
        }),
        ("buffer byteLength 2^40, 128 bytes given".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(
                    r#""buffers":[{"byteLength":128"#,
                    r#""buffers":[{"byteLength":1099511627776"#,
                    1,
                )
                .into_bytes()
        }),
        ("node cycle".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[1]},{"name":"b","children":[0]}]"#,
            )
            .into_bytes()
        }),
        ("node its own child".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[0,1]},{"name":"b"}]"#,
            )
            .into_bytes()
        }),
        ("node with two parents".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[1,2]},{"name":"b","children":[2]},{"name":"c"}]"#,
            )
            .into_bytes()
        }),
        ("node chain 100000 deep".into(), "gltf", {
            let mut nodes = String::from("[");
            for i in 0..100_000 {
                if i > 0 {
                    nodes.push(',');
                }
                if i + 1 < 100_000 {
                    nodes.push_str(&format!(r#"{{"children":[{}]}}"#, i + 1));
                } else {
                    nodes.push_str("{}");
                }
            }
            nodes.push(']');
            format!(r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":{nodes}}}"#).into_bytes()
        }),
        ("child index out of range".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, r#"[{"name":"a","children":[7]},{"name":"b"}]"#).into_bytes()
        }),
        (
            "external buffer /dev/zero".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "/dev/zero"),
        ),
        (
            "external buffer missing".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "missing.bin"),
        ),
        (
            "external buffer a directory".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "/"),
        ),
        ("bad base64".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(";base64,", ";base64,!!!!", 1)
                .into_bytes()
        }),
        ("translation 1e39".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, &TWO_NODES.replace("[0,1,0]", "[0,1e39,0]")).into_bytes()
        }),
        // Found by the gltf_character fuzzer: gltf-json's validation indexed the accessors with
        // the POSITION attribute before checking it (a panic inside `gltf::Gltf::from_slice`).
        (
            "mesh POSITION accessor out of range".into(),
            "gltf",
            MESH_BAD_POSITION.as_bytes().to_vec(),
        ),
        ("number 1e999".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, &TWO_NODES.replace("[0,1,0]", "[0,1e999,0]")).into_bytes()
        }),
    ];
    for (label, bytes) in cuts(&good) {
        v.push((label, "glb", bytes));
    }
    v
}

#[test]
fn hostile_characters_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, ext, bytes)) in hostile_gltf().into_iter().enumerate() {
        let f = write(&format!("bad{i}.{ext}"), &bytes);
        problems.extend(expect_error(
            &format!("glTF {label}"),
            &f,
            &character_commands(&f),
        ));
    }
    report(problems);
}
