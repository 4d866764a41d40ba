//! glTF animations sampled at a time t (glTF 2.0, "Animations"): node translation, rotation and
//! scale and morph-target weights, with STEP, LINEAR (spherical linear for rotations) and
//! CUBICSPLINE (Hermite, tangents scaled by the key interval) interpolation. Outside a channel's
//! key range the first or last value holds.
//!
//! Keys are checked once, at load: times finite and strictly increasing, values finite, the
//! output holding exactly one value (three for CUBICSPLINE) per key. A NaN in a keyframe is an
//! error naming the animation, the channel and the key, never a NaN in a frame.

use super::accessor::Views;
use super::container::Container;
use crate::SkinError;
use glam::{Quat, Vec3, Vec4};
use gltf::json::animation::{Interpolation, Property};
use gltf::json::validation::Checked;

/// What a channel drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    Translation,
    Rotation,
    Scale,
    Weights,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interp {
    Step,
    Linear,
    CubicSpline,
}

/// One channel: its target and its keys.
#[derive(Debug, Clone)]
pub struct Channel {
    pub node: usize,
    pub path: Path,
    pub interp: Interp,
    pub times: Vec<f32>,
    /// `width` floats per key (times three for CUBICSPLINE: in-tangent, value, out-tangent).
    pub values: Vec<f32>,
    pub width: usize,
}

/// One animation: named channels and the time range their keys span.
#[derive(Debug, Clone)]
pub struct Animation {
    pub name: String,
    pub channels: Vec<Channel>,
    pub start: f32,
    pub end: f32,
}

impl Channel {
    /// The value at key `k` (its middle third for CUBICSPLINE).
    fn key(&self, k: usize) -> &[f32] {
        let w = self.width;
        match self.interp {
            Interp::CubicSpline => &self.values[(3 * k + 1) * w..(3 * k + 2) * w],
            _ => &self.values[k * w..(k + 1) * w],
        }
    }

    /// Sample at time `t` into `out` (`width` floats). Rotations come out unit length.
    pub fn sample(&self, t: f32, out: &mut [f32]) {
        let w = self.width;
        let n = self.times.len();
        let last = n - 1;
        if n == 1 || t <= self.times[0] {
            out.copy_from_slice(self.key(0));
        } else if t >= self.times[last] {
            out.copy_from_slice(self.key(last));
        } else {
            // The interval [t_k, t_k+1) holding t.
            let k = self.times.partition_point(|&x| x <= t) - 1;
            let (t0, t1) = (self.times[k], self.times[k + 1]);
            let dt = t1 - t0;
            let u = ((t - t0) / dt).clamp(0.0, 1.0);
            match self.interp {
                Interp::Step => out.copy_from_slice(self.key(k)),
                Interp::Linear if self.path == Path::Rotation => {
                    let a = Quat::from_slice(self.key(k));
                    let b = Quat::from_slice(self.key(k + 1));
                    out.copy_from_slice(&slerp(a, b, u).to_array());
                }
                Interp::Linear => {
                    let (a, b) = (self.key(k), self.key(k + 1));
                    for i in 0..w {
                        out[i] = a[i] + (b[i] - a[i]) * u;
                    }
                }
                Interp::CubicSpline => {
                    let v = &self.values;
                    let (u2, u3) = (u * u, u * u * u);
                    let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
                    let h10 = u3 - 2.0 * u2 + u;
                    let h01 = -2.0 * u3 + 3.0 * u2;
                    let h11 = u3 - u2;
                    for i in 0..w {
                        let p0 = v[(3 * k + 1) * w + i];
                        let b0 = v[(3 * k + 2) * w + i]; // out-tangent of key k
                        let a1 = v[(3 * (k + 1)) * w + i]; // in-tangent of key k+1
                        let p1 = v[(3 * (k + 1) + 1) * w + i];
                        out[i] = h00 * p0 + h10 * dt * b0 + h01 * p1 + h11 * dt * a1;
                    }
                }
            }
        }
        if self.path == Path::Rotation {
            let q = Vec4::from_slice(out).normalize_or(Vec4::W);
            out.copy_from_slice(&q.to_array());
        }
    }
}

/// Spherical linear interpolation along the shorter arc (glTF: "the shortest path").
pub fn slerp(a: Quat, b: Quat, u: f32) -> Quat {
    let (a, mut b) = (a.normalize(), b.normalize());
    let mut d = a.dot(b);
    if d < 0.0 {
        b = -b;
        d = -d;
    }
    if d > 0.9995 {
        return (a * (1.0 - u) + b * u).normalize();
    }
    let th = d.clamp(-1.0, 1.0).acos();
    let s = th.sin();
    a * (((1.0 - u) * th).sin() / s) + b * ((u * th).sin() / s)
}

/// Read and check every animation. `morph_targets[node]` is the number of morph targets of the
/// node's mesh (0 for none), which sets the width of a weights channel.
pub fn load(
    c: &Container,
    views: &Views,
    morph_targets: &[usize],
) -> Result<Vec<Animation>, SkinError> {
    let mut out = Vec::with_capacity(c.root.animations.len());
    for (ai, a) in c.root.animations.iter().enumerate() {
        let name = a.name.clone().unwrap_or_else(|| format!("#{ai}"));
        let mut channels = Vec::with_capacity(a.channels.len());
        for (ci, ch) in a.channels.iter().enumerate() {
            let what = format!("animation '{name}' channel {ci}");
            let node = ch.target.node.value();
            if node >= c.root.nodes.len() {
                return Err(c.err(format!("{what}: targets node {node}, which does not exist")));
            }
            let path = match ch.target.path {
                Checked::Valid(Property::Translation) => Path::Translation,
                Checked::Valid(Property::Rotation) => Path::Rotation,
                Checked::Valid(Property::Scale) => Path::Scale,
                Checked::Valid(Property::MorphTargetWeights) => Path::Weights,
                Checked::Invalid => continue, // e.g. KHR_animation_pointer: not ours to drive
            };
            let s = a.samplers.get(ch.sampler.value()).ok_or_else(|| {
                c.err(format!(
                    "{what}: names sampler {} which does not exist",
                    ch.sampler.value()
                ))
            })?;
            let interp = match s.interpolation {
                Checked::Valid(Interpolation::Step) => Interp::Step,
                Checked::Valid(Interpolation::Linear) => Interp::Linear,
                Checked::Valid(Interpolation::CubicSpline) => Interp::CubicSpline,
                Checked::Invalid => return Err(c.err(format!("{what}: unknown interpolation"))),
            };
            let times = views
                .floats(s.input.value(), &format!("{what} input"), &[1])?
                .data;
            if times.is_empty() {
                return Err(c.err(format!("{what}: no keyframes")));
            }
            if let Some(k) = times.iter().position(|t| !t.is_finite()) {
                return Err(c.err(format!(
                    "{what}: key {k} has time {}, not a number; fix the keyframe",
                    times[k]
                )));
            }
            for (k, w) in times.windows(2).enumerate() {
                if w[1] <= w[0] {
                    return Err(c.err(format!(
                        "{what}: key times {} and {} (keys {k}, {}) are not increasing",
                        w[0],
                        w[1],
                        k + 1
                    )));
                }
            }
            let width = match path {
                Path::Translation | Path::Scale => 3,
                Path::Rotation => 4,
                Path::Weights => morph_targets.get(node).copied().unwrap_or(0),
            };
            if width == 0 {
                return Err(c.err(format!(
                    "{what}: drives morph weights of node {node}, whose mesh has no morph targets"
                )));
            }
            let per_key = if interp == Interp::CubicSpline { 3 } else { 1 };
            let out_acc = views.floats(s.output.value(), &format!("{what} output"), &[1, width])?;
            let values = out_acc.data;
            if values.len() != times.len() * per_key * width {
                return Err(c.err(format!(
                    "{what}: {} output values for {} keys of {width} ({:?})",
                    values.len(),
                    times.len(),
                    interp
                )));
            }
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(c.err(format!(
                    "{what}: key {} has a value that is not a number ({}); fix the keyframe",
                    i / (per_key * width),
                    values[i]
                )));
            }
            channels.push(Channel {
                node,
                path,
                interp,
                times,
                values,
                width,
            });
        }
        let start = channels
            .iter()
            .map(|c| c.times[0])
            .fold(f32::INFINITY, f32::min);
        let end = channels
            .iter()
            .map(|c| c.times[c.times.len() - 1])
            .fold(f32::NEG_INFINITY, f32::max);
        out.push(Animation {
            name,
            channels,
            start: if start.is_finite() { start } else { 0.0 },
            end: if end.is_finite() { end } else { 0.0 },
        });
    }
    Ok(out)
}

/// A node's local transform as glTF composes it: T * R * S.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    pub t: Vec3,
    pub r: Quat,
    pub s: Vec3,
}

impl Trs {
    pub fn matrix(&self) -> glam::Mat4 {
        glam::Mat4::from_scale_rotation_translation(self.s, self.r, self.t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ch(interp: Interp, path: Path, times: Vec<f32>, values: Vec<f32>, width: usize) -> Channel {
        Channel {
            node: 0,
            path,
            interp,
            times,
            values,
            width,
        }
    }

    /// STEP, LINEAR and CUBICSPLINE on one translation channel, against values worked by hand.
    #[test]
    fn interpolations_match_hand_computed_values() {
        let mut out = [0.0; 3];
        // Keys at t = 1, 3: x from 2 to 6.
        let step = ch(
            Interp::Step,
            Path::Translation,
            vec![1.0, 3.0],
            vec![2.0, 0.0, 0.0, 6.0, 0.0, 0.0],
            3,
        );
        step.sample(2.9, &mut out);
        assert_eq!(out[0], 2.0);
        step.sample(3.0, &mut out);
        assert_eq!(out[0], 6.0);
        let lin = ch(
            Interp::Linear,
            Path::Translation,
            vec![1.0, 3.0],
            vec![2.0, 0.0, 0.0, 6.0, 0.0, 0.0],
            3,
        );
        lin.sample(1.5, &mut out);
        assert!((out[0] - 3.0).abs() < 1e-6); // 2 + (6 - 2) * 0.25
        lin.sample(0.0, &mut out);
        assert_eq!(out[0], 2.0); // held before the first key
        lin.sample(9.0, &mut out);
        assert_eq!(out[0], 6.0); // held after the last key
                                 // Hermite with p0 = 2, out-tangent b0 = 1 (per second), p1 = 6, in-tangent a1 = -2, over
                                 // dt = 2: at u = 0.5, h00 = h01 = 0.5, h10 = 0.125, h11 = -0.125, so
                                 // x = 0.5*2 + 0.125*2*1 + 0.5*6 + (-0.125)*2*(-2) = 1 + 0.25 + 3 + 0.5 = 4.75.
        let cubic = ch(
            Interp::CubicSpline,
            Path::Translation,
            vec![1.0, 3.0],
            vec![
                9.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0, // key 0: in, value, out
                -2.0, 0.0, 0.0, 6.0, 0.0, 0.0, 9.0, 0.0, 0.0, // key 1: in, value, out
            ],
            3,
        );
        cubic.sample(2.0, &mut out);
        assert!((out[0] - 4.75).abs() < 1e-5, "{}", out[0]);
        cubic.sample(3.5, &mut out);
        assert_eq!(out[0], 6.0);
    }

    /// Rotation keys 0 and 90 degrees about z: LINEAR is a slerp (45 degrees half way, not the
    /// normalised mean, which happens to agree here, so check at a quarter: 22.5 degrees), and
    /// the shorter arc is taken when the second key is the negated quaternion.
    #[test]
    fn rotations_slerp_along_the_shorter_arc() {
        let a = Quat::IDENTITY;
        let b = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let mut vals = a.to_array().to_vec();
        vals.extend((-b).to_array());
        let c = ch(Interp::Linear, Path::Rotation, vec![0.0, 1.0], vals, 4);
        let mut out = [0.0; 4];
        c.sample(0.25, &mut out);
        let q = Quat::from_slice(&out);
        let want = Quat::from_rotation_z(std::f32::consts::FRAC_PI_8);
        assert!(q.dot(want).abs() > 1.0 - 1e-6, "{q:?}");
    }
}
