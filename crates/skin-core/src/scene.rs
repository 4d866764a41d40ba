//! The scene file: a TOML description of the material, lights and camera. Every field is optional
//! and has a documented default; an unknown key or a wrong type is an error naming the key and the
//! line (serde's `deny_unknown_fields` with the `toml` crate's spans). The names here are
//! normative: pipeline scripts depend on them, so fields may be added but never renamed.

use crate::SkinError;
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Jensen et al. 2001 (Table 2) measured coefficients for skin, in mm^-1: (sigma_s', sigma_a).
const SKIN1: ([f32; 3], [f32; 3]) = ([0.74, 0.88, 1.01], [0.032, 0.17, 0.48]);
const SKIN2: ([f32; 3], [f32; 3]) = ([1.09, 1.59, 1.79], [0.013, 0.070, 0.145]);

/// The effective attenuation `s = sqrt(3 sigma_a (sigma_a + sigma_s'))` of the diffusion
/// approximation, per channel, in mm^-1.
pub fn effective_attenuation(sigma_s_prime: [f32; 3], sigma_a: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|c| (3.0 * sigma_a[c] * (sigma_a[c] + sigma_s_prime[c])).sqrt())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    #[default]
    Skin1,
    Skin2,
}

impl Preset {
    pub fn attenuation_mm(self) -> [f32; 3] {
        let (sp, sa) = match self {
            Preset::Skin1 => SKIN1,
            Preset::Skin2 => SKIN2,
        };
        effective_attenuation(sp, sa)
    }
}

/// The `[material]` table: reflection and scattering parameters of the skin.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    /// `skin1` (default) or `skin2`; ignored where `attenuation` is given.
    pub preset: Preset,
    /// s per channel in mm^-1; overrides the preset.
    pub attenuation: Option<[f32; 3]>,
    /// Constant albedo, used where no `color_map` is given. When neither is given, the glTF
    /// material's base colour (factor and texture) is the albedo, else [`DEFAULT_ALBEDO`].
    pub albedo: Option<[f32; 3]>,
    pub color_map: Option<PathBuf>,
    pub specular_map: Option<PathBuf>,
    pub ka: f32,
    pub kd: f32,
    pub ks: f32,
    pub shininess: f32,
    pub ior: f32,
    /// Front scatter on/off. Off: no front probes are traced or stored.
    pub front: bool,
    /// Back scatter on/off. Off: no back rays are traced or stored.
    pub back: bool,
    pub front_mix: f32,
    pub front_tint: [f32; 3],
    pub back_tint: [f32; 3],
    /// Kb, the blocking coefficient (1 = nothing blocks).
    pub blocking: f32,
    pub blocking_map: Option<PathBuf>,
    /// Half-angle of the back-scatter cone around -N, degrees. Default 90 (a hemisphere).
    pub back_cone_deg: f32,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            preset: Preset::Skin1,
            attenuation: None,
            albedo: None,
            color_map: None,
            specular_map: None,
            ka: 1.0,
            kd: 1.0,
            ks: 0.3,
            shininess: 40.0,
            ior: 1.4,
            front: true,
            back: true,
            front_mix: 0.8,
            front_tint: [1.0, 1.0, 1.0],
            back_tint: [1.0, 1.0, 1.0],
            blocking: 1.0,
            blocking_map: None,
            back_cone_deg: 90.0,
        }
    }
}

/// The albedo when neither the scene file nor the glTF material gives one.
pub const DEFAULT_ALBEDO: [f32; 3] = [0.8, 0.6, 0.5];

/// Millimetres per unit of a glTF file when the scene file does not say: glTF's unit is the metre.
pub const GLTF_MM_PER_UNIT: f32 = 1000.0;

impl Material {
    /// The constant albedo: the scene's `albedo`, else [`DEFAULT_ALBEDO`].
    pub fn albedo_or_default(&self) -> Vec3 {
        Vec3::from(self.albedo.unwrap_or(DEFAULT_ALBEDO))
    }

    /// Whether the scene file decides the albedo (`albedo` or `color_map`), so the glTF
    /// material's base colour is not used.
    pub fn overrides_albedo(&self) -> bool {
        self.albedo.is_some() || self.color_map.is_some()
    }

    /// s per channel in mm^-1: `attenuation` if given, else the preset's.
    pub fn attenuation_mm(&self) -> Vec3 {
        Vec3::from(
            self.attenuation
                .unwrap_or_else(|| self.preset.attenuation_mm()),
        )
    }

    /// s per channel in scene units^-1: a unit is `mm_per_unit` mm, so s_unit = s_mm * mm_per_unit.
    pub fn attenuation_per_unit(&self, mm_per_unit: f32) -> Vec3 {
        self.attenuation_mm() * mm_per_unit
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LightKind {
    #[default]
    Point,
    Spot,
    Directional,
}

/// One `[[lights]]` entry. Lights have no distance falloff: the paper's `Id = Lp kd (L.N)`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Light {
    pub kind: LightKind,
    pub position: [f32; 3],
    /// Spot and directional: the way the light travels.
    pub direction: [f32; 3],
    pub color: [f32; 3],
    pub intensity: f32,
    /// Spot: half-angle of the cone, degrees; the last 10% of the angle fades smoothly.
    pub cone_deg: f32,
    pub shadows: bool,
}

impl Default for Light {
    fn default() -> Self {
        Light {
            kind: LightKind::Point,
            position: [10.0, 5.0, 10.0],
            direction: [0.0, 0.0, -1.0],
            color: [1.0, 1.0, 1.0],
            intensity: 1.0,
            cone_deg: 30.0,
            shadows: true,
        }
    }
}

impl Light {
    /// `Lp` (colour times intensity).
    pub fn radiance(&self) -> Vec3 {
        Vec3::from(self.color) * self.intensity
    }

    /// Unit direction from `x` towards the light, and the spot-cone factor (1 for other kinds).
    pub fn toward(&self, x: Vec3) -> (Vec3, f32) {
        let dir = Vec3::from(self.direction).normalize_or(Vec3::NEG_Z);
        match self.kind {
            LightKind::Directional => (-dir, 1.0),
            LightKind::Point => ((Vec3::from(self.position) - x).normalize_or_zero(), 1.0),
            LightKind::Spot => {
                let l = (Vec3::from(self.position) - x).normalize_or_zero();
                let outer = self.cone_deg.to_radians().cos();
                let inner = (0.9 * self.cone_deg).to_radians().cos();
                let c = (-l).dot(dir);
                let t = ((c - outer) / (inner - outer).max(1e-6)).clamp(0.0, 1.0);
                (l, t * t * (3.0 - 2.0 * t))
            }
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    pub position: [f32; 3],
    pub target: [f32; 3],
    pub up: [f32; 3],
    /// Vertical field of view, degrees.
    pub fov_deg: f32,
    pub width: u32,
    pub height: u32,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            position: [0.0, 0.0, 20.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_deg: 35.0,
            width: 512,
            height: 512,
        }
    }
}

/// Which glTF meshes or materials are skin. Empty lists mean every primitive is skin.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SkinSelection {
    pub meshes: Vec<String>,
    pub materials: Vec<String>,
}

impl SkinSelection {
    pub fn is_skin(&self, mesh_name: &str, material_name: &str) -> bool {
        if self.meshes.is_empty() && self.materials.is_empty() {
            return true;
        }
        self.meshes.iter().any(|m| m == mesh_name)
            || self.materials.iter().any(|m| m == material_name)
    }
}

/// A whole scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Millimetres per scene unit; converts the material's mm^-1 attenuation. Default: glTF's
    /// metre ([`GLTF_MM_PER_UNIT`]). A scan that is not to scale says so here (the shared
    /// LeePerrySmith head is about 18 mm per unit).
    pub mm_per_unit: Option<f32>,
    /// La, the ambient light. Default [0.05, 0.05, 0.05].
    pub ambient: [f32; 3],
    pub material: Material,
    /// Lights; when empty, the glTF's KHR_lights_punctual lights are used.
    pub lights: Vec<Light>,
    /// Camera; when absent, the glTF's camera (if any), else the default.
    pub camera: Option<Camera>,
    pub skin: SkinSelection,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            mm_per_unit: None,
            ambient: [0.05, 0.05, 0.05],
            material: Material::default(),
            lights: Vec::new(),
            camera: None,
            skin: SkinSelection::default(),
        }
    }
}

impl Scene {
    /// Parse a scene from TOML text; `origin` names the file in errors. Paths inside (maps) are
    /// resolved relative to the file's directory.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Scene, SkinError> {
        let mut scene: Scene = toml::from_str(text).map_err(|e| SkinError::Scene {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        if let Some(dir) = origin.parent() {
            for p in [
                &mut scene.material.color_map,
                &mut scene.material.specular_map,
                &mut scene.material.blocking_map,
            ]
            .into_iter()
            .flatten()
            {
                if p.is_relative() {
                    *p = dir.join(&*p);
                }
            }
        }
        scene.validate(origin)?;
        Ok(scene)
    }

    pub fn load(path: &Path) -> Result<Scene, SkinError> {
        let text = std::fs::read_to_string(path).map_err(|e| SkinError::Io {
            path: path.to_path_buf(),
            error: e,
        })?;
        Scene::from_toml(&text, path)
    }

    /// Range checks that serde's types cannot express.
    pub fn validate(&self, origin: &Path) -> Result<(), SkinError> {
        let bad = |key: &str, why: &str| SkinError::Scene {
            path: origin.to_path_buf(),
            message: format!("`{key}` {why}"),
        };
        if !(self.mm_per_unit().is_finite() && self.mm_per_unit() > 0.0) {
            return Err(bad(
                "mm_per_unit",
                "must be a positive number of millimetres per unit",
            ));
        }
        let s = self.material.attenuation_mm();
        if !(s.is_finite() && s.min_element() > 0.0) {
            return Err(bad(
                "material.attenuation",
                "must be three positive numbers (mm^-1)",
            ));
        }
        let m = &self.material;
        if !(m.ior.is_finite() && m.ior >= 1.0) {
            return Err(bad("material.ior", "must be >= 1"));
        }
        if !(m.back_cone_deg > 0.0 && m.back_cone_deg <= 90.0) {
            return Err(bad("material.back_cone_deg", "must be in (0, 90] degrees"));
        }
        if !(0.0..=1.0).contains(&m.front_mix) {
            return Err(bad("material.front_mix", "must be in [0, 1]"));
        }
        if !(m.shininess.is_finite() && m.shininess >= 0.0) {
            return Err(bad("material.shininess", "must be >= 0"));
        }
        for (i, l) in self.lights.iter().enumerate() {
            if l.kind == LightKind::Spot && !(l.cone_deg > 0.0 && l.cone_deg < 180.0) {
                return Err(bad(
                    &format!("lights[{i}].cone_deg"),
                    "must be in (0, 180) degrees",
                ));
            }
            let all = l
                .position
                .iter()
                .chain(&l.direction)
                .chain(&l.color)
                .chain(std::iter::once(&l.intensity));
            if all.into_iter().any(|v| !v.is_finite()) {
                return Err(bad(&format!("lights[{i}]"), "has a non-finite number"));
            }
        }
        if let Some(c) = &self.camera {
            if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
                return Err(bad(
                    "camera.width/height",
                    "must be between 1 and 16384 pixels",
                ));
            }
            if !(c.fov_deg > 0.0 && c.fov_deg < 180.0) {
                return Err(bad("camera.fov_deg", "must be in (0, 180) degrees"));
            }
            let (eye, target, up) = (
                Vec3::from(c.position),
                Vec3::from(c.target),
                Vec3::from(c.up),
            );
            let fwd = target - eye;
            if !(eye.is_finite() && target.is_finite() && up.is_finite()) || fwd.length() <= 0.0 {
                return Err(bad(
                    "camera.position/target",
                    "must be finite and distinct points",
                ));
            }
            if fwd.normalize().cross(up).length() <= 1e-6 {
                return Err(bad(
                    "camera.up",
                    "must not be parallel to the view direction",
                ));
            }
        }
        Ok(())
    }

    /// Millimetres per unit: the scene file's, else glTF's metre.
    pub fn mm_per_unit(&self) -> f32 {
        self.mm_per_unit.unwrap_or(GLTF_MM_PER_UNIT)
    }

    /// s per channel, per scene unit.
    pub fn attenuation_per_unit(&self) -> Vec3 {
        self.material.attenuation_per_unit(self.mm_per_unit())
    }

    /// A warning when the kernel is as big as the character: the slowest channel's 99.9% radius
    /// exceeds a quarter of the mesh's bounding-box diagonal, so the units are probably wrong.
    pub fn units_warning(&self, diagonal: f32) -> Option<String> {
        let r_max = crate::kernel::kernel_radius(self.attenuation_per_unit());
        (r_max > 0.25 * diagonal).then(|| {
            format!(
                "the scatter kernel reaches {r_max:.4} units (99.9% radius of the slowest channel, at {} mm per unit{}), more than a quarter of the mesh's {diagonal:.4}-unit bounding-box diagonal: the units are probably wrong; set `mm_per_unit` in the scene file",
                self.mm_per_unit(),
                if self.mm_per_unit.is_none() { ", glTF's metre" } else { "" }
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_follow_jensen_2001() {
        let s = Preset::Skin1.attenuation_mm();
        // The issue's example attenuation is skin1 rounded to two decimals.
        for (got, want) in s.iter().zip([0.27, 0.73, 1.46]) {
            assert!((got - want).abs() < 0.006, "{s:?}");
        }
        let s2 = Preset::Skin2.attenuation_mm();
        assert!(s2[0] < s[0] && s2.iter().all(|v| *v > 0.0));
    }

    #[test]
    fn empty_scene_takes_defaults() {
        let s = Scene::from_toml("", Path::new("x.toml")).unwrap();
        assert_eq!(s.mm_per_unit(), 1000.0);
        assert_eq!(s.material.albedo_or_default(), Vec3::from(DEFAULT_ALBEDO));
        assert!(s.material.front && s.material.back);
        assert_eq!(s.material.back_cone_deg, 90.0);
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let text = "mm_per_unit = 18.0\n[material]\nka = 1.0\nalbdo = [1.0, 1.0, 1.0]\n";
        let e = Scene::from_toml(text, Path::new("head.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("head.toml"), "{e}");
        assert!(e.contains("albdo"), "{e}");
        assert!(e.contains("line 4"), "{e}");
    }

    #[test]
    fn wrong_type_names_key_and_line() {
        let text = "[material]\nks = \"shiny\"\n";
        let e = Scene::from_toml(text, Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("ks"), "{e}");
    }

    #[test]
    fn full_example_parses() {
        let text = r#"
mm_per_unit = 1.0
ambient = [0.05, 0.05, 0.05]
[material]
preset = "skin2"
attenuation = [0.27, 0.73, 1.46]
albedo = [0.8, 0.6, 0.5]
ka = 1.0
kd = 1.0
ks = 0.3
shininess = 40.0
ior = 1.4
front = true
back = false
front_mix = 0.8
front_tint = [1.0, 1.0, 1.0]
back_tint = [1.0, 1.0, 1.0]
blocking = 1.0
back_cone_deg = 90.0
[[lights]]
kind = "spot"
position = [10.0, 5.0, 10.0]
direction = [0.0, 0.0, -1.0]
color = [1.0, 1.0, 1.0]
intensity = 1.0
cone_deg = 30.0
shadows = true
[camera]
position = [0.0, 0.0, 20.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov_deg = 35.0
width = 512
height = 512
"#;
        let s = Scene::from_toml(text, Path::new("a.toml")).unwrap();
        assert!(!s.material.back);
        assert_eq!(s.lights[0].kind, LightKind::Spot);
        assert_eq!(s.material.attenuation_mm(), Vec3::new(0.27, 0.73, 1.46));
        assert_eq!(s.camera.unwrap().width, 512);
    }

    #[test]
    fn out_of_range_is_an_error() {
        let e = Scene::from_toml("mm_per_unit = -1.0", Path::new("a.toml")).unwrap_err();
        assert!(e.to_string().contains("mm_per_unit"));
        let e = Scene::from_toml(
            "[camera]\nposition = [1.0, 2.0, 3.0]\ntarget = [1.0, 2.0, 3.0]\n",
            Path::new("a.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera.position"), "{e}");
        let e = Scene::from_toml(
            "[camera]\nposition = [0.0, 5.0, 0.0]\ntarget = [0.0, 0.0, 0.0]\n",
            Path::new("a.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera.up"), "{e}");
    }
}
