//! Owns building a template bank: renders every template of a viewpoint grid for one mesh
//! (`dcspose_vision::template::render_template`, the one template renderer), extracts
//! their features with the ONNX extractor and writes the bank file (docs/bank-format.md).
//! `dcspose bank build` and the end-to-end tests call [`build_bank`].
//!
//! Rendering runs on rayon's pool, a batch at a time, on a producer thread; the extractor
//! session has one owner (the calling thread), which receives the rendered batches over a
//! bounded channel, so rendering batch `i + 1` overlaps extracting batch `i`.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dcspose_vision::geometry::Pose;
use dcspose_vision::matching::mask_words;
use dcspose_vision::pose::TemplateGeometry;
use dcspose_vision::preprocess::{cell_mask_into, to_input_planes, Crops, PreprocessError};
use dcspose_vision::template::{render_template, TemplateError, TemplateParams};
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::Mesh;
use rayon::prelude::*;

use crate::bank::{BankBuilder, BankError, BankInfo, DepthVariant, Preprocessing, TemplatePose};
use crate::extractor::{Extractor, ExtractorError};

/// Why a bank could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The model's crop is not a multiple of its feature grid.
    #[error("model crop {size} is not a multiple of its grid {cells}")]
    ModelShape {
        /// Crop size in pixels.
        size: u32,
        /// Feature grid cells per side.
        cells: u32,
    },
    /// A template could not be rendered.
    #[error("rendering template {index}")]
    Render {
        /// Template index in the grid.
        index: usize,
        /// What went wrong.
        #[source]
        source: TemplateError,
    },
    /// A template's crop could not be made network input or its mask reduced to cells.
    #[error("template {index}: preprocessing")]
    Preprocess {
        /// Template index in the grid.
        index: usize,
        /// What went wrong.
        #[source]
        source: PreprocessError,
    },
    /// The extractor failed.
    #[error("extracting template features")]
    Extract(#[from] ExtractorError),
    /// The grid has no template.
    #[error("the grid has no template")]
    EmptyGrid,
    /// Fewer templates were made than the grid has.
    #[error("only {made} of {want} templates were made")]
    Incomplete {
        /// Templates made.
        made: usize,
        /// Templates in the grid.
        want: usize,
    },
    /// Adding a template to the bank failed.
    #[error("adding a template to the bank")]
    Bank(#[source] BankError),
    /// Writing the bank file failed.
    #[error("writing {path}")]
    Write {
        /// The bank file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: BankError,
    },
}

/// One rendered template, ready for the extractor.
struct Rendered {
    index: usize,
    geometry: TemplateGeometry,
    rgb: Vec<f32>,
    depth: Vec<f32>,
    mask: Vec<u64>,
}

/// What a build measured.
#[derive(Debug, Clone, Copy)]
pub struct BuildStats {
    /// Templates written.
    pub templates: usize,
    /// Time spent rendering (summed over batches, wall clock of the render calls).
    pub render: Duration,
    /// Time the extractor ran.
    pub extract: Duration,
    /// Writing the file.
    pub write: Duration,
    /// The whole build.
    pub total: Duration,
}

/// What to build: one object's bank on one grid.
#[derive(Debug, Clone, Copy)]
pub struct BuildSpec<'a> {
    /// The object's mesh (millimetres).
    pub mesh: &'a Mesh,
    /// The object's id (BOP obj_id), stored in the bank.
    pub obj_id: u32,
    /// The viewpoint grid.
    pub grid: &'a TemplateGrid,
    /// Query depth variant the bank is labelled for.
    pub variant: DepthVariant,
    /// Templates per extractor batch (at least 1).
    pub batch: usize,
}

fn render_one(
    mesh: &Mesh,
    grid: &TemplateGrid,
    index: usize,
    size: u32,
    depth_channels: usize,
    cells: u32,
) -> Result<Rendered, BuildError> {
    let params = TemplateParams::default();
    let mut crops = Crops::new(size);
    let r = grid.rotation(index);
    let geometry = render_template(mesh, &r, &params, &mut crops)
        .map_err(|source| BuildError::Render { index, source })?;
    let px = (size * size) as usize;
    let mut rgb = vec![0f32; 3 * px];
    let mut depth = vec![0f32; depth_channels * px];
    to_input_planes(&crops, &mut rgb, &mut depth)
        .map_err(|source| BuildError::Preprocess { index, source })?;
    let mut cm = vec![0u8; (cells * cells) as usize];
    cell_mask_into(&crops.mask.data, size, cells, &mut cm)
        .map_err(|source| BuildError::Preprocess { index, source })?;
    let mut mask = vec![0u64; mask_words(cm.len())];
    for (c, &m) in cm.iter().enumerate() {
        if m != 0 {
            mask[c / 64] |= 1 << (c % 64);
        }
    }
    Ok(Rendered {
        index,
        geometry,
        rgb,
        depth,
        mask,
    })
}

fn bank_info(
    obj_id: u32,
    extractor: &Extractor,
    variant: DepthVariant,
    g: &TemplateGeometry,
) -> BankInfo {
    let sh = extractor.shape();
    BankInfo {
        object_id: obj_id,
        extractor_sha256: *extractor.sha256(),
        grid: sh.grid as u16,
        channels: sh.channels as u16,
        preprocessing: Preprocessing {
            variant,
            crop_size: sh.input_size as u32,
            depth_range: [1.0, 255.0],
            rgb_mean: [0.0; 3],
            rgb_std: [1.0; 3],
        },
        template_camera: [g.k.fx as f32, g.k.fy as f32, g.k.cx as f32, g.k.cy as f32],
    }
}

/// Builds the bank of `spec` with `extractor` and writes it to `out`; `progress` is called
/// with the number of templates finished after each batch.
pub fn build_bank(
    spec: &BuildSpec<'_>,
    extractor: &mut Extractor,
    out: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<BuildStats, BuildError> {
    let start = Instant::now();
    let (mesh, grid) = (spec.mesh, spec.grid);
    let sh = *extractor.shape();
    let (size, cells, dch) = (sh.input_size as u32, sh.grid as u32, sh.depth_channels);
    if cells == 0 || size % cells != 0 {
        return Err(BuildError::ModelShape { size, cells });
    }
    let n = grid.num_poses();
    let batch = spec.batch.max(1);
    let (tx, rx) = mpsc::sync_channel::<Result<(Vec<Rendered>, Duration), BuildError>>(2);
    let mut render_time = Duration::ZERO;
    let mut extract_time = Duration::ZERO;
    let mut builder: Option<BankBuilder> = None;
    std::thread::scope(|s| -> Result<(), BuildError> {
        s.spawn(move || {
            for first in (0..n).step_by(batch) {
                let t0 = Instant::now();
                let res: Result<Vec<Rendered>, BuildError> = (first..(first + batch).min(n))
                    .into_par_iter()
                    .map(|i| render_one(mesh, grid, i, size, dch, cells))
                    .collect();
                let failed = res.is_err();
                if tx.send(res.map(|r| (r, t0.elapsed()))).is_err() || failed {
                    return;
                }
            }
        });
        let mut rgb = Vec::new();
        let mut depth = Vec::new();
        let mut feats = Vec::new();
        let ol = extractor.output_len();
        for msg in rx.iter() {
            let (items, rt) = msg?;
            render_time += rt;
            let t0 = Instant::now();
            rgb.clear();
            depth.clear();
            for it in &items {
                rgb.extend_from_slice(&it.rgb);
                depth.extend_from_slice(&it.depth);
            }
            feats.resize(items.len() * ol, 0.0);
            extractor.extract_batch(items.len(), &rgb, &depth, &mut feats)?;
            extract_time += t0.elapsed();
            for (j, it) in items.iter().enumerate() {
                let g = &it.geometry;
                let b = builder.get_or_insert_with(|| {
                    BankBuilder::new(bank_info(spec.obj_id, extractor, spec.variant, g))
                });
                let (v, k) = grid.split(it.index);
                let rot = Pose::new(g.r, Default::default()).r_row_major();
                b.push(
                    TemplatePose {
                        index: it.index as u32,
                        view_id: v as u32,
                        inplane_id: k,
                        distance: g.distance as f32,
                        rotation: rot.map(|x| x as f32),
                        surface_depth: g.surface_depth as f32,
                    },
                    [
                        g.bbox.x as f32,
                        g.bbox.y as f32,
                        g.bbox.w as f32,
                        g.bbox.h as f32,
                    ],
                    &it.mask,
                    &feats[j * ol..(j + 1) * ol],
                )
                .map_err(BuildError::Bank)?;
            }
            progress(items.len());
        }
        Ok(())
    })?;
    let builder = builder.ok_or(BuildError::EmptyGrid)?;
    if builder.len() != n {
        return Err(BuildError::Incomplete {
            made: builder.len(),
            want: n,
        });
    }
    let t0 = Instant::now();
    builder.write(out).map_err(|source| BuildError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    Ok(BuildStats {
        templates: n,
        render: render_time,
        extract: extract_time,
        write: t0.elapsed(),
        total: start.elapsed(),
    })
}
