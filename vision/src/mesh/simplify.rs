//! Vertex clustering (Rossignac and Borrel 1993): a coarser copy of a mesh for rendering
//! at the verifier's resolution. Vertices are binned into cubic cells of a given size,
//! each cell's vertices become their mean, faces that collapse are dropped. Every vertex
//! moves by less than a cell's diagonal, so the surface and silhouette move by less than
//! that too: at a cell of 1 mm, far inside the verification's 8 mm depth tolerance and
//! under a pixel at working distance, while a part modelled with 80,000 faces renders
//! with a few thousand.

use std::collections::HashMap;

use glam::Vec3;

use super::Mesh;

/// The mesh with its vertices clustered into cells of `cell` mm: each cell's vertices
/// replaced by their mean, faces that lose a corner dropped, each remaining face once.
/// Normals and colours are dropped (the renderer then culls nothing and shades by face
/// normals, whatever the faces' winding). A `cell` that is not positive and finite
/// returns a copy.
pub fn cluster_vertices(mesh: &Mesh, cell: f32) -> Mesh {
    if !(cell > 0.0 && cell.is_finite()) {
        return mesh.clone();
    }
    let mut index: HashMap<[i32; 3], u32> = HashMap::with_capacity(mesh.vertices.len());
    let mut sums: Vec<(Vec3, u32)> = Vec::new();
    let remap: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|v| {
            let key = (*v / cell).floor().as_ivec3().to_array();
            let i = *index.entry(key).or_insert_with(|| {
                sums.push((Vec3::ZERO, 0));
                (sums.len() - 1) as u32
            });
            let s = &mut sums[i as usize];
            s.0 += *v;
            s.1 += 1;
            i
        })
        .collect();
    let vertices: Vec<Vec3> = sums.iter().map(|(s, n)| *s / *n as f32).collect();
    let mut seen: HashMap<[u32; 3], ()> = HashMap::with_capacity(mesh.faces.len());
    let mut faces = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let Some(g) = f
            .iter()
            .map(|&i| remap.get(i as usize).copied())
            .collect::<Option<Vec<u32>>>()
        else {
            continue;
        };
        let g = [g[0], g[1], g[2]];
        if g[0] == g[1] || g[1] == g[2] || g[0] == g[2] {
            continue;
        }
        // The same face in the same winding once (rotated to its smallest index first).
        let r = (0..3).min_by_key(|&j| g[j]).unwrap_or(0);
        let key = [g[r], g[(r + 1) % 3], g[(r + 2) % 3]];
        if seen.insert(key, ()).is_none() {
            faces.push(g);
        }
    }
    Mesh::from_faces(vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives::{cuboid, uv_sphere};

    #[test]
    fn a_coarse_mesh_keeps_its_faces_and_a_fine_one_loses_most() {
        let boxed = cuboid(Vec3::new(80.0, 50.0, 35.0));
        let same = cluster_vertices(&boxed, 1.0);
        assert_eq!(same.faces.len(), boxed.faces.len());
        assert_eq!(same.vertices.len(), boxed.vertices.len());
        // A fine sphere: about 80,000 triangles, rings 0.3 mm apart.
        let fine = uv_sphere(20.0, 200, 200);
        let coarse = cluster_vertices(&fine, 1.0);
        assert!(
            coarse.faces.len() * 5 < fine.faces.len(),
            "{} -> {}",
            fine.faces.len(),
            coarse.faces.len()
        );
        // Every vertex stays on the sphere within a cell's diagonal.
        let worst = coarse
            .vertices
            .iter()
            .map(|v| (v.length() - 20.0).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 3f32.sqrt(), "{worst}");
        assert!(coarse
            .faces
            .iter()
            .flatten()
            .all(|&i| (i as usize) < coarse.vertices.len()));
    }

    #[test]
    fn no_face_is_degenerate_or_twice_and_a_bad_cell_copies() {
        let fine = uv_sphere(10.0, 120, 120);
        let coarse = cluster_vertices(&fine, 2.0);
        let mut keys = std::collections::HashSet::new();
        for f in &coarse.faces {
            assert!(f[0] != f[1] && f[1] != f[2] && f[0] != f[2], "{f:?}");
            let r = (0..3).min_by_key(|&j| f[j]).unwrap();
            assert!(keys.insert([f[r], f[(r + 1) % 3], f[(r + 2) % 3]]), "{f:?}");
        }
        assert_eq!(cluster_vertices(&fine, 0.0), fine);
        assert_eq!(cluster_vertices(&fine, f32::NAN), fine);
    }
}
