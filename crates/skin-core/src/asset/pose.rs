//! Posing a [`Character`]: node world matrices at a moment of an animation, morph targets, linear
//! blend skinning and the normals' inverse transpose (see the parent module's comment for the
//! rules, as glTF 2.0 states them).

use super::primitive::generate_tangents;
use super::*;

impl Character {
    /// The character posed at `at`, tangents (dPdu) included.
    pub fn pose(&self, at: PoseAt) -> (Mesh, GltfExtras) {
        let mut mesh = self.template.clone();
        let extras = self.pose_into(at, &mut mesh);
        mesh.compute_tangents();
        (mesh, extras)
    }

    /// Pose into `mesh` (a mesh from an earlier [`Self::pose`] of this character): positions,
    /// normals and normal-map tangents; the paper's dPdu tangents are left as they were (the frame
    /// pass does not use them). Returns the lights and camera at that moment.
    pub fn pose_into(&self, at: PoseAt, mesh: &mut Mesh) -> GltfExtras {
        let (world, weights) = self.node_state(at);
        // Joint matrices per skin.
        let joint_mats: Vec<Vec<Mat4>> = self
            .skins
            .iter()
            .map(|s| {
                s.joints
                    .iter()
                    .zip(&s.inverse_bind)
                    .map(|(&j, b)| world[j] * *b)
                    .collect()
            })
            .collect();
        let want_tangents = !mesh.normal_tangents.is_empty();
        for p in &self.prims {
            let nv = p.pos.len();
            let range = p.first_vertex..p.first_vertex + nv;
            let w: &[f32] = weights[p.node].as_deref().unwrap_or(&p.default_weights);
            let node_m = world[p.node];
            let jm = p.skin.map(|s| &joint_mats[s]);
            let pos = &mut mesh.positions[range.clone()];
            let nrm = &mut mesh.normals[range.clone()];
            let tan: &mut [Vec4] = if want_tangents {
                &mut mesh.normal_tangents[range.clone()]
            } else {
                &mut []
            };
            const CHUNK: usize = 1024;
            let pos_chunks = pos.par_chunks_mut(CHUNK);
            let nrm_chunks = nrm.par_chunks_mut(CHUNK);
            pos_chunks
                .zip(nrm_chunks)
                .enumerate()
                .for_each(|(ci, (pc, nc))| {
                    for k in 0..pc.len() {
                        let v = ci * CHUNK + k;
                        let mut x = p.pos[v];
                        let mut n = p.nrm.as_ref().map_or(Vec3::Z, |n| n[v]);
                        for (t, &wt) in p.targets.iter().zip(w) {
                            if wt != 0.0 {
                                x += t.dp[v] * wt;
                                if let Some(dn) = &t.dn {
                                    n += dn[v] * wt;
                                }
                            }
                        }
                        let m = match jm {
                            Some(jm) => {
                                let mut acc = Mat4::ZERO;
                                for i in 0..p.influences {
                                    let wi = p.weights[v * p.influences + i];
                                    if wi != 0.0 {
                                        acc += jm[p.joints[v * p.influences + i] as usize] * wi;
                                    }
                                }
                                acc
                            }
                            None => node_m,
                        };
                        pc[k] = m.transform_point3(x);
                        nc[k] = normal_matrix(m) * n;
                    }
                });
            if want_tangents {
                if let Some(t0) = &p.tan {
                    for (k, out) in tan.iter_mut().enumerate() {
                        let mut t = t0[k].truncate();
                        for (tg, &wt) in p.targets.iter().zip(w) {
                            if let Some(dt) = &tg.dt {
                                t += dt[k] * wt;
                            }
                        }
                        let m = match jm {
                            Some(jm) => {
                                let mut acc = Mat4::ZERO;
                                for i in 0..p.influences {
                                    acc += jm[p.joints[k * p.influences + i] as usize]
                                        * p.weights[k * p.influences + i];
                                }
                                acc
                            }
                            None => node_m,
                        };
                        *out = Mat3::from_mat4(m)
                            .mul_vec3(t)
                            .normalize_or(Vec3::X)
                            .extend(t0[k].w.signum());
                    }
                }
            }
        }
        // Normals: renormalise the transformed ones; recompute those the file lacks, and any
        // that a degenerate transform destroyed.
        let mut redo = self.computed_normals.clone();
        for (v, n) in mesh.normals.iter_mut().enumerate() {
            match n.try_normalize() {
                Some(u) if !redo[v] => *n = u,
                _ => redo[v] = true,
            }
        }
        if redo.iter().any(|&r| r) {
            let mut acc = vec![Vec3::ZERO; self.weld_groups];
            for t in 0..mesh.triangles.len() {
                let [a, b, c] = mesh.triangle_positions(t);
                let f = (b - a).cross(c - a);
                for &v in &mesh.triangles[t] {
                    acc[self.weld[v as usize] as usize] += f;
                }
            }
            for (v, n) in mesh.normals.iter_mut().enumerate() {
                if redo[v] {
                    *n = acc[self.weld[v] as usize].normalize_or(Vec3::Z);
                }
            }
        }
        if want_tangents {
            for (pi, set) in self.generated_tangents.iter().enumerate() {
                if let Some(set) = set {
                    generate_tangents(mesh, pi, *set);
                }
            }
        }
        self.extras(&world)
    }

    /// World matrices of every node and the morph weights animated on each, at `at`.
    fn node_state(&self, at: PoseAt) -> (Vec<Mat4>, Vec<Option<Vec<f32>>>) {
        let mut trs: Vec<Trs> = self.nodes.iter().map(|n| n.trs).collect();
        let mut driven = vec![false; self.nodes.len()];
        let mut weights: Vec<Option<Vec<f32>>> = vec![None; self.nodes.len()];
        if let PoseAt::Animation { index, time } = at {
            if let Some(a) = self.animations.get(index) {
                let mut buf = Vec::new();
                for ch in &a.channels {
                    buf.resize(ch.width, 0.0);
                    ch.sample(time, &mut buf);
                    let t = &mut trs[ch.node];
                    match ch.path {
                        AnimPath::Translation => t.t = Vec3::from_slice(&buf),
                        AnimPath::Rotation => t.r = Quat::from_slice(&buf),
                        AnimPath::Scale => t.s = Vec3::from_slice(&buf),
                        AnimPath::Weights => weights[ch.node] = Some(buf.clone()),
                    }
                    if ch.path != AnimPath::Weights {
                        driven[ch.node] = true;
                    }
                }
            }
        }
        let mut world = vec![Mat4::IDENTITY; self.nodes.len()];
        for &i in &self.order {
            let n = &self.nodes[i];
            let local = match (n.matrix, driven[i]) {
                (Some(m), false) => m,
                _ => trs[i].matrix(),
            };
            world[i] = match n.parent {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        let _ = &self.morph_count;
        (world, weights)
    }

    /// Lights and the first camera, placed by their nodes' world matrices.
    fn extras(&self, world: &[Mat4]) -> GltfExtras {
        let mut extras = GltfExtras::default();
        for &i in &self.order {
            let n = &self.nodes[i];
            let w = world[i];
            if let Some(l) = n.light.and_then(|l| self.lights.get(l)) {
                let position = w.transform_point3(Vec3::ZERO);
                let direction = w.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z);
                extras.lights.push(Light {
                    kind: l.kind,
                    position: position.into(),
                    direction: direction.into(),
                    color: l.color,
                    intensity: l.intensity,
                    cone_deg: l.cone_deg,
                    shadows: true,
                });
            }
            if extras.camera.is_none() {
                if let Some(cam) = n
                    .camera
                    .and_then(|c| self.cameras.get(c))
                    .filter(|c| c.yfov > 0.0)
                {
                    let pos = w.transform_point3(Vec3::ZERO);
                    let fwd = w.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z);
                    let up = w.transform_vector3(Vec3::Y).normalize_or(Vec3::Y);
                    let aspect = cam
                        .aspect
                        .filter(|a| a.is_finite() && *a > 0.0)
                        .unwrap_or(1.0);
                    let height = 512;
                    extras.camera = Some(Camera {
                        position: pos.into(),
                        target: (pos + fwd).into(),
                        up: up.into(),
                        fov_deg: cam.yfov.to_degrees().clamp(1.0, 179.0),
                        width: ((height as f32 * aspect).round() as u32).clamp(1, 16384),
                        height,
                    });
                }
            }
        }
        extras
    }
}

/// The matrix that carries normals under `m`: the inverse transpose of its 3 x 3 part, as the
/// cofactor matrix times the sign of the determinant (no division, so a singular blend gives a
/// zero normal to be recomputed rather than a NaN).
#[inline]
fn normal_matrix(m: Mat4) -> Mat3 {
    let a = Mat3::from_mat4(m);
    let (c0, c1, c2) = (a.x_axis, a.y_axis, a.z_axis);
    let cof = Mat3::from_cols(c1.cross(c2), c2.cross(c0), c0.cross(c1));
    let det = c0.dot(c1.cross(c2));
    cof * det.signum()
}
