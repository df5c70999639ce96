//! Mesh files on disk: [`load_mesh`] (PLY or STL, by content then extension),
//! [`write_ply`] (binary little-endian, as the BOP toolkit and trimesh read it) and
//! `models_info.json` ([`model_info`], [`write_models_info`]).
//!
//! Parsing itself is `dcspose_vision::mesh` (pure, from bytes); this module only adds
//! the file reading and writing, and puts the path into every error.

use crate::scene::{write_json, ModelInfo, ModelsInfo};
use crate::BopError;
use dcspose_vision::mesh::{self, Mesh, MeshError, Units};
use std::path::{Path, PathBuf};

/// What went wrong loading or writing a mesh file; every variant names the path.
#[derive(Debug, thiserror::Error)]
pub enum MeshFileError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not a valid mesh (the error names the path and the place).
    #[error(transparent)]
    Parse(#[from] MeshError),
    /// The mesh is empty or otherwise cannot be described (`models_info`).
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Writing `models_info.json` failed.
    #[error(transparent)]
    Bop(#[from] BopError),
}

/// Reads a PLY or STL mesh and scales it from `units` to millimetres.
pub fn load_mesh(path: &Path, units: Units) -> Result<Mesh, MeshFileError> {
    let data = std::fs::read(path).map_err(|source| MeshFileError::Io {
        path: path.into(),
        source,
    })?;
    Ok(mesh::parse_mesh(&data, &path.display().to_string(), units)?)
}

/// Writes `mesh` as a binary little-endian PLY (with normals and colours when present).
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<(), MeshFileError> {
    mesh.validate(&path.display().to_string())?;
    std::fs::write(path, mesh::ply::write_ply(mesh)).map_err(|source| MeshFileError::Io {
        path: path.into(),
        source,
    })
}

/// The `models_info.json` entry of a mesh (no symmetries); `None` for an empty mesh.
pub fn model_info(mesh: &Mesh) -> Option<ModelInfo> {
    let i = mesh::mesh_info(mesh)?;
    Some(ModelInfo {
        diameter: i.diameter,
        min_x: i.min[0],
        min_y: i.min[1],
        min_z: i.min[2],
        size_x: i.size[0],
        size_y: i.size[1],
        size_z: i.size[2],
        symmetries_discrete: None,
        symmetries_continuous: None,
    })
}

/// Computes `models_info` for `(obj_id, mesh)` pairs and writes it to `path`.
pub fn write_models_info<'a>(
    path: &Path,
    meshes: impl IntoIterator<Item = (u32, &'a Mesh)>,
) -> Result<ModelsInfo, MeshFileError> {
    let mut info = ModelsInfo::new();
    for (id, m) in meshes {
        let entry = model_info(m).ok_or_else(|| MeshFileError::Invalid {
            path: path.into(),
            message: format!("object {id} has an empty mesh"),
        })?;
        info.insert(id, entry);
    }
    write_json(path, &info)?;
    Ok(info)
}
