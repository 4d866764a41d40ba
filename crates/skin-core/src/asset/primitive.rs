//! Reading one glTF primitive (attributes, indices, morph targets, skin weights) into the flat
//! [`Mesh`], and generating normal-map tangents where the file gives none.

use super::*;

/// Normal-map tangents of primitive `pi` from the UV derivatives of TEXCOORD set `set` (where the
/// file gives no TANGENT): per triangle dP/du, area weighted at its corners, made orthogonal to
/// the normal; w is the bitangent's handedness, as glTF's TANGENT defines it.
pub(super) fn generate_tangents(mesh: &mut Mesh, pi: usize, set: u32) {
    let p = &mesh.primitives[pi];
    let (v0, nv) = (p.first_vertex as usize, p.vertex_count as usize);
    let (t0, nt) = (p.first_triangle as usize, p.triangle_count as usize);
    let uv = |v: u32| {
        if set == 1 && !mesh.uv1.is_empty() {
            mesh.uv1[v as usize]
        } else {
            mesh.uvs[v as usize]
        }
    };
    let mut tacc = vec![Vec3::ZERO; nv];
    let mut bacc = vec![Vec3::ZERO; nv];
    for t in t0..t0 + nt {
        let [a, b, c] = mesh.triangles[t];
        let [pa, pb, pc] = mesh.triangle_positions(t);
        let (d1, d2) = (uv(b) - uv(a), uv(c) - uv(a));
        let det = d1.perp_dot(d2);
        if det.abs() <= f32::EPSILON {
            continue;
        }
        let (e1, e2) = (pb - pa, pc - pa);
        let tu = (e1 * d2.y - e2 * d1.y) / det;
        let tv = (e2 * d1.x - e1 * d2.x) / det;
        let w = 0.5 * e1.cross(e2).length();
        for v in [a, b, c] {
            let k = v as usize - v0;
            tacc[k] += tu.normalize_or_zero() * w;
            bacc[k] += tv.normalize_or_zero() * w;
        }
    }
    for k in 0..nv {
        let n = mesh.normals[v0 + k];
        let t = (tacc[k] - n * n.dot(tacc[k]))
            .try_normalize()
            .unwrap_or_else(|| n.any_orthonormal_vector());
        let w = if n.cross(t).dot(bacc[k]) < 0.0 {
            -1.0
        } else {
            1.0
        };
        mesh.normal_tangents[v0 + k] = t.extend(w);
    }
}

/// Read one primitive into `mesh` and return what posing it needs.
#[allow(clippy::too_many_arguments)]
pub(super) fn load_primitive(
    c: &Container,
    views: &Views,
    node_index: usize,
    node: &json::Node,
    mesh_json: &json::Mesh,
    prim: &json::mesh::Primitive,
    label: &str,
    mesh_name: &str,
    skin: Option<usize>,
    skins: &[SkinDef],
    selection: &SkinSelection,
    flip: bool,
    uses_uv1: bool,
    mesh: &mut Mesh,
) -> Result<PrimDef, SkinError> {
    use json::mesh::{Mode, Semantic};
    let err = |m: String| c.err(format!("{label}: {m}"));
    if prim.mode != Checked::Valid(Mode::Triangles) {
        return Err(err(format!(
            "mode {:?} is not supported; export triangles",
            prim.mode
        )));
    }
    let material_name = prim
        .material
        .and_then(|m| c.root.materials.get(m.value()))
        .and_then(|m| m.name.clone())
        .unwrap_or_default();
    let is_skin = selection.is_skin(mesh_name, &material_name);
    let attr = |s: Semantic| prim.attributes.get(&Checked::Valid(s)).map(|a| a.value());
    let pos_acc =
        attr(Semantic::Positions).ok_or_else(|| err("has no POSITION attribute".into()))?;
    let pos = vec3s(&views.floats(pos_acc, &format!("{label} POSITION"), &[3])?);
    let n = pos.len();
    if let Some(v) = pos.iter().position(|p| !p.is_finite()) {
        return Err(SkinError::BadVertex {
            primitive: label.to_string(),
            vertex: v,
            what: format!("position {} is not finite", pos[v]),
        }
        .in_file(&c.path));
    }
    let read_uv = |set: u32| -> Result<Option<Vec<Vec2>>, SkinError> {
        match attr(Semantic::TexCoords(set)) {
            Some(a) => {
                let f = views.floats(a, &format!("{label} TEXCOORD_{set}"), &[2])?;
                if f.count != n {
                    return Err(err(format!(
                        "TEXCOORD_{set} has {} entries for {n} positions",
                        f.count
                    )));
                }
                Ok(Some(f.data.chunks_exact(2).map(Vec2::from_slice).collect()))
            }
            None => Ok(None),
        }
    };
    let uvs = match read_uv(0)? {
        Some(u) => u,
        None if is_skin => {
            return Err(err("is skin but has no TEXCOORD_0; the UV cache needs a UV layout (unwrap it, or leave it out of [skin] in the scene file)".into()))
        }
        None => vec![Vec2::ZERO; n],
    };
    if is_skin {
        if let Some(v) = uvs.iter().position(|u| !u.is_finite()) {
            return Err(SkinError::BadVertex {
                primitive: label.to_string(),
                vertex: v,
                what: format!("TEXCOORD_0 {} is not finite", uvs[v]),
            }
            .in_file(&c.path));
        }
    }
    let uv1 = if uses_uv1 { read_uv(1)? } else { None };
    let read3 = |a: Option<usize>, what: &str| -> Result<Option<Vec<Vec3>>, SkinError> {
        match a {
            Some(a) => {
                let f = views.floats(a, &format!("{label} {what}"), &[3])?;
                if f.count != n {
                    return Err(err(format!(
                        "{what} has {} entries for {n} positions",
                        f.count
                    )));
                }
                let v = vec3s(&f);
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(err(format!("{what} has a non-finite entry")));
                }
                Ok(Some(v))
            }
            None => Ok(None),
        }
    };
    let nrm = read3(attr(Semantic::Normals), "NORMAL")?;
    let tan = match attr(Semantic::Tangents) {
        Some(a) => {
            let f = views.floats(a, &format!("{label} TANGENT"), &[4])?;
            if f.count != n {
                return Err(err(format!(
                    "TANGENT has {} entries for {n} positions",
                    f.count
                )));
            }
            Some(f.data.chunks_exact(4).map(Vec4::from_slice).collect())
        }
        None => None,
    };
    let indices: Vec<u32> = match prim.indices {
        Some(a) => views.uints(a.value(), &format!("{label} indices"), &[1])?.0,
        None => (0..n as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return Err(err(format!(
            "{} indices is not a whole number of triangles",
            indices.len()
        )));
    }
    if let Some(bad) = indices.iter().position(|&i| i as usize >= n) {
        return Err(err(format!(
            "index {} (entry {bad}) is past its {n} vertices",
            indices[bad]
        )));
    }
    // Morph targets and their default weights (the node's, else the mesh's, else zero).
    let mut targets = Vec::new();
    for (ti, t) in prim.targets.iter().flatten().enumerate() {
        let what = format!("morph target {ti}");
        let dp = read3(t.positions.map(|a| a.value()), &format!("{what} POSITION"))?
            .unwrap_or_else(|| vec![Vec3::ZERO; n]);
        targets.push(TargetDef {
            dp,
            dn: read3(t.normals.map(|a| a.value()), &format!("{what} NORMAL"))?,
            dt: read3(t.tangents.map(|a| a.value()), &format!("{what} TANGENT"))?,
        });
    }
    let default_weights = node
        .weights
        .clone()
        .or_else(|| mesh_json.weights.clone())
        .unwrap_or_else(|| vec![0.0; targets.len()]);
    if default_weights.len() != targets.len() {
        return Err(err(format!(
            "{} default morph weights for {} targets",
            default_weights.len(),
            targets.len()
        )));
    }
    if default_weights.iter().any(|w| !w.is_finite()) {
        return Err(err("a default morph weight is not finite".into()));
    }
    // Skinning influences: every JOINTS_n / WEIGHTS_n set.
    let (mut joints, mut weights, mut influences) = (Vec::new(), Vec::new(), 0);
    if let Some(si) = skin {
        let joint_count = skins[si].joints.len();
        let mut sets = Vec::new();
        let mut set = 0;
        while let (Some(j), Some(w)) = (attr(Semantic::Joints(set)), attr(Semantic::Weights(set))) {
            let (jv, _) = views.uints(j, &format!("{label} JOINTS_{set}"), &[4])?;
            let wv = views.floats(w, &format!("{label} WEIGHTS_{set}"), &[4])?;
            if jv.len() != 4 * n || wv.count != n {
                return Err(err(format!(
                    "JOINTS_{set}/WEIGHTS_{set} do not have one entry per vertex"
                )));
            }
            sets.push((jv, wv.data));
            set += 1;
        }
        if sets.is_empty() {
            return Err(err(
                "its node has a skin but the primitive has no JOINTS_0 and WEIGHTS_0".into(),
            ));
        }
        influences = 4 * sets.len();
        joints = vec![0u16; n * influences];
        weights = vec![0.0f32; n * influences];
        for v in 0..n {
            let mut sum = 0.0;
            for (s, (jv, wv)) in sets.iter().enumerate() {
                for k in 0..4 {
                    let (j, w) = (jv[4 * v + k], wv[4 * v + k]);
                    if !(w.is_finite() && w >= 0.0) {
                        return Err(err(format!("vertex {v}: WEIGHTS_{s} has weight {w}; weights must be finite and non-negative")));
                    }
                    if w > 0.0 && j as usize >= joint_count {
                        return Err(err(format!(
                            "vertex {v}: JOINTS_{s} names joint {j} of a skin with {joint_count} joints; re-export the skin"
                        )));
                    }
                    joints[v * influences + 4 * s + k] = if (j as usize) < joint_count {
                        j as u16
                    } else {
                        0
                    };
                    weights[v * influences + 4 * s + k] = w;
                    sum += w;
                }
            }
            if sum <= 0.0 {
                return Err(err(format!(
                    "vertex {v}: all its skin weights are zero; weight it to at least one joint"
                )));
            }
            for w in &mut weights[v * influences..(v + 1) * influences] {
                *w /= sum;
            }
        }
    }
    // Append to the flat mesh. Triangle winding follows a mirroring node transform at rest.
    let base = mesh.positions.len() as u32;
    let first_triangle = mesh.triangles.len() as u32;
    mesh.positions.extend(&pos);
    mesh.normals.extend(std::iter::repeat_n(Vec3::Z, n));
    mesh.uvs.extend(&uvs);
    mesh.tangents.extend(std::iter::repeat_n(Vec3::X, n));
    if uses_uv1 {
        mesh.uv1.extend(uv1.unwrap_or_else(|| uvs.clone()));
    }
    let prim_index = mesh.primitives.len() as u32;
    for t in indices.chunks_exact(3) {
        mesh.triangles.push(if flip {
            [t[0] + base, t[2] + base, t[1] + base]
        } else {
            [t[0] + base, t[1] + base, t[2] + base]
        });
        mesh.tri_primitive.push(prim_index);
    }
    mesh.primitives.push(Primitive {
        label: label.to_string(),
        mesh_name: mesh_name.to_string(),
        material_name,
        is_skin,
        first_vertex: base,
        vertex_count: n as u32,
        first_triangle,
        triangle_count: (indices.len() / 3) as u32,
        material: prim.material.map(|m| m.value() as u32),
    });
    Ok(PrimDef {
        node: node_index,
        skin,
        first_vertex: base as usize,
        pos,
        nrm,
        tan,
        targets,
        default_weights,
        influences,
        joints,
        weights,
    })
}
