//! `dcspose oni`: records a BOP scene folder (`scene_camera.json`, `rgb/`, `depth/`) as an
//! OpenNI2 `.oni` file that OpenNI2's file player plays (depth 16-bit mm, colour RGB888,
//! uncompressed), e.g. to run the daemon's OpenNI2 backend without a camera. The format
//! is described in docs/oni.md; the writer is `dcspose_hal::oni`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use dcspose_hal::oni::record_scene;

/// Arguments of `dcspose oni`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The BOP scene folder (`.../<scene_id:06>/`).
    #[arg(long)]
    pub scene: PathBuf,
    /// The `.oni` file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame rate the recording plays at.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
}

/// Runs `dcspose oni`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.fps == 0 {
        bail!("--fps must be at least 1");
    }
    let s = record_scene(&args.scene, &args.out, args.fps).with_context(|| {
        format!(
            "recording {} as {}",
            args.scene.display(),
            args.out.display()
        )
    })?;
    println!(
        "{}: {} frames of {}x{} at {} fps (hfov {:.2} deg, vfov {:.2} deg), {} bytes",
        args.out.display(),
        s.frames,
        s.spec.width,
        s.spec.height,
        s.spec.fps,
        s.spec.hfov.to_degrees(),
        s.spec.vfov.to_degrees(),
        s.bytes
    );
    if s.clamped > 0 {
        eprintln!(
            "warning: {} depth pixels beyond 65535 mm were clamped",
            s.clamped
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_scene_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let args = Args {
            scene: dir.path().join("000042"),
            out: dir.path().join("x.oni"),
            fps: 30,
        };
        let e = format!("{:#}", run(args).unwrap_err());
        assert!(
            e.contains("recording") && e.contains("000042") && e.contains("scene_camera.json"),
            "{e}"
        );
    }

    #[test]
    fn zero_fps_is_refused() {
        let args = Args {
            scene: "s".into(),
            out: "o.oni".into(),
            fps: 0,
        };
        assert!(run(args).unwrap_err().to_string().contains("--fps"));
    }
}
