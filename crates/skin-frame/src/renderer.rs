//! One frame or a sequence, phase by phase: the [`Renderer`] holds what stays fixed over a
//! sequence (the mapped cache, the scene and its maps, the uv resolution once computed) and
//! evaluates each frame's mesh: resolve, lighting, scatter, image, outputs.

use crate::lighting::{self, Lighting, ShadowCache};
use crate::materials::GltfMaterials;
use crate::output;
use crate::packed::PackedSamples;
use crate::report::{FrameReport, Timings};
use crate::resolve::{Addressing, Resolution};
use crate::scatter::{
    self, BackWeighting, FrameSurface, IrradianceMode, PointScatter, ScatterParams,
};
use crate::shade::{self, Image, MaterialMaps, ScatterSource};
use crate::texture::Texture;
use crate::FrameError;
use glam::{Vec2, Vec3};
use skin_core::asset::{Character, PoseAt};
use skin_core::cache::{CacheView, PointsKind};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Camera, Light, LightKind, Scene};
use skin_core::uv::topology_hash;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to evaluate a frame.
#[derive(Debug, Clone)]
pub struct FrameSettings {
    pub irradiance: IrradianceMode,
    /// How back hits are weighted under deformation.
    pub back_weighting: BackWeighting,
    /// Supersampling: spp x spp camera samples per pixel, box filtered.
    pub spp: u32,
    pub shadow_res: u32,
    /// Shade with the ratio estimator where the cache has its normalisation (section NORM) and
    /// the scene's attenuation is the cache's; false: the plain estimator (for comparison).
    pub ratio_estimator: bool,
    /// What a glTF, a texture or the cache may make the frame allocate.
    pub limits: skin_core::limits::Limits,
    /// Pack the cache's samples into the scatter's 32-byte records once per resolution (a
    /// sequence reads them every frame: the default), or decode each point's samples as the
    /// scatter reaches it (one frame: no 32 bytes a sample written to be read once, see
    /// [`PackedSamples::lazy`]). The results are the same bit for bit.
    pub pack_samples: bool,
}

impl Default for FrameSettings {
    fn default() -> Self {
        FrameSettings {
            irradiance: IrradianceMode::Vertex,
            back_weighting: BackWeighting::Reweighted,
            spp: 1,
            shadow_res: lighting::DEFAULT_SHADOW_RES,
            ratio_estimator: true,
            limits: skin_core::limits::Limits::default(),
            pack_samples: true,
        }
    }
}

/// The files one frame writes (any may be absent).
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    pub image: Option<PathBuf>,
    pub scatter_map: Option<PathBuf>,
    pub dump_points: Option<PathBuf>,
}

/// Everything that stays fixed over a sequence: the mapped cache, the scene, its maps, and the uv
/// resolution once a frame has computed it.
pub struct Renderer<'a> {
    pub cache: CacheView<'a>,
    pub cache_path: PathBuf,
    pub scene: Scene,
    pub settings: FrameSettings,
    color_map: Option<Texture>,
    specular_map: Option<Texture>,
    blocking_map: Option<Texture>,
    gltf_materials: Option<GltfMaterials>,
    /// The addressing of the last frame mesh's layout, keyed by its topology: frames with the
    /// same triangles reuse it; a frame with other triangles (re-diced) gets its own.
    resolution: Option<(Topology, Resolution, PackedSamples)>,
    /// A resolution computed before the frame that uses it (on load): reported by that frame.
    fresh_resolution: bool,
    /// The last frame's shadow maps: reused where neither light nor mesh moved.
    shadows: ShadowCache,
    pub warnings: Vec<String>,
    /// Whether the units warning has been given (once per sequence).
    units_checked: bool,
    /// The camera framing the first frame, when neither the scene nor the glTF has one: kept for
    /// the whole sequence, so the view does not follow the character's bounds frame to frame.
    framing: Option<Camera>,
}

/// What a resolution was made for: the mesh's topology hash (`skin_core::uv::topology_hash`), and
/// a copy of everything that hash reads (vertex count, triangles, their primitives' skin flags,
/// uvs). A sequence's next frame is recognised by comparing those slices, some tens of
/// microseconds, instead of hashing them again, 0.7 to 0.9 ms a frame on LeePerrySmith. Equal
/// slices (the uvs bit for bit) give an equal hash; unequal ones fall back to the hash.
struct Topology {
    hash: u64,
    vertices: usize,
    triangles: Vec<[u32; 3]>,
    tri_primitive: Vec<u32>,
    skin: Vec<bool>,
    uvs: Vec<Vec2>,
}

impl Topology {
    fn of(mesh: &Mesh, hash: u64) -> Topology {
        Topology {
            hash,
            vertices: mesh.positions.len(),
            triangles: mesh.triangles.clone(),
            tri_primitive: mesh.tri_primitive.clone(),
            skin: mesh.primitives.iter().map(|p| p.is_skin).collect(),
            uvs: mesh.uvs.clone(),
        }
    }

    fn same_as(&self, mesh: &Mesh) -> bool {
        self.vertices == mesh.positions.len()
            && self.triangles == mesh.triangles
            && self.tri_primitive == mesh.tri_primitive
            && self.skin.len() == mesh.primitives.len()
            && self
                .skin
                .iter()
                .zip(&mesh.primitives)
                .all(|(&s, p)| s == p.is_skin)
            && bytemuck::cast_slice::<Vec2, u32>(&self.uvs)
                == bytemuck::cast_slice::<Vec2, u32>(&mesh.uvs)
    }
}

/// What a frame is evaluated for, which decides what it computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wants {
    /// Every shading point's scatter and no image (a point dump, a scatter map, a report).
    Points,
    /// Every shading point's scatter and the image.
    PointsAndImage,
    /// The image alone: the scatter runs only at the shading points the image reads
    /// ([`shade::points_seen`]), and the image is the same bit for bit as with every point.
    /// What a frame job that writes only its image does.
    Image,
}

impl Wants {
    pub fn image(self) -> bool {
        self != Wants::Points
    }
}

/// One evaluated frame.
pub struct Frame {
    /// Every shading point, in the cache's order. With [`Wants::Image`] the points the camera
    /// does not see (`seen[i]` false) carry no scatter: their front and back are zero.
    pub points: Vec<PointScatter>,
    /// The points that were scattered, with [`Wants::Image`]; `None`: all of them.
    pub seen: Option<Vec<bool>>,
    pub image: Option<Image>,
    pub report: FrameReport,
}

/// A frame evaluated, its output files encoded in memory and not yet written: what
/// [`Renderer::render`] writes at once, and what `skin-frame` hands to a writer thread in a
/// sequence, so that the next frame computes while this one's files go to disk (the write's
/// fsyncs were most of its time).
pub struct EncodedFrame {
    /// The frame's report; its write time is the encoding's until [`EncodedFrame::write`] adds
    /// the files'.
    pub report: FrameReport,
    /// Each output's path and bytes, in the order they are written.
    pub files: Vec<(PathBuf, Vec<u8>)>,
}

impl EncodedFrame {
    /// Write every file atomically ([`skin_core::atomic::write_atomic`]), in order, and add the
    /// time taken to the report's write phase.
    pub fn write(self) -> Result<FrameReport, FrameError> {
        let t0 = Instant::now();
        for (path, bytes) in &self.files {
            skin_core::atomic::write_atomic(path, bytes)?;
        }
        let mut report = self.report;
        report.timings.write += ms(t0);
        Ok(report)
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl<'a> Renderer<'a> {
    pub fn new(
        cache: CacheView<'a>,
        cache_path: &Path,
        scene: Scene,
        settings: FrameSettings,
    ) -> Result<Renderer<'a>, FrameError> {
        let m = &scene.material;
        let load = |p: &Option<PathBuf>, srgb: bool| {
            p.as_ref()
                .map(|p| Texture::load(p, srgb, settings.limits.max_image_pixels))
                .transpose()
        };
        let color_map = load(&m.color_map, true)?;
        let specular_map = if m.ks > 0.0 {
            load(&m.specular_map, false)?
        } else {
            None
        };
        let blocking_map = if m.back {
            load(&m.blocking_map, false)?
        } else {
            None
        };
        let mut warnings = Vec::new();
        // The frame may use another attenuation than the cache was sampled for: fine for the
        // weights (pdf_uv is independent of s), but samples only reach the cache's r_max.
        let atten = scene.attenuation_per_unit();
        let r_cache = cache.header.r_max;
        let lost = 1.0 - skin_core::kernel::kernel_mass_within(r_cache, atten.min_element());
        if lost > 0.002 {
            warnings.push(format!(
                "the scene's attenuation {:?} per unit spreads the kernel beyond the cache's sampled radius {:.4} (sampled for {:?}): {:.1}% of the kernel's mass is out of reach; re-run skin-prepass with this scene",
                atten.to_array(),
                r_cache,
                cache.header.attenuation,
                100.0 * lost
            ));
        }
        if settings.ratio_estimator && cache.norm.is_some() && !scatter::norm_applies(&cache, atten)
        {
            warnings.push(format!(
                "the scene's attenuation {:?} per unit is not the one the cache was sampled for ({:?}): its ratio-estimator normalisation does not apply, and frames are shaded with the plain estimator, which is noisier; re-run skin-prepass with this scene",
                atten.to_array(),
                cache.header.attenuation,
            ));
        }
        if scene.material.front && cache.header.front_probes == 0 {
            warnings.push("the scene has front scatter on but the cache holds no front samples (made with front = false): front is 0".into());
        }
        if scene.material.back && cache.header.back_rays == 0 {
            warnings.push("the scene has back scatter on but the cache holds no back samples (made with back = false): back is 0".into());
        }
        Ok(Renderer {
            cache,
            cache_path: cache_path.to_path_buf(),
            scene,
            settings,
            color_map,
            specular_map,
            blocking_map,
            gltf_materials: None,
            resolution: None,
            fresh_resolution: false,
            shadows: ShadowCache::default(),
            warnings,
            units_checked: false,
            framing: None,
        })
    }

    /// Take the character's glTF materials (decoded once; later calls keep the first set).
    /// Textures that cannot be decoded become warnings.
    pub fn use_materials(&mut self, ch: &Character) {
        if self.gltf_materials.is_some() {
            return;
        }
        let (mats, warnings) =
            GltfMaterials::from_character(ch, self.settings.limits.max_image_pixels);
        self.warnings.extend(warnings);
        if !self.scene.material.overrides_albedo() || mats.list.iter().any(|m| m.normal.is_some()) {
            self.gltf_materials = Some(mats);
        }
    }

    /// Address the cache on `mesh` (once per layout: frames with the rest pose's triangles
    /// reuse it), or refuse a mesh whose UV layout is not the cache's. Returns whether the
    /// resolution was computed now.
    pub fn prepare(&mut self, mesh: &Mesh, path: &Path) -> Result<bool, FrameError> {
        if self
            .resolution
            .as_ref()
            .is_some_and(|(t, _, _)| t.same_as(mesh))
        {
            return Ok(false);
        }
        let hash = topology_hash(mesh);
        if let Some((t, _, _)) = self.resolution.as_mut().filter(|(t, _, _)| t.hash == hash) {
            *t = Topology::of(mesh, hash);
            return Ok(false);
        }
        let r = Resolution::with_topology_hash(&self.cache, mesh, hash, &self.cache_path, path)?;
        let packed = if self.settings.pack_samples {
            PackedSamples::new(&self.cache, &r, mesh)
        } else {
            PackedSamples::lazy(&self.cache, &r, mesh)
        };
        self.resolution = Some((Topology::of(mesh, hash), r, packed));
        self.fresh_resolution = true;
        Ok(true)
    }

    /// The current resolution, if a frame has been prepared.
    pub fn resolution(&self) -> Option<&Resolution> {
        self.resolution.as_ref().map(|(_, r, _)| r)
    }

    /// Load a character for playback: its rest pose must have the cache's UV layout (every pose
    /// then does: posing moves positions only).
    pub fn load_character(&mut self, path: &Path) -> Result<(Character, Mesh), FrameError> {
        let ch = Character::load_with(path, &self.scene.skin, &self.settings.limits)?;
        let (mesh, _) = ch.pose(PoseAt::Rest);
        self.prepare(&mesh, path)?;
        self.use_materials(&ch);
        Ok((ch, mesh))
    }

    /// Load a frame mesh (a glTF in its rest pose) and check it against the cache's layout.
    pub fn load_mesh(&mut self, path: &Path) -> Result<(Mesh, GltfExtras), FrameError> {
        let ch = Character::load_with(path, &self.scene.skin, &self.settings.limits)?;
        let (mesh, extras) = ch.pose(PoseAt::Rest);
        mesh.validate().map_err(|e| e.in_file(path))?;
        self.use_materials(&ch);
        Ok((mesh, extras))
    }

    /// Lights: the scene's; else the glTF's KHR_lights_punctual; else a headlight at the camera.
    pub fn lights(&self, extras: &GltfExtras, camera: &Camera) -> Vec<Light> {
        if !self.scene.lights.is_empty() {
            return self.scene.lights.clone();
        }
        if !extras.lights.is_empty() {
            return extras.lights.clone();
        }
        vec![Light {
            kind: LightKind::Point,
            position: camera.position,
            shadows: false,
            ..Light::default()
        }]
    }

    /// Frame the sequence's camera on `mesh` (where neither the scene nor the glTF gives one).
    /// The command calls it with the first frame of the whole frame list, so that every chunk of
    /// a shot, and a resumed run that skips finished frames, looks through the same camera (and
    /// the default light at the camera sits in the same place): their frames are byte-identical
    /// to one process rendering the whole list.
    pub fn frame_camera_on(&mut self, mesh: &Mesh) {
        self.framing = Some(shade::framing_camera(mesh));
    }

    pub fn camera(&mut self, extras: &GltfExtras, mesh: &Mesh) -> Camera {
        if let Some(c) = self.scene.camera.clone().or_else(|| extras.camera.clone()) {
            return c;
        }
        self.framing
            .get_or_insert_with(|| shade::framing_camera(mesh))
            .clone()
    }

    /// Evaluate one frame on an already loaded mesh; writes nothing.
    pub fn evaluate(
        &mut self,
        mesh: &Mesh,
        extras: &GltfExtras,
        label: &str,
        wants: Wants,
        timings: Timings,
    ) -> Result<Frame, FrameError> {
        let mut t = timings;
        if !self.units_checked {
            self.units_checked = true;
            let (lo, hi) = mesh.bounds();
            if let Some(w) = self.scene.units_warning((hi - lo).length()) {
                self.warnings.push(w);
            }
        }
        let camera = self.camera(extras, mesh);
        let t0 = Instant::now();
        // Frames with the same triangles share one resolution (the whole sequence, for posed
        // frames); prepare() refuses a mesh whose layout is not the cache's.
        self.prepare(mesh, Path::new(label))?;
        let resolved_now = std::mem::take(&mut self.fresh_resolution);
        t.resolve = ms(t0);
        let scene = &self.scene;
        let m = &scene.material;
        let mut computed = Vec::new();
        let lights = self.lights(extras, &camera);
        let Some((_, res, packed)) = self.resolution.as_ref() else {
            return Err(FrameError::Input(
                "internal: no resolution after prepare".into(),
            ));
        };

        let t0 = Instant::now();
        let front_on = m.front && self.cache.header.front_probes > 0;
        let back_on = m.back && self.cache.header.back_rays > 0;
        // Shadow maps only where a light casts shadows and something will look them up.
        let lighting = Lighting::with_cache(
            &lights,
            mesh,
            Vec3::from(scene.ambient),
            m.ka,
            m.kd,
            self.settings.shadow_res,
            &mut self.shadows,
        );
        let needs_sample_e = front_on || back_on;
        let mode = if needs_sample_e {
            self.settings.irradiance
        } else {
            IrradianceMode::Exact
        };
        let surf = FrameSurface::new(mesh, &lighting, mode);
        t.lighting = ms(t0);
        if lighting.shadow_maps() > 0 {
            computed.push(match self.shadows.reused {
                0 => format!("{} shadow maps", lighting.shadow_maps()),
                r => format!("{} shadow maps ({r} reused)", lighting.shadow_maps()),
            });
        }
        computed.push(format!("{} lights", lighting.light_count()));

        // The visible surface first, when the image is wanted: with the image alone, it says
        // which points the scatter must reach. Its time counts as the raster's.
        let t0 = Instant::now();
        let scatter_on = front_on || back_on;
        let lookup = if !scatter_on {
            None
        } else if self.cache.points_kind() == PointsKind::Vertices {
            match (&res.addressing, &res.corners) {
                (Addressing::ByUv, Some(corners)) => Some(shade::PointLookup::Corners(corners)),
                _ => Some(shade::PointLookup::Vertex),
            }
        } else {
            Some(shade::PointLookup::Texel(self.cache.header.texel_res))
        };
        let spp = self.settings.spp.max(1);
        let visible = wants.image().then(|| {
            let view = shade::camera_view(&camera, mesh, spp);
            let g = shade::visible_surface(mesh, &view);
            (view, g)
        });
        let seen = match (wants, &visible, lookup) {
            (Wants::Image, Some((_, g)), Some(lookup)) => Some(shade::points_seen(
                g,
                mesh,
                &self.cache,
                lookup,
                &res.tri_chart,
            )),
            _ => None,
        };
        let visibility_ms = ms(t0);

        let t0 = Instant::now();
        let params = ScatterParams {
            s: scene.attenuation_per_unit(),
            front: front_on,
            back: back_on,
            blocking: m.blocking,
            blocking_map: self.blocking_map.as_ref(),
            back_cone: skin_core::model::BackCone::new(
                self.cache.header.back_cone_deg.clamp(1e-3, 90.0),
            ),
            back_weighting: self.settings.back_weighting,
            norm: if self.settings.ratio_estimator
                && scatter::norm_applies(&self.cache, scene.attenuation_per_unit())
            {
                self.cache.norm
            } else {
                None
            },
        };
        let points =
            scatter::scatter_points(&self.cache, res, packed, &surf, &params, seen.as_deref());
        t.scatter = ms(t0);
        if front_on {
            computed.push(
                format!(
                    "front ({:?} irradiance{})",
                    self.settings.irradiance,
                    if params.norm.is_some() {
                        ", ratio estimator"
                    } else {
                        ""
                    }
                )
                .to_lowercase(),
            );
        }
        if back_on {
            computed.push("back".into());
        }
        // The samples the scatter read: those of the points it reached.
        let samples: usize = match &seen {
            None => {
                (if front_on { self.cache.front_len() } else { 0 })
                    + (if back_on { self.cache.back_len() } else { 0 })
            }
            Some(seen) => self
                .cache
                .points
                .iter()
                .zip(seen)
                .filter(|(_, &s)| s)
                .map(|(rec, _)| {
                    (if front_on {
                        rec.front_count as usize
                    } else {
                        0
                    }) + (if back_on { rec.back_count as usize } else { 0 })
                })
                .sum(),
        };
        let points_shaded = seen
            .as_ref()
            .map_or(points.len(), |s| s.iter().filter(|&&x| x).count());
        if seen.is_some() {
            computed.push(format!(
                "scatter at the {points_shaded} of {} points the camera sees",
                points.len()
            ));
        }

        let t0 = Instant::now();
        let image = if let Some((view, g)) = &visible {
            let (ft, bt) = (Vec3::from(m.front_tint), Vec3::from(m.back_tint));
            let source = match lookup {
                None => ScatterSource::None,
                Some(shade::PointLookup::Corners(corners)) => {
                    ScatterSource::Corners(shade::corner_scatter(corners, &points, ft, bt))
                }
                Some(shade::PointLookup::Vertex) => {
                    ScatterSource::Vertex(shade::vertex_scatter(mesh, &self.cache, &points, ft, bt))
                }
                Some(shade::PointLookup::Texel(res)) => ScatterSource::Texel {
                    cache: &self.cache,
                    scatter: points
                        .iter()
                        .map(|p| skin_core::model::Composition::scatter(p.front, p.back, ft, bt))
                        .collect(),
                    res,
                },
            };
            let maps = MaterialMaps {
                material: m,
                color_map: self.color_map.as_ref(),
                specular_map: self.specular_map.as_ref(),
                gltf: self.gltf_materials.as_ref(),
            };
            computed.push(format!(
                "image {}x{} ({} spp)",
                camera.width,
                camera.height,
                spp * spp
            ));
            if m.ks > 0.0 {
                computed.push("specular".into());
            }
            Some(shade::render(
                mesh,
                view,
                g,
                Vec3::from(camera.position),
                spp,
                &lighting,
                &maps,
                &source,
                &res.tri_chart,
            ))
        } else {
            None
        };
        t.raster = visibility_ms + ms(t0);

        let unresolved_points = res.point_stats.unresolved;
        let report = FrameReport {
            mesh: label.to_string(),
            frame: None,
            time_s: None,
            points: points.len(),
            points_shaded,
            samples,
            unresolved_samples: res.stats.unresolved,
            snapped_samples: res.stats.snapped,
            unresolved_points,
            resolved_now,
            timings: t,
            samples_per_s: samples as f64 / (t.scatter / 1e3).max(1e-9),
            peak_resident_bytes: skin_core::limits::peak_resident(),
            computed,
            warnings: self.warnings.clone(),
        };
        Ok(Frame {
            points,
            seen,
            image,
            report,
        })
    }

    /// Load, evaluate and write one frame.
    pub fn render_frame(
        &mut self,
        mesh_path: &Path,
        outputs: &Outputs,
    ) -> Result<FrameReport, FrameError> {
        self.encode_frame(mesh_path, outputs)?.write()
    }

    /// Load and evaluate one frame, its outputs encoded in memory, not yet written.
    pub fn encode_frame(
        &mut self,
        mesh_path: &Path,
        outputs: &Outputs,
    ) -> Result<EncodedFrame, FrameError> {
        let t0 = Instant::now();
        let (mesh, extras) = self.load_mesh(mesh_path)?;
        let timings = Timings {
            load: ms(t0),
            ..Timings::default()
        };
        self.encode(
            &mesh,
            &extras,
            &mesh_path.display().to_string(),
            outputs,
            timings,
        )
    }

    /// Evaluate a mesh (already checked against the cache's layout) and write its outputs.
    pub fn render(
        &mut self,
        mesh: &Mesh,
        extras: &GltfExtras,
        label: &str,
        outputs: &Outputs,
        timings: Timings,
    ) -> Result<FrameReport, FrameError> {
        self.encode(mesh, extras, label, outputs, timings)?.write()
    }

    /// Evaluate a mesh and encode its outputs in memory ([`EncodedFrame`]); the report's write
    /// time so far is the encoding's.
    pub fn encode(
        &mut self,
        mesh: &Mesh,
        extras: &GltfExtras,
        label: &str,
        outputs: &Outputs,
        timings: Timings,
    ) -> Result<EncodedFrame, FrameError> {
        if let Some(p) = &outputs.image {
            output::format_of(p)?;
        }
        if outputs.scatter_map.is_some() && self.cache.points_kind() == PointsKind::Vertices {
            return Err(FrameError::Input(format!(
                "--scatter-map needs a cache of texel points; {} holds vertex points: re-run skin-prepass with --points texels:N",
                self.cache_path.display()
            )));
        }
        // Every point when an output lists them; the image alone needs only those it reads.
        let wants = match (
            outputs.image.is_some(),
            outputs.dump_points.is_some() || outputs.scatter_map.is_some(),
        ) {
            (true, false) => Wants::Image,
            (true, true) => Wants::PointsAndImage,
            (false, _) => Wants::Points,
        };
        let frame = self.evaluate(mesh, extras, label, wants, timings)?;
        let t0 = Instant::now();
        let mut files = Vec::new();
        if let (Some(p), Some(img)) = (&outputs.image, &frame.image) {
            files.push((p.clone(), output::encode_image(img, p)?));
        }
        if let Some(p) = &outputs.scatter_map {
            files.push((
                p.clone(),
                output::encode_image(&self.scatter_map(&frame.points), p)?,
            ));
        }
        if let Some(p) = &outputs.dump_points {
            files.push((p.clone(), output::encode_points_csv(&frame.points)));
        }
        let mut report = frame.report;
        report.timings.write = ms(t0);
        Ok(EncodedFrame { report, files })
    }

    /// S over the UV layout (texel points): an N x N image, texel (ix, iy) at row iy; where two
    /// charts cover a texel (mirrored UVs) the lower chart's point is shown.
    pub fn scatter_map(&self, points: &[PointScatter]) -> Image {
        let n = self.cache.header.texel_res.max(1);
        let m = &self.scene.material;
        let (ft, bt) = (Vec3::from(m.front_tint), Vec3::from(m.back_tint));
        let mut pixels = vec![Vec3::ZERO; (n * n) as usize];
        let mut filled = vec![false; pixels.len()];
        for (rec, p) in self.cache.points.iter().zip(points) {
            let uv = Vec2::new(rec.u, rec.v);
            let ix = ((uv.x * n as f32) as u32).min(n - 1);
            let iy = ((uv.y * n as f32) as u32).min(n - 1);
            let i = (iy * n + ix) as usize;
            if !filled[i] {
                pixels[i] = skin_core::model::Composition::scatter(p.front, p.back, ft, bt);
                filled[i] = true;
            }
        }
        Image {
            width: n,
            height: n,
            pixels,
        }
    }
}
