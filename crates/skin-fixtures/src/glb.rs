//! Writing a [`Mesh`] as a binary glTF 2.0 (`.glb`): one mesh, one primitive per skin/non-skin
//! primitive of the input, POSITION, NORMAL, TEXCOORD_0 and u32 indices. The project writes its
//! own fixtures, demo frames and deformation sequences with it; any glTF reader (and
//! `skin_core::mesh::load_gltf`) reads them back.

use serde_json::json;
use skin_core::mesh::Mesh;
use skin_core::SkinError;
use std::path::Path;

fn push_f32s(bin: &mut Vec<u8>, vals: impl Iterator<Item = f32>) {
    for v in vals {
        bin.extend_from_slice(&v.to_le_bytes());
    }
}

/// Encode the mesh as .glb bytes.
pub fn encode_glb(mesh: &Mesh) -> Vec<u8> {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut primitives = Vec::new();
    let mut materials = Vec::new();
    let mut view = |bin: &mut Vec<u8>, start: usize, target: u32| {
        let v = json!({"buffer": 0, "byteOffset": start, "byteLength": bin.len() - start, "target": target});
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(v);
        views.len() - 1
    };
    for prim in &mesh.primitives {
        let vr = prim.first_vertex as usize..(prim.first_vertex + prim.vertex_count) as usize;
        let pos = &mesh.positions[vr.clone()];
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in pos {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        let s = bin.len();
        push_f32s(&mut bin, pos.iter().flat_map(|p| p.to_array()));
        let pv = view(&mut bin, s, 34962);
        let s = bin.len();
        push_f32s(
            &mut bin,
            mesh.normals[vr.clone()].iter().flat_map(|p| p.to_array()),
        );
        let nv = view(&mut bin, s, 34962);
        let s = bin.len();
        push_f32s(
            &mut bin,
            mesh.uvs[vr.clone()].iter().flat_map(|p| p.to_array()),
        );
        let tv = view(&mut bin, s, 34962);
        let s = bin.len();
        let tr = prim.first_triangle as usize..(prim.first_triangle + prim.triangle_count) as usize;
        for t in &mesh.triangles[tr] {
            for &i in t {
                bin.extend_from_slice(&(i - prim.first_vertex).to_le_bytes());
            }
        }
        let iv = view(&mut bin, s, 34963);
        let n = pos.len();
        let a0 = accessors.len();
        accessors.push(json!({"bufferView": pv, "componentType": 5126, "count": n, "type": "VEC3", "min": lo, "max": hi}));
        accessors
            .push(json!({"bufferView": nv, "componentType": 5126, "count": n, "type": "VEC3"}));
        accessors
            .push(json!({"bufferView": tv, "componentType": 5126, "count": n, "type": "VEC2"}));
        accessors.push(json!({"bufferView": iv, "componentType": 5125, "count": prim.triangle_count * 3, "type": "SCALAR"}));
        materials.push(json!({"name": prim.material_name}));
        primitives.push(json!({
            "attributes": {"POSITION": a0, "NORMAL": a0 + 1, "TEXCOORD_0": a0 + 2},
            "indices": a0 + 3,
            "material": materials.len() - 1,
        }));
    }
    let name = mesh
        .primitives
        .first()
        .map(|p| p.mesh_name.clone())
        .unwrap_or_default();
    let doc = json!({
        "asset": {"version": "2.0", "generator": "skin-core glb writer"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": name, "primitives": primitives}],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len()}],
    });
    glb_container(&doc, &bin)
}

/// A .glb container: the JSON document and the binary chunk, each padded to 4 bytes.
pub fn glb_container(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut js = serde_json::to_vec(doc).unwrap_or_default();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// A .glb with its JSON chunk passed through `edit` (the binary chunk unchanged): how tools and
/// tests make a variant of a file, e.g. one with an attribute removed. None if `bytes` is not a
/// .glb with a JSON chunk first.
pub fn edit_glb_json(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Option<Vec<u8>> {
    if bytes.len() < 20 || &bytes[0..4] != b"glTF" || &bytes[16..20] != b"JSON" {
        return None;
    }
    let jlen = u32::from_le_bytes(bytes[12..16].try_into().ok()?) as usize;
    let mut doc: serde_json::Value = serde_json::from_slice(bytes.get(20..20 + jlen)?).ok()?;
    edit(&mut doc);
    let mut js = serde_json::to_vec(&doc).ok()?;
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let rest = &bytes[20 + jlen..];
    let mut out = Vec::with_capacity(20 + js.len() + rest.len());
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((20 + js.len() + rest.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(rest);
    Some(out)
}

/// Write the mesh as a .glb, atomically.
pub fn write_glb(mesh: &Mesh, path: &Path) -> Result<(), SkinError> {
    skin_core::atomic::write_atomic(path, &encode_glb(mesh))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes;
    use skin_core::scene::SkinSelection;

    #[test]
    fn written_glb_reads_back_identically() {
        let m = shapes::uv_sphere(2.0, 12, 6);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.glb");
        write_glb(&m, &p).unwrap();
        let (back, _) = skin_core::mesh::load_gltf(&p, &SkinSelection::default()).unwrap();
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.uvs, m.uvs);
        assert_eq!(back.triangles, m.triangles);
        for (a, b) in back.normals.iter().zip(&m.normals) {
            assert!((*a - *b).length() < 1e-6);
        }
    }
}
