//! What a frame job says about itself: milliseconds per phase, sample counts, what it computed,
//! its warnings; one summary line per frame, or JSON.

/// Milliseconds per phase.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Timings {
    pub load: f64,
    /// Evaluating the animation at the frame's time (nodes, morphs, skins).
    pub playback: f64,
    pub resolve: f64,
    pub lighting: f64,
    pub scatter: f64,
    pub raster: f64,
    pub write: f64,
}

impl Timings {
    pub fn total(&self) -> f64 {
        self.load
            + self.playback
            + self.resolve
            + self.lighting
            + self.scatter
            + self.raster
            + self.write
    }
}

/// What one frame computed and how long it took.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FrameReport {
    pub mesh: String,
    /// The frame number, in a sequence.
    pub frame: Option<u32>,
    /// The animation time the frame was posed at (frame / fps), with `--animation`.
    pub time_s: Option<f32>,
    pub points: usize,
    /// The points the scatter reached: all of them, or with the image alone the ones the camera
    /// sees.
    pub points_shaded: usize,
    /// The samples the scatter read (those of the points it reached).
    pub samples: usize,
    pub unresolved_samples: u64,
    pub snapped_samples: u64,
    pub unresolved_points: u64,
    /// Whether the uv resolution was computed for this frame (false: reused from an earlier
    /// frame with the same layout).
    pub resolved_now: bool,
    pub timings: Timings,
    pub samples_per_s: f64,
    /// The process's peak resident memory up to this frame's evaluation, in bytes (Linux
    /// `VmHWM`; none where `/proc` does not tell): what a farm task of this shot needs.
    pub peak_resident_bytes: Option<u64>,
    /// What was evaluated: front, back, shadow maps, specular, image, ...
    pub computed: Vec<String>,
    pub warnings: Vec<String>,
}

impl FrameReport {
    /// The one summary line per frame.
    pub fn summary(&self) -> String {
        let t = &self.timings;
        format!(
            "skin-frame: {}{}: {} points{}, {} samples, {} unresolved ({} snapped), {} unresolved points; ms load {:.1} playback {:.1} resolve {:.1}{} lighting {:.1} scatter {:.1} raster {:.1} write {:.1} (total {:.1}); {:.2} M samples/s; computed: {}",
            self.mesh,
            match (self.frame, self.time_s) {
                (Some(f), Some(t)) => format!(" frame {f} (t = {t:.4} s)"),
                (Some(f), None) => format!(" frame {f}"),
                _ => String::new(),
            },
            self.points,
            if self.points_shaded == self.points {
                String::new()
            } else {
                format!(" ({} seen)", self.points_shaded)
            },
            self.samples,
            self.unresolved_samples,
            self.snapped_samples,
            self.unresolved_points,
            t.load,
            t.playback,
            t.resolve,
            if self.resolved_now { "" } else { " (reused)" },
            t.lighting,
            t.scatter,
            t.raster,
            t.write,
            t.total(),
            self.samples_per_s / 1e6,
            self.computed.join(", ")
        )
    }
}
