//! Triangle meshes in millimetres: the type, parsing (PLY, STL) and BOP `models_info`.
//!
//! Parsers take bytes and a name for error messages; reading files is the caller's job
//! (see the `dcspose-bop` crate), so this module stays free of I/O.

pub mod primitives;

use glam::Vec3;

/// An indexed triangle mesh, vertex coordinates in millimetres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (mm).
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals, as many as `vertices`.
    pub normals: Option<Vec<Vec3>>,
    /// Optional per-vertex colours, as many as `vertices`.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl Mesh {
    /// Axis-aligned bounds `(min, max)` of the vertices; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), v| (lo.min(*v), hi.max(*v))),
        )
    }
}
