//! Topology-preserving deformations with a magnitude knob: twist (a head turn), bend,
//! squash-stretch, a local bulge (a cheek puff), and rigid motion. Positions move; triangles and
//! uvs never change, so every deformed frame keeps its rest pose's topology hash and the
//! cache stays valid. Normals are carried by the deformation's Jacobian (inverse transpose,
//! by central differences), so authored normals keep their detail.

use glam::{Mat3, Quat, Vec3};
use skin_core::mesh::Mesh;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Deformation {
    /// Rotation about the vertical axis through the bounds' centre, growing from 0 at the bottom
    /// of the bounds to `magnitude * 90` degrees at the top (smoothstep): a head turn.
    Twist,
    /// Bend about the z axis: the vertical axis curves into an arc of `magnitude * 90` degrees.
    Bend,
    /// Volume-preserving squash along y: y scaled by `1 - magnitude`, x and z by `1/sqrt(1 - m)`.
    Squash,
    /// A smooth outward bulge of height `magnitude * 0.25 * size` on the +x +z side at mid height,
    /// Gaussian of width `0.12 * size` (size = the bounds' diagonal): a cheek puff.
    Bulge,
    /// A rigid rotation of `magnitude * 90` degrees about y and a translation of `magnitude` times
    /// the bounds' size along x.
    Rigid,
}

impl std::str::FromStr for Deformation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "twist" => Deformation::Twist,
            "bend" => Deformation::Bend,
            "squash" => Deformation::Squash,
            "bulge" => Deformation::Bulge,
            "rigid" => Deformation::Rigid,
            _ => {
                return Err(format!(
                    "`{s}`: expected twist, bend, squash, bulge or rigid"
                ))
            }
        })
    }
}

impl Deformation {
    pub fn name(self) -> &'static str {
        match self {
            Deformation::Twist => "twist",
            Deformation::Bend => "bend",
            Deformation::Squash => "squash",
            Deformation::Bulge => "bulge",
            Deformation::Rigid => "rigid",
        }
    }
}

/// A deformation fitted to a mesh's bounds.
#[derive(Debug, Clone, Copy)]
pub struct Deformer {
    pub kind: Deformation,
    pub magnitude: f32,
    lo: Vec3,
    hi: Vec3,
}

fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Deformer {
    pub fn new(kind: Deformation, magnitude: f32, mesh: &Mesh) -> Deformer {
        let (lo, hi) = mesh.bounds();
        Deformer {
            kind,
            magnitude,
            lo,
            hi,
        }
    }

    /// Where the rest-pose point `p` goes.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        let m = self.magnitude;
        let c = (self.lo + self.hi) * 0.5;
        let ext = (self.hi - self.lo).max(Vec3::splat(1e-12));
        let size = ext.length();
        match self.kind {
            Deformation::Twist => {
                let h = smoothstep((p.y - self.lo.y) / ext.y);
                let q = Quat::from_rotation_y(m * std::f32::consts::FRAC_PI_2 * h);
                c + q * (p - c)
            }
            Deformation::Bend => {
                let total = m * std::f32::consts::FRAC_PI_2;
                if total.abs() < 1e-6 {
                    return p;
                }
                // Arc of radius R = height / angle, bending towards +x.
                let r = ext.y / total;
                let theta = (p.y - self.lo.y) / ext.y * total;
                let x = p.x - c.x;
                let (s, co) = theta.sin_cos();
                Vec3::new(c.x + r - (r - x) * co, self.lo.y + (r - x) * s, p.z)
            }
            Deformation::Squash => {
                let sy = 1.0 - m;
                let sxz = 1.0 / sy.max(1e-3).sqrt();
                let d = p - c;
                c + Vec3::new(d.x * sxz, d.y * sy, d.z * sxz)
            }
            Deformation::Bulge => {
                let centre = Vec3::new(c.x + 0.35 * ext.x, c.y, c.z + 0.35 * ext.z);
                let sigma = 0.12 * size;
                let w = (-(p - centre).length_squared() / (sigma * sigma)).exp();
                let dir = (p - c).normalize_or(Vec3::Z);
                p + dir * (m * 0.25 * size * w)
            }
            Deformation::Rigid => {
                let q = Quat::from_rotation_y(m * std::f32::consts::FRAC_PI_2);
                c + q * (p - c) + Vec3::X * (m * size)
            }
        }
    }

    /// Jacobian of [`Self::apply`] at `p`, by central differences. The step is 1% of the bounds:
    /// exact for the linear parts (rigid, squash), O(h^2) ~ 1e-4 relative for the curved ones, and
    /// large enough that f32 rounding of the positions (~1e-7 relative) stays below 1e-5 in the
    /// carried normals.
    fn jacobian(&self, p: Vec3) -> Mat3 {
        let h = 1e-2 * (self.hi - self.lo).length().max(1e-6);
        let col = |e: Vec3| (self.apply(p + e * h) - self.apply(p - e * h)) / (2.0 * h);
        Mat3::from_cols(col(Vec3::X), col(Vec3::Y), col(Vec3::Z))
    }

    /// The deformed copy of `mesh`: positions moved, normals and tangents carried along.
    pub fn deform(&self, mesh: &Mesh) -> Mesh {
        let mut out = mesh.clone();
        for v in 0..mesh.positions.len() {
            let p = mesh.positions[v];
            let j = self.jacobian(p);
            out.positions[v] = self.apply(p);
            let nt = j.inverse().transpose();
            out.normals[v] = (nt * mesh.normals[v]).normalize_or(mesh.normals[v]);
            let t = j * mesh.tangents[v];
            let t = t - out.normals[v] * out.normals[v].dot(t);
            out.tangents[v] = t.normalize_or(mesh.tangents[v]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes;

    #[test]
    fn deformations_keep_topology_and_layout() {
        let m = shapes::uv_sphere(1.0, 24, 12);
        for kind in [
            Deformation::Twist,
            Deformation::Bend,
            Deformation::Squash,
            Deformation::Bulge,
            Deformation::Rigid,
        ] {
            let d = Deformer::new(kind, 0.3, &m).deform(&m);
            assert_eq!(d.triangles, m.triangles);
            assert_eq!(
                skin_core::uv::topology_hash(&d),
                skin_core::uv::topology_hash(&m)
            );
            assert!(d.positions.iter().all(|p| p.is_finite()));
            // Normals still point out of the deformed surface.
            for t in 0..d.triangles.len() {
                let g = d.geometric_normal(t);
                let n = d.normals[d.triangles[t][0] as usize];
                assert!(g.dot(n) > 0.0, "{kind:?} triangle {t}");
            }
            // Magnitude 0 is the identity.
            let z = Deformer::new(kind, 0.0, &m).deform(&m);
            for (a, b) in z.positions.iter().zip(&m.positions) {
                assert!((*a - *b).length() < 1e-5, "{kind:?}");
            }
        }
    }

    #[test]
    fn squash_preserves_volume_scale() {
        let m = shapes::uv_sphere(1.0, 8, 4);
        let d = Deformer::new(Deformation::Squash, 0.15, &m);
        let j = d.jacobian(Vec3::new(0.1, 0.2, 0.3));
        assert!((j.determinant() - 1.0).abs() < 1e-3);
    }
}
