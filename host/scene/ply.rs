//! PLY meshes (Stanford polygon files, ASCII and binary), read through `ply-rs-bw` wherever
//! an OBJ file is accepted (format: `docs/scene-format.md`, "PLY meshes").
//!
//! The `vertex` element gives positions (`x`, `y`, `z`) and, when present, texture
//! coordinates (`u`/`v`, `s`/`t` or `texture_u`/`texture_v`); the `face` element's list
//! (`vertex_indices` or `vertex_index`) gives polygons, fanned into triangles. Other
//! elements and properties (normals, colours, confidence) are ignored.

use glam::Vec3;

/// A PLY file's triangles: positions, triangles, and (u, v) per vertex or none.
pub(super) struct PlyMesh {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    pub uvs: Vec<[f32; 2]>,
}

/// Reads a PLY file's bytes; the error says what is wrong (the caller names the file).
pub(super) fn read_ply(bytes: &[u8]) -> Result<PlyMesh, String> {
    use ply_rs_bw::ply::{DefaultElement, Property};
    let parser = ply_rs_bw::parser::Parser::<DefaultElement>::new();
    let ply = parser.read_ply(&mut &bytes[..]).map_err(|e| format!("cannot parse PLY: {e}"))?;
    let Some(vertices) = ply.payload.get("vertex") else { return Err("has no vertex element".into()) };
    let scalar = |v: &DefaultElement, key: &str| v.get(key).and_then(Property::to_f32_lossy);
    let mut positions = Vec::with_capacity(vertices.len());
    for (i, v) in vertices.iter().enumerate() {
        match (scalar(v, "x"), scalar(v, "y"), scalar(v, "z")) {
            (Some(x), Some(y), Some(z)) => {
                let p = Vec3::new(x, y, z);
                if !p.is_finite() {
                    return Err(format!("vertex {i} has a non-finite position"));
                }
                positions.push(p);
            }
            _ => return Err(format!("vertex {i} lacks a numeric x, y or z")),
        }
    }
    let uv_keys = [("u", "v"), ("s", "t"), ("texture_u", "texture_v")];
    let uv_key =
        vertices.first().and_then(|v| uv_keys.into_iter().find(|(u, w)| v.contains_key(*u) && v.contains_key(*w)));
    let mut uvs = Vec::new();
    if let Some((u, w)) = uv_key {
        for (i, v) in vertices.iter().enumerate() {
            match (scalar(v, u), scalar(v, w)) {
                (Some(a), Some(b)) if a.is_finite() && b.is_finite() => uvs.push([a, b]),
                _ => return Err(format!("vertex {i} has a missing or non-finite texture coordinate")),
            }
        }
    }
    let count = positions.len();
    let mut indices = Vec::new();
    for (f, face) in ply.payload.get("face").map_or(&[][..], |v| v.as_slice()).iter().enumerate() {
        let list = face.get("vertex_indices").or_else(|| face.get("vertex_index"));
        let Some(list) = list.and_then(Property::to_u32_list) else {
            return Err(format!("face {f} has no vertex_indices list of non-negative integers"));
        };
        if let Some(&bad) = list.iter().find(|&&i| i as usize >= count) {
            return Err(format!("face {f} has vertex index {bad}, out of range: there are {count} vertices"));
        }
        for k in 2..list.len() {
            indices.push([list[0], list[k - 1], list[k]]);
        }
    }
    if indices.is_empty() {
        return Err("contains no triangles".into());
    }
    Ok(PlyMesh { positions, indices, uvs })
}

#[cfg(test)]
mod tests {
    use super::read_ply;

    const ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                         property float z\nproperty float u\nproperty float v\nelement face 1\n\
                         property list uchar int vertex_indices\nend_header\n\
                         0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n";

    #[test]
    fn ascii_quad_is_fanned() {
        let m = read_ply(ASCII.as_bytes()).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.indices, [[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.uvs[2], [1.0, 1.0]);
    }

    #[test]
    fn binary_little_endian() {
        let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\n\
                          property double y\nproperty double z\nelement face 1\n\
                          property list uchar uint vertex_index\nend_header\n"
            .to_vec();
        for p in [[0.0f64, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
            for c in p {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
        bytes.push(3);
        for i in [0u32, 1, 2] {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
        let m = read_ply(&bytes).unwrap();
        assert_eq!(m.indices, [[0, 1, 2]]);
        assert_eq!(m.positions[1].x, 1.0);
        assert!(m.uvs.is_empty());
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        let bad_index = ASCII.replace("4 0 1 2 3", "3 0 1 7");
        assert_eq!(
            read_ply(bad_index.as_bytes()).err().unwrap(),
            "face 0 has vertex index 7, out of range: there are 4 vertices"
        );
        let nan = ASCII.replace("1 0 0 1 0", "1 nan 0 1 0");
        assert!(read_ply(nan.as_bytes()).is_err());
        assert!(read_ply(b"ply\nformat ascii 1.0\nend_header\n").is_err());
        assert!(read_ply(b"not a ply").err().unwrap().starts_with("cannot parse PLY"));
        // Truncated: every prefix is an error, never a panic.
        for n in 0..ASCII.len() {
            let _ = read_ply(&ASCII.as_bytes()[..n]);
        }
    }
}
