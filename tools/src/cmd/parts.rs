//! `dcspose parts`: writes the procedural demo parts (`dcspose_vision::parts`) as a BOP
//! `models/` folder: `obj_XXXXXX.ply` (binary little-endian) and `models_info.json`.

use anyhow::Context;
use dcspose_bop::mesh_file::{write_models_info, write_ply};
use std::path::{Path, PathBuf};

/// Arguments of `dcspose parts`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output dataset folder; the meshes go to `OUT/models/`.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `dcspose parts`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let written = write_parts(&args.out)?;
    for (id, name, path) in &written {
        println!("obj {id:>2}  {name:<14} {}", path.display());
    }
    println!(
        "{} parts and models_info.json in {}",
        written.len(),
        args.out.join("models").display()
    );
    Ok(())
}

/// Writes every catalogue part under `out/models/`; returns `(obj_id, name, path)`.
pub fn write_parts(out: &Path) -> anyhow::Result<Vec<(u32, &'static str, PathBuf)>> {
    let models = out.join("models");
    std::fs::create_dir_all(&models)
        .with_context(|| format!("cannot create the models folder {}", models.display()))?;
    let parts = dcspose_vision::parts::catalogue();
    let mut written = Vec::new();
    for p in &parts {
        let path = models.join(format!("obj_{:06}.ply", p.obj_id));
        write_ply(&path, &p.mesh).with_context(|| format!("writing demo part {}", p.name))?;
        written.push((p.obj_id, p.name, path));
    }
    write_models_info(
        &models.join("models_info.json"),
        parts.iter().map(|p| (p.obj_id, &p.mesh)),
    )
    .context("writing models_info.json")?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_bop::mesh_file::load_mesh;
    use dcspose_bop::scene::{read_json, ModelsInfo};
    use dcspose_vision::mesh::Units;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dcspose-parts-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn writes_bop_models_folder() {
        let dir = scratch("ok");
        let written = write_parts(&dir).unwrap();
        let info: ModelsInfo = read_json(&dir.join("models/models_info.json")).unwrap();
        assert_eq!(info.len(), written.len());
        for (id, _, path) in &written {
            let m = load_mesh(path, Units::Millimetre).unwrap();
            let want = dcspose_bop::mesh_file::model_info(&m).unwrap();
            // JSON parsing need not round-trip the last bit of an f64.
            assert!((info[id].diameter - want.diameter).abs() < 1e-9 * want.diameter);
            assert!(info[id].diameter > 30.0);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unwritable_folder_gives_a_clear_error() {
        let dir = scratch("err");
        let blocker = dir.join("a_file");
        std::fs::write(&blocker, "not a folder").unwrap();
        let err = write_parts(&blocker.join("sub")).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("cannot create the models folder") && msg.contains("a_file/sub/models"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
