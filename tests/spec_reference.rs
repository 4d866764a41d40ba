//! An independent glTF 2.0 playback, written from the specification for the tests alone: it
//! shares no code with `skin_core::asset` (its own GLB/JSON reading, accessors, interpolation,
//! node hierarchy, morph targets and skinning), so the two agreeing on the Fox and the morph
//! sphere means each is right, not that one copies the other's mistakes.
//!
//! It reads what the shared fixtures use: float, unsigned byte and unsigned short accessors
//! (normalised or not), LINEAR and STEP channels, one JOINTS_0/WEIGHTS_0 set, POSITION morph
//! targets.

use glam::{Mat4, Quat, Vec3};
use serde_json::Value;
use std::path::Path;

pub struct Doc {
    pub json: Value,
    pub bin: Vec<u8>,
}

pub fn open(path: &Path) -> Doc {
    let bytes = std::fs::read(path).unwrap();
    if &bytes[0..4] == b"glTF" {
        let jlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let json: Value = serde_json::from_slice(&bytes[20..20 + jlen]).unwrap();
        let at = 20 + jlen;
        let blen = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        Doc {
            json,
            bin: bytes[at + 8..at + 8 + blen].to_vec(),
        }
    } else {
        let json: Value = serde_json::from_slice(&bytes).unwrap();
        let uri = json["buffers"][0]["uri"].as_str().unwrap();
        let bin = std::fs::read(path.parent().unwrap().join(uri)).unwrap();
        Doc { json, bin }
    }
}

impl Doc {
    /// Accessor `i` as rows of floats.
    pub fn read(&self, i: usize) -> Vec<Vec<f32>> {
        let a = &self.json["accessors"][i];
        let count = a["count"].as_u64().unwrap() as usize;
        let width = match a["type"].as_str().unwrap() {
            "SCALAR" => 1,
            "VEC2" => 2,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            t => panic!("type {t}"),
        };
        let ct = a["componentType"].as_u64().unwrap();
        let norm = a["normalized"].as_bool().unwrap_or(false);
        let size = match ct {
            5121 => 1,
            5123 => 2,
            5126 => 4,
            c => panic!("component type {c}"),
        };
        let v = &self.json["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
        let base = v["byteOffset"].as_u64().unwrap_or(0) as usize
            + a["byteOffset"].as_u64().unwrap_or(0) as usize;
        let stride = v["byteStride"]
            .as_u64()
            .map(|s| s as usize)
            .unwrap_or(width * size);
        (0..count)
            .map(|e| {
                (0..width)
                    .map(|k| {
                        let o = base + e * stride + k * size;
                        let b = &self.bin[o..o + size];
                        match ct {
                            5126 => f32::from_le_bytes(b.try_into().unwrap()),
                            5121 if norm => b[0] as f32 / 255.0,
                            5121 => b[0] as f32,
                            5123 if norm => {
                                u16::from_le_bytes(b.try_into().unwrap()) as f32 / 65535.0
                            }
                            _ => u16::from_le_bytes(b.try_into().unwrap()) as f32,
                        }
                    })
                    .collect()
            })
            .collect()
    }

    fn node_local(&self, n: usize, t: f32, anim: Option<usize>) -> Mat4 {
        let node = &self.json["nodes"][n];
        if let Some(m) = node["matrix"].as_array() {
            let m: Vec<f32> = m.iter().map(|x| x.as_f64().unwrap() as f32).collect();
            return Mat4::from_cols_slice(&m);
        }
        let get = |k: &str, d: &[f32]| -> Vec<f32> {
            node[k]
                .as_array()
                .map(|a| a.iter().map(|x| x.as_f64().unwrap() as f32).collect())
                .unwrap_or_else(|| d.to_vec())
        };
        let mut tr = get("translation", &[0.0, 0.0, 0.0]);
        let mut ro = get("rotation", &[0.0, 0.0, 0.0, 1.0]);
        let mut sc = get("scale", &[1.0, 1.0, 1.0]);
        if let Some(ai) = anim {
            let a = &self.json["animations"][ai];
            for ch in a["channels"].as_array().unwrap() {
                if ch["target"]["node"].as_u64() != Some(n as u64) {
                    continue;
                }
                let s = &a["samplers"][ch["sampler"].as_u64().unwrap() as usize];
                let v = self.sample(s, t);
                match ch["target"]["path"].as_str().unwrap() {
                    "translation" => tr = v,
                    "rotation" => ro = v,
                    "scale" => sc = v,
                    _ => {}
                }
            }
        }
        Mat4::from_scale_rotation_translation(
            Vec3::from_slice(&sc),
            Quat::from_slice(&ro).normalize(),
            Vec3::from_slice(&tr),
        )
    }

    /// A sampler's value at t: LINEAR (slerp for 4-wide values, the rotations here) or STEP,
    /// held at the ends.
    pub fn sample(&self, s: &Value, t: f32) -> Vec<f32> {
        let times: Vec<f32> = self
            .read(s["input"].as_u64().unwrap() as usize)
            .into_iter()
            .map(|r| r[0])
            .collect();
        let out = self.read(s["output"].as_u64().unwrap() as usize);
        let per = out.len() / times.len();
        let key = |k: usize| -> Vec<f32> {
            out[k * per..(k + 1) * per]
                .iter()
                .flatten()
                .copied()
                .collect()
        };
        if t <= times[0] {
            return key(0);
        }
        if t >= *times.last().unwrap() {
            return key(times.len() - 1);
        }
        let mut k = 0;
        while times[k + 1] <= t {
            k += 1;
        }
        let u = (t - times[k]) / (times[k + 1] - times[k]);
        let (a, b) = (key(k), key(k + 1));
        if s["interpolation"].as_str() == Some("STEP") {
            return a;
        }
        if a.len() == 4 && per == 1 {
            // Spherical linear interpolation, shorter arc, written out from its definition.
            let (qa, mut qb) = (Quat::from_slice(&a), Quat::from_slice(&b));
            let mut d = qa.dot(qb);
            if d < 0.0 {
                qb = -qb;
                d = -d;
            }
            let q = if d > 0.9999 {
                (qa * (1.0 - u) + qb * u).normalize()
            } else {
                let th = d.acos();
                (qa * (((1.0 - u) * th).sin() / th.sin()) + qb * ((u * th).sin() / th.sin()))
                    .normalize()
            };
            return q.to_array().to_vec();
        }
        a.iter().zip(&b).map(|(x, y)| x + (y - x) * u).collect()
    }

    fn parents(&self) -> Vec<Option<usize>> {
        let nodes = self.json["nodes"].as_array().unwrap();
        let mut p = vec![None; nodes.len()];
        for (i, n) in nodes.iter().enumerate() {
            for c in n["children"].as_array().into_iter().flatten() {
                p[c.as_u64().unwrap() as usize] = Some(i);
            }
        }
        p
    }

    pub fn world(&self, n: usize, t: f32, anim: Option<usize>) -> Mat4 {
        let p = self.parents();
        let mut m = self.node_local(n, t, anim);
        let mut cur = p[n];
        while let Some(q) = cur {
            m = self.node_local(q, t, anim) * m;
            cur = p[q];
        }
        m
    }

    /// Positions of mesh node `node`'s first primitive at time t of animation `anim`.
    pub fn positions(&self, node: usize, t: f32, anim: Option<usize>) -> Vec<Vec3> {
        let n = &self.json["nodes"][node];
        let mesh = &self.json["meshes"][n["mesh"].as_u64().unwrap() as usize];
        let prim = &mesh["primitives"][0];
        let attr = |k: &str| prim["attributes"][k].as_u64().map(|a| a as usize);
        let mut pos: Vec<Vec3> = self
            .read(attr("POSITION").unwrap())
            .iter()
            .map(|r| Vec3::from_slice(r))
            .collect();
        // Morph targets: weights from the animation, else the node's, else the mesh's.
        if let Some(targets) = prim["targets"].as_array() {
            let mut w: Vec<f32> = n["weights"]
                .as_array()
                .or(mesh["weights"].as_array())
                .map(|a| a.iter().map(|x| x.as_f64().unwrap() as f32).collect())
                .unwrap_or_else(|| vec![0.0; targets.len()]);
            if let Some(ai) = anim {
                let a = &self.json["animations"][ai];
                for ch in a["channels"].as_array().unwrap() {
                    if ch["target"]["node"].as_u64() == Some(node as u64)
                        && ch["target"]["path"] == "weights"
                    {
                        let s = &a["samplers"][ch["sampler"].as_u64().unwrap() as usize];
                        w = self.sample_weights(s, t, targets.len());
                    }
                }
            }
            for (k, tg) in targets.iter().enumerate() {
                let d = self.read(tg["POSITION"].as_u64().unwrap() as usize);
                for (p, dv) in pos.iter_mut().zip(&d) {
                    *p += Vec3::from_slice(dv) * w[k];
                }
            }
        }
        match n["skin"].as_u64() {
            None => {
                let m = self.world(node, t, anim);
                pos.iter().map(|p| m.transform_point3(*p)).collect()
            }
            Some(si) => {
                let skin = &self.json["skins"][si as usize];
                let joints: Vec<usize> = skin["joints"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|j| j.as_u64().unwrap() as usize)
                    .collect();
                let ibm = self.read(skin["inverseBindMatrices"].as_u64().unwrap() as usize);
                let mats: Vec<Mat4> = joints
                    .iter()
                    .zip(&ibm)
                    .map(|(&j, b)| self.world(j, t, anim) * Mat4::from_cols_slice(b))
                    .collect();
                let jw = self.read(attr("JOINTS_0").unwrap());
                let ww = self.read(attr("WEIGHTS_0").unwrap());
                pos.iter()
                    .enumerate()
                    .map(|(v, p)| {
                        let sum: f32 = ww[v].iter().sum();
                        let mut out = Vec3::ZERO;
                        for k in 0..4 {
                            out += mats[jw[v][k] as usize].transform_point3(*p) * (ww[v][k] / sum);
                        }
                        out
                    })
                    .collect()
            }
        }
    }

    /// Morph weights sampled LINEAR: `n` values per key.
    fn sample_weights(&self, s: &Value, t: f32, n: usize) -> Vec<f32> {
        let times: Vec<f32> = self
            .read(s["input"].as_u64().unwrap() as usize)
            .into_iter()
            .map(|r| r[0])
            .collect();
        let out: Vec<f32> = self
            .read(s["output"].as_u64().unwrap() as usize)
            .into_iter()
            .flatten()
            .collect();
        let key = |k: usize| out[k * n..(k + 1) * n].to_vec();
        if t <= times[0] {
            return key(0);
        }
        if t >= *times.last().unwrap() {
            return key(times.len() - 1);
        }
        let mut k = 0;
        while times[k + 1] <= t {
            k += 1;
        }
        let u = (t - times[k]) / (times[k + 1] - times[k]);
        key(k)
            .iter()
            .zip(key(k + 1))
            .map(|(a, b)| a + (b - a) * u)
            .collect()
    }
}
