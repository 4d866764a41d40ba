//! A [`Rig`] written as a .glb: plainly, quantised (KHR_mesh_quantization), or quantised and
//! compressed (EXT_meshopt_compression, with meshoptimizer's own encoders and filters).

use super::*;

/// How to store the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Encoding {
    /// KHR_mesh_quantization: positions and morph deltas as normalised i16 (a dequantising node
    /// matrix, or inverse bind matrices, restore them), normals as normalised i8, uvs as
    /// normalised u16, weights as normalised u8, rotations as normalised i16.
    pub quantise: bool,
    /// EXT_meshopt_compression on every vertex, index and animation view (implies `quantise`'s
    /// layouts; normals with the octahedral filter, rotations with the quaternion filter,
    /// float keys with the exponential filter).
    pub meshopt: bool,
}

/// Accumulates the binary chunk, views and accessors.
struct Writer {
    bin: Vec<u8>,
    /// Uncompressed size of the fallback buffer (meshopt only).
    fallback: usize,
    views: Vec<Value>,
    accessors: Vec<Value>,
    meshopt: bool,
}

#[derive(Clone, Copy)]
enum Filter {
    None,
    Octahedral,
    Quaternion,
    Exponential,
}

impl Writer {
    fn align(&mut self) {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
    }

    /// A view of `count` elements of `stride` bytes; `mode` is the meshopt mode when compressing.
    fn view(
        &mut self,
        bytes: &[u8],
        stride: usize,
        count: usize,
        vertex: bool,
        mode: &str,
        filter: Filter,
    ) -> usize {
        self.align();
        if !self.meshopt {
            let start = self.bin.len();
            self.bin.extend_from_slice(bytes);
            let mut v = json!({"buffer": 0, "byteOffset": start, "byteLength": bytes.len()});
            if vertex {
                v["byteStride"] = json!(stride);
            }
            self.views.push(v);
            return self.views.len() - 1;
        }
        let encoded = match mode {
            "TRIANGLES" | "INDICES" => {
                let idx: Vec<u32> = bytes
                    .chunks_exact(stride)
                    .map(|c| {
                        if stride == 2 {
                            u16::from_le_bytes([c[0], c[1]]) as u32
                        } else {
                            u32::from_le_bytes([c[0], c[1], c[2], c[3]])
                        }
                    })
                    .collect();
                let vcount = idx.iter().copied().max().map_or(0, |m| m as usize + 1);
                if mode == "TRIANGLES" {
                    meshopt::encoding::encode_index_buffer(&idx, vcount).expect("index encoding")
                } else {
                    meshopt::encoding::encode_index_sequence(&idx, vcount).expect("index encoding")
                }
            }
            _ => encode_vertices(bytes, count, stride),
        };
        let start = self.bin.len();
        self.bin.extend_from_slice(&encoded);
        let fb = self.fallback;
        self.fallback += bytes.len().div_ceil(4) * 4;
        let mut ext = json!({"buffer": 0, "byteOffset": start, "byteLength": encoded.len(), "byteStride": stride, "count": count, "mode": mode});
        match filter {
            Filter::None => {}
            Filter::Octahedral => ext["filter"] = json!("OCTAHEDRAL"),
            Filter::Quaternion => ext["filter"] = json!("QUATERNION"),
            Filter::Exponential => ext["filter"] = json!("EXPONENTIAL"),
        }
        let mut v = json!({"buffer": 1, "byteOffset": fb, "byteLength": bytes.len(), "extensions": {"EXT_meshopt_compression": ext}});
        if vertex {
            v["byteStride"] = json!(stride);
        }
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(
        &mut self,
        view: usize,
        component: u32,
        normalized: bool,
        count: usize,
        ty: &str,
        minmax: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        let mut a =
            json!({"bufferView": view, "componentType": component, "count": count, "type": ty});
        if normalized {
            a["normalized"] = json!(true);
        }
        if let Some((lo, hi)) = minmax {
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// Float elements of `width` components (with the exponential filter when compressing).
    fn floats(
        &mut self,
        data: &[f32],
        width: usize,
        ty: &str,
        vertex: bool,
        minmax: bool,
    ) -> usize {
        let count = data.len() / width;
        let mm = minmax.then(|| {
            let mut lo = vec![f32::INFINITY; width];
            let mut hi = vec![f32::NEG_INFINITY; width];
            for e in data.chunks_exact(width) {
                for k in 0..width {
                    lo[k] = lo[k].min(e[k]);
                    hi[k] = hi[k].max(e[k]);
                }
            }
            (lo, hi)
        });
        let (bytes, filter) = if self.meshopt {
            // Exponential filter: 8-bit exponent, 23-bit mantissa per value (lossless enough for
            // keys and times to 1e-7 relative).
            let enc = exp_filter(data, width);
            (enc, Filter::Exponential)
        } else {
            (
                data.iter().flat_map(|v| v.to_le_bytes()).collect(),
                Filter::None,
            )
        };
        let v = self.view(&bytes, 4 * width, count, vertex, "ATTRIBUTES", filter);
        self.accessor(v, 5126, false, count, ty, mm)
    }
}

fn encode_vertices(bytes: &[u8], count: usize, stride: usize) -> Vec<u8> {
    // SAFETY: `bytes` holds `count` elements of `stride` bytes; the output is sized by
    // meshoptimizer's own bound for exactly those.
    unsafe {
        let bound = meshopt::ffi::meshopt_encodeVertexBufferBound(count, stride);
        let mut out = vec![0u8; bound];
        let n = meshopt::ffi::meshopt_encodeVertexBuffer(
            out.as_mut_ptr(),
            out.len(),
            bytes.as_ptr().cast(),
            count,
            stride,
        );
        out.truncate(n);
        out
    }
}

fn exp_filter(data: &[f32], width: usize) -> Vec<u8> {
    let mut out = vec![0u32; data.len()];
    // SAFETY: `out` holds data.len() u32s, `count` elements of `width` components each.
    unsafe {
        meshopt::ffi::meshopt_encodeFilterExp(
            out.as_mut_ptr().cast(),
            data.len() / width,
            4 * width,
            23,
            data.as_ptr(),
            meshopt::ffi::meshopt_EncodeExpMode_meshopt_EncodeExpSeparate,
        );
    }
    out.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn q_i16(x: f32) -> i16 {
    (x.clamp(-1.0, 1.0) * 32767.0).round() as i16
}

/// Encode the rig as .glb bytes.
pub fn encode_rig(rig: &Rig, enc: Encoding) -> Vec<u8> {
    let quant = enc.quantise || enc.meshopt;
    let mut w = Writer {
        bin: Vec::new(),
        fallback: 0,
        views: Vec::new(),
        accessors: Vec::new(),
        meshopt: enc.meshopt,
    };
    let m = &rig.mesh;
    let n = m.positions.len();
    let skinned = !rig.joints.is_empty();
    // Quantisation frame: offset and one scale covering positions and morph deltas.
    let (lo, hi) = m.bounds();
    let offset = (lo + hi) * 0.5;
    let mut scale = ((hi - lo) * 0.5).max_element().max(1e-6);
    for t in &rig.morphs {
        for d in &t.dp {
            scale = scale.max(d.abs().max_element());
        }
    }
    let dequant = Mat4::from_translation(offset) * Mat4::from_scale(Vec3::splat(scale));
    let mut attrs = serde_json::Map::new();
    // POSITION
    let pos_acc = if quant {
        let q: Vec<i16> = m
            .positions
            .iter()
            .flat_map(|p| {
                let u = (*p - offset) / scale;
                [q_i16(u.x), q_i16(u.y), q_i16(u.z), 0]
            })
            .collect();
        let bytes: Vec<u8> = q.iter().flat_map(|v| v.to_le_bytes()).collect();
        let v = w.view(&bytes, 8, n, true, "ATTRIBUTES", Filter::None);
        let (mut mn, mut mx) = ([i16::MAX as f32; 3], [i16::MIN as f32; 3]);
        for e in q.chunks_exact(4) {
            for k in 0..3 {
                mn[k] = mn[k].min(e[k] as f32 / 32767.0);
                mx[k] = mx[k].max(e[k] as f32 / 32767.0);
            }
        }
        w.accessor(v, 5122, true, n, "VEC3", Some((mn.to_vec(), mx.to_vec())))
    } else {
        let data: Vec<f32> = m.positions.iter().flat_map(|p| p.to_array()).collect();
        w.floats(&data, 3, "VEC3", true, true)
    };
    attrs.insert("POSITION".into(), json!(pos_acc));
    // NORMAL
    let nrm_acc = if quant {
        let (bytes, filter) = if enc.meshopt {
            let data: Vec<[f32; 4]> = m.normals.iter().map(|v| [v.x, v.y, v.z, 0.0]).collect();
            let e = meshopt::encoding::encode_filter_oct::<i8>(&data, 8);
            (
                e.iter()
                    .flat_map(|c| c.map(|x| x as u8))
                    .collect::<Vec<u8>>(),
                Filter::Octahedral,
            )
        } else {
            let b: Vec<u8> = m
                .normals
                .iter()
                .flat_map(|v| {
                    [v.x, v.y, v.z]
                        .map(|c| (c.clamp(-1.0, 1.0) * 127.0).round() as i8 as u8)
                        .into_iter()
                        .chain([0u8])
                })
                .collect();
            (b, Filter::None)
        };
        let v = w.view(&bytes, 4, n, true, "ATTRIBUTES", filter);
        w.accessor(v, 5120, true, n, "VEC3", None)
    } else {
        let data: Vec<f32> = m.normals.iter().flat_map(|p| p.to_array()).collect();
        w.floats(&data, 3, "VEC3", true, false)
    };
    attrs.insert("NORMAL".into(), json!(nrm_acc));
    // TEXCOORD_0: uvs in [0, 1] quantise to normalised u16 directly.
    let uv_acc = if quant {
        let b: Vec<u8> = m
            .uvs
            .iter()
            .flat_map(|u| [u.x, u.y].map(|c| (c.clamp(0.0, 1.0) * 65535.0).round() as u16))
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let v = w.view(&b, 4, n, true, "ATTRIBUTES", Filter::None);
        w.accessor(v, 5123, true, n, "VEC2", None)
    } else {
        let data: Vec<f32> = m.uvs.iter().flat_map(|p| p.to_array()).collect();
        w.floats(&data, 2, "VEC2", true, false)
    };
    attrs.insert("TEXCOORD_0".into(), json!(uv_acc));
    if skinned {
        let jb: Vec<u8> = rig
            .influences
            .iter()
            .flat_map(|inf| inf.map(|(j, _)| j as u8))
            .collect();
        let jv = w.view(&jb, 4, n, true, "ATTRIBUTES", Filter::None);
        let ja = w.accessor(jv, 5121, false, n, "VEC4", None);
        attrs.insert("JOINTS_0".into(), json!(ja));
        let wa = if quant {
            // Normalised u8 weights must each be <= 1: normalise first, then round so the four
            // sum to 255 exactly (the largest takes the rounding remainder).
            let wb: Vec<u8> = rig
                .influences
                .iter()
                .flat_map(|inf| {
                    let sum: f32 = inf.iter().map(|x| x.1).sum::<f32>().max(1e-12);
                    let mut q = inf.map(|(_, x)| (x / sum * 255.0).round() as i32);
                    let big = (0..4)
                        .max_by(|&a, &b| inf[a].1.total_cmp(&inf[b].1))
                        .unwrap_or(0);
                    q[big] += 255 - q.iter().sum::<i32>();
                    q.map(|v| v.clamp(0, 255) as u8)
                })
                .collect();
            let wv = w.view(&wb, 4, n, true, "ATTRIBUTES", Filter::None);
            w.accessor(wv, 5121, true, n, "VEC4", None)
        } else {
            let data: Vec<f32> = rig
                .influences
                .iter()
                .flat_map(|inf| inf.map(|(_, x)| x))
                .collect();
            w.floats(&data, 4, "VEC4", true, false)
        };
        attrs.insert("WEIGHTS_0".into(), json!(wa));
    }
    // Morph targets.
    let mut targets = Vec::new();
    for t in &rig.morphs {
        let mut ta = serde_json::Map::new();
        let pa = if quant {
            let b: Vec<u8> =
                t.dp.iter()
                    .flat_map(|d| {
                        let u = *d / scale;
                        [q_i16(u.x), q_i16(u.y), q_i16(u.z), 0]
                    })
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
            let v = w.view(&b, 8, n, true, "ATTRIBUTES", Filter::None);
            w.accessor(v, 5122, true, n, "VEC3", None)
        } else {
            let data: Vec<f32> = t.dp.iter().flat_map(|p| p.to_array()).collect();
            w.floats(&data, 3, "VEC3", true, true)
        };
        ta.insert("POSITION".into(), json!(pa));
        if let Some(dn) = &t.dn {
            let data: Vec<f32> = dn.iter().flat_map(|p| p.to_array()).collect();
            let na = w.floats(&data, 3, "VEC3", true, false);
            ta.insert("NORMAL".into(), json!(na));
        }
        targets.push(Value::Object(ta));
    }
    // Indices.
    let idx: Vec<u8> = m
        .triangles
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let iv = w.view(
        &idx,
        4,
        m.triangles.len() * 3,
        false,
        "TRIANGLES",
        Filter::None,
    );
    let ia = w.accessor(iv, 5125, false, m.triangles.len() * 3, "SCALAR", None);
    let mut prim = json!({"attributes": Value::Object(attrs), "indices": ia, "material": 0});
    if !targets.is_empty() {
        prim["targets"] = json!(targets);
    }
    let mut mesh_json = json!({"name": rig.name, "primitives": [prim]});
    if !rig.morphs.is_empty() {
        mesh_json["weights"] = json!(rig.default_weights);
        mesh_json["extras"] =
            json!({"targetNames": rig.morphs.iter().map(|t| t.name.clone()).collect::<Vec<_>>()});
    }
    // Nodes: 0 = scene root holding the mesh node (1) and the skeleton's roots (2..).
    let mut nodes = vec![json!({"name": "root", "children": [1]})];
    let mut mesh_node = json!({"name": rig.name, "mesh": 0});
    let joint_base = 2;
    if skinned {
        mesh_node["skin"] = json!(0);
    } else if quant {
        mesh_node["matrix"] = json!(dequant.to_cols_array());
    }
    nodes.push(mesh_node);
    for (i, j) in rig.joints.iter().enumerate() {
        let children: Vec<usize> = rig
            .joints
            .iter()
            .enumerate()
            .filter(|(_, c)| c.parent == Some(i))
            .map(|(k, _)| k + joint_base)
            .collect();
        let mut nj = json!({"name": j.name, "translation": j.translation.to_array(), "rotation": j.rotation.to_array(), "scale": j.scale.to_array()});
        if !children.is_empty() {
            nj["children"] = json!(children);
        }
        nodes.push(nj);
    }
    let roots: Vec<usize> = std::iter::once(0)
        .chain(
            rig.joints
                .iter()
                .enumerate()
                .filter(|(_, j)| j.parent.is_none())
                .map(|(k, _)| k + joint_base),
        )
        .collect();
    let mut skins = Vec::new();
    if skinned {
        let world = rig.joint_world();
        let ibm: Vec<f32> = world
            .iter()
            .flat_map(|m| {
                let b = m.inverse();
                // The skin sees quantised positions: fold the dequantisation into the bind.
                (if quant { b * dequant } else { b }).to_cols_array()
            })
            .collect();
        let bytes: Vec<u8> = ibm.iter().flat_map(|v| v.to_le_bytes()).collect();
        let v = {
            // Matrices stay uncompressed floats (no meshopt mode fits 64-byte elements well).
            let was = w.meshopt;
            w.meshopt = false;
            let v = w.view(&bytes, 64, world.len(), false, "ATTRIBUTES", Filter::None);
            w.meshopt = was;
            v
        };
        let a = w.accessor(v, 5126, false, world.len(), "MAT4", None);
        skins.push(json!({"joints": (0..rig.joints.len()).map(|k| k + joint_base).collect::<Vec<_>>(), "inverseBindMatrices": a, "skeleton": roots.get(1).copied().unwrap_or(joint_base)}));
    }
    // Animations.
    let mut animations = Vec::new();
    for a in &rig.animations {
        let mut channels = Vec::new();
        let mut samplers = Vec::new();
        for ch in &a.channels {
            let input = w.floats(&ch.times, 1, "SCALAR", false, true);
            let (node, path, width) = match ch.target {
                Target::JointTranslation(j) => (j + joint_base, "translation", 3),
                Target::JointRotation(j) => (j + joint_base, "rotation", 4),
                Target::JointScale(j) => (j + joint_base, "scale", 3),
                Target::Weights => (1, "weights", 1),
            };
            let output = if path == "rotation" && quant {
                let data: Vec<[f32; 4]> = ch
                    .values
                    .chunks_exact(4)
                    .map(|q| [q[0], q[1], q[2], q[3]])
                    .collect();
                let count = data.len();
                let (bytes, filter): (Vec<u8>, Filter) =
                    if enc.meshopt && ch.interpolation != Interpolation::CubicSpline {
                        let e = meshopt::encoding::encode_filter_quat(&data, 16);
                        (
                            e.iter().flatten().flat_map(|v| v.to_le_bytes()).collect(),
                            Filter::Quaternion,
                        )
                    } else {
                        (
                            data.iter()
                                .flatten()
                                .flat_map(|v| q_i16(*v).to_le_bytes())
                                .collect(),
                            Filter::None,
                        )
                    };
                let v = w.view(&bytes, 8, count, false, "ATTRIBUTES", filter);
                w.accessor(v, 5122, true, count, "VEC4", None)
            } else {
                let ty = match width {
                    3 => "VEC3",
                    4 => "VEC4",
                    _ => "SCALAR",
                };
                w.floats(&ch.values, width, ty, false, false)
            };
            samplers.push(
                json!({"input": input, "output": output, "interpolation": ch.interpolation.name()}),
            );
            channels.push(
                json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": path}}),
            );
        }
        animations.push(json!({"name": a.name, "channels": channels, "samplers": samplers}));
    }
    w.align();
    let mut buffers = vec![json!({"byteLength": w.bin.len()})];
    let mut used: Vec<&str> = Vec::new();
    let mut required: Vec<&str> = Vec::new();
    if quant {
        used.push("KHR_mesh_quantization");
        required.push("KHR_mesh_quantization");
    }
    if enc.meshopt {
        buffers.push(json!({"byteLength": w.fallback.max(4), "extensions": {"EXT_meshopt_compression": {"fallback": true}}}));
        used.push("EXT_meshopt_compression");
        required.push("EXT_meshopt_compression");
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "skin-fixtures rig writer"},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "meshes": [mesh_json],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.6, 0.5, 1.0], "metallicFactor": 0.0}}],
        "accessors": w.accessors,
        "bufferViews": w.views,
        "buffers": buffers,
    });
    if !skins.is_empty() {
        doc["skins"] = json!(skins);
    }
    if !animations.is_empty() {
        doc["animations"] = json!(animations);
    }
    if !used.is_empty() {
        doc["extensionsUsed"] = json!(used);
        doc["extensionsRequired"] = json!(required);
    }
    crate::glb::glb_container(&doc, &w.bin)
}
