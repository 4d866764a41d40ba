//! `skin-deform REST.glb --kind twist|bend|squash|bulge|rigid --magnitude M --frames LIST -o OUT.####.glb`
//!
//! Writes a topology-preserving deformation sequence of any glTF: frame f (1..=N) is the rest pose
//! deformed with magnitude `M * f / N`. Triangles and uvs are untouched, so every frame fits the
//! rest pose's cache. The frames are flattened into one mesh with node transforms applied (the
//! same flattening `skin-prepass` and `skin-frame` read), written as .glb.

use anyhow::{bail, Result};
use clap::Parser;
use skin_core::scene::Scene;
use skin_fixtures::deform::{Deformation, Deformer};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "skin-deform",
    version,
    about = "Write a deformation sequence of a glTF mesh (twist, bend, squash, bulge, rigid)"
)]
struct Args {
    rest: PathBuf,
    #[arg(long)]
    kind: Deformation,
    /// Magnitude at the last frame (twist/bend/rigid: fraction of 90 degrees; squash: fraction of height).
    #[arg(long)]
    magnitude: f32,
    /// Frames to write: `8` (frame 8 only), `1-8`, `1-24x4`, `1,5,9-12`. Frame f has magnitude
    /// M * f / F, F the last frame listed.
    #[arg(long, default_value = "1")]
    frames: String,
    /// Write only part I of N of the frame list (`3/8`): the split `skin-frame --chunk` uses.
    #[arg(long)]
    chunk: Option<String>,
    /// Output path with `####` for the zero-padded frame number.
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
    /// Scene file, for its `[skin]` selection.
    #[arg(long)]
    scene: Option<PathBuf>,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("skin-deform: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::try_parse().unwrap_or_else(|e| {
        let _ = e.print();
        std::process::exit(if e.use_stderr() { 1 } else { 0 });
    });
    if !args.magnitude.is_finite() || args.magnitude.abs() > 10.0 {
        bail!(
            "--magnitude {}: expected a number between -10 and 10",
            args.magnitude
        );
    }
    let mut frames =
        skin_core::frames::parse_frame_list(&args.frames).map_err(anyhow::Error::msg)?;
    // The magnitude ramps over the whole list, whichever chunk this task writes.
    let last = frames.iter().copied().max().unwrap_or(1).max(1);
    if let Some(c) = &args.chunk {
        let (i, n) = skin_core::frames::parse_chunk(c).map_err(anyhow::Error::msg)?;
        frames = skin_core::frames::chunk(&frames, i, n).to_vec();
    }
    if frames.len() > 1 && !args.output.to_string_lossy().contains('#') {
        bail!(
            "-o {}: a sequence needs `####` in the path for the frame number",
            args.output.display()
        );
    }
    let scene = match &args.scene {
        Some(p) => Scene::load(p)?,
        None => Scene::default(),
    };
    let (rest, _) = skin_core::mesh::load_gltf(&args.rest, &scene.skin)?;
    for &f in &frames {
        let m = args.magnitude * f as f32 / last as f32;
        let frame = Deformer::new(args.kind, m, &rest).deform(&rest);
        let path = skin_frame::frame_path(&args.output, f);
        skin_fixtures::glb::write_glb(&frame, &path)?;
        println!(
            "wrote {} ({} magnitude {m:.4})",
            path.display(),
            args.kind.name()
        );
    }
    Ok(())
}
