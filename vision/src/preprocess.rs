//! The crop-and-normalise rule that turns an RGB-D frame and a box into network inputs.
//!
//! Written once in docs/preprocessing.md and implemented identically here and in
//! `tools/train/dcspose_train/preprocess.py`; both are tested against the golden vectors in
//! `tests/data/golden/` (depth and mask bit-identical, RGB within one grey level).
//!
//! Summary: a square window around the centre of a BOP box `[x, y, w, h]`
//! (`w = x_max - x_min`), side `max(w, h) + 1` pixels, resampled to `n x n` (224 for the
//! network): RGB bilinear, depth and mask nearest-neighbour, everything outside the image 0.
//! Depth is then normalised to `u8`: near 255, far 1, invalid 0 ([`normalise_depth_into`]).
//! Scaling to the network's float range (ImageNet mean/std) is part of the ONNX model.
//!
//! The `*_into` functions write into caller-provided buffers and allocate nothing.

use crate::image::{BBox, DepthImage, GreyImage, MaskImage, RgbImage};

/// Side of the network's input crops.
pub const CROP_SIZE: u32 = 224;
/// Pixels per feature cell (224 / 28).
pub const FEATURE_STRIDE: u32 = 8;

/// Errors of the preprocessing functions.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PreprocessError {
    /// A box with negative width or height.
    #[error("bad box [{x}, {y}, {w}, {h}]: negative width or height")]
    BadBox {
        /// Left column.
        x: i32,
        /// Top row.
        y: i32,
        /// Width.
        w: i32,
        /// Height.
        h: i32,
    },
    /// An output buffer of the wrong length.
    #[error("{what} buffer has {got} elements, expected {expected}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length needed.
        expected: usize,
    },
    /// Input images of different sizes.
    #[error("{what} is {got_w}x{got_h}, expected {w}x{h}")]
    SizeMismatch {
        /// Which image.
        what: &'static str,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// Expected width.
        w: u32,
        /// Expected height.
        h: u32,
    },
    /// An output size of zero, or a crop that is not a multiple of the cell grid.
    #[error("bad output size {size} (cells {cells})")]
    BadSize {
        /// The crop side.
        size: u32,
        /// The cell grid side (0 where not applicable).
        cells: u32,
    },
    /// A depth mode that needs a mask was given none.
    #[error("depth mode {0:?} needs a mask")]
    MaskRequired(DepthMode),
    /// A box that is empty or not inside the frame ([`check_box_inside`]).
    #[error("bad box [{x}, {y}, {w}, {h}]: {why} (frame {width}x{height})")]
    OutsideFrame {
        /// Left column.
        x: i32,
        /// Top row.
        y: i32,
        /// Width.
        w: i32,
        /// Height.
        h: i32,
        /// The frame's width.
        width: u32,
        /// The frame's height.
        height: u32,
        /// What is wrong with it.
        why: &'static str,
    },
}

/// Checks that box `b` (BOP rule: it covers pixels `x..=x + w`, `y..=y + h`) has a
/// positive width and height and lies wholly inside a `width x height` frame. The sums
/// are taken in `i64`, so no box can overflow (`[i32::MAX, 0, 1, 1]` is refused).
pub fn check_box_inside(b: BBox, width: u32, height: u32) -> Result<(), PreprocessError> {
    let why = if b.w <= 0 || b.h <= 0 {
        Some("width and height must be positive")
    } else if b.x < 0 || b.y < 0 {
        Some("starts left of or above the frame")
    } else if i64::from(b.x) + i64::from(b.w) >= i64::from(width)
        || i64::from(b.y) + i64::from(b.h) >= i64::from(height)
    {
        Some("ends right of or below the frame")
    } else {
        None
    };
    match why {
        None => Ok(()),
        Some(why) => Err(PreprocessError::OutsideFrame {
            x: b.x,
            y: b.y,
            w: b.w,
            h: b.h,
            width,
            height,
            why,
        }),
    }
}

/// How the depth crop is normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthMode {
    /// Templates: only depth under the rendered mask (background removed).
    Template,
    /// Queries without a mask: every pixel with depth (holes removed).
    Basic,
    /// Queries with a known part mask: only the part's depth (the paper's best variant).
    Masked,
}

impl DepthMode {
    /// Whether the mode restricts normalisation to the mask.
    pub fn uses_mask(self) -> bool {
        !matches!(self, DepthMode::Basic)
    }
}

/// A square window in source pixel coordinates (pixel centres at integers, so source pixel
/// `i` covers `[i - 0.5, i + 0.5]`); it covers `[left, left + side] x [top, top + side]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropWindow {
    /// Left edge.
    pub left: f64,
    /// Top edge.
    pub top: f64,
    /// Side length in source pixels.
    pub side: f64,
}

impl CropWindow {
    /// The window of a BOP box (`w = x_max - x_min`): centre `(x + w/2, y + h/2)`, side
    /// `max(w, h) + 1`, so the box's outermost pixels lie fully inside.
    pub fn from_bbox(b: BBox) -> Result<Self, PreprocessError> {
        if b.w < 0 || b.h < 0 {
            return Err(PreprocessError::BadBox {
                x: b.x,
                y: b.y,
                w: b.w,
                h: b.h,
            });
        }
        let cx = f64::from(b.x) + f64::from(b.w) / 2.0;
        let cy = f64::from(b.y) + f64::from(b.h) / 2.0;
        // In f64: `max(w, h) + 1` overflows i32 for a box of width i32::MAX.
        let side = f64::from(b.w.max(b.h)) + 1.0;
        Ok(Self {
            left: cx - side / 2.0,
            top: cy - side / 2.0,
            side,
        })
    }

    /// Source coordinate of output pixel centre `u` along x (`left + (u + 0.5) * side / n`).
    #[inline]
    fn src_x(&self, u: u32, n: u32) -> f64 {
        let scale = self.side / n as f64;
        self.left + (u as f64 + 0.5) * scale
    }

    /// Source coordinate of output pixel centre `v` along y.
    #[inline]
    fn src_y(&self, v: u32, n: u32) -> f64 {
        let scale = self.side / n as f64;
        self.top + (v as f64 + 0.5) * scale
    }
}

/// Nearest source index (halves round up) or `None` outside `0..size`.
#[inline]
fn nearest(c: f64, size: u32) -> Option<usize> {
    let i = (c + 0.5).floor();
    (i >= 0.0 && i < size as f64).then_some(i as usize)
}

fn check_len(what: &'static str, got: usize, n: u32) -> Result<(), PreprocessError> {
    let expected = n as usize * n as usize;
    if n == 0 {
        return Err(PreprocessError::BadSize { size: n, cells: 0 });
    }
    if got != expected {
        return Err(PreprocessError::BufferSize {
            what,
            got,
            expected,
        });
    }
    Ok(())
}

/// Nearest-neighbour crop of any single-channel image into `out` (`n * n`, row-major);
/// output pixels whose nearest source pixel is outside the image get `T::default()`.
pub fn crop_nearest_into<T: Copy + Default>(
    src: &crate::image::Image<T>,
    win: &CropWindow,
    n: u32,
    out: &mut [T],
) -> Result<(), PreprocessError> {
    check_len("crop", out.len(), n)?;
    for v in 0..n {
        let row = &mut out[(v * n) as usize..((v + 1) * n) as usize];
        match nearest(win.src_y(v, n), src.height) {
            None => row.fill(T::default()),
            Some(yi) => {
                let srow = &src.data[yi * src.width as usize..(yi + 1) * src.width as usize];
                for (u, o) in row.iter_mut().enumerate() {
                    *o = match nearest(win.src_x(u as u32, n), src.width) {
                        Some(xi) => srow[xi],
                        None => T::default(),
                    };
                }
            }
        }
    }
    Ok(())
}

/// Bilinear crop of an RGB image into `out` (`n * n`): the four neighbours of each output
/// pixel centre weighted by distance, neighbours outside the image counting as 0; the
/// result is `floor(v + 0.5)` clamped to 0..255.
pub fn crop_rgb_into(
    src: &RgbImage,
    win: &CropWindow,
    n: u32,
    out: &mut [[u8; 3]],
) -> Result<(), PreprocessError> {
    check_len("rgb", out.len(), n)?;
    let (w, h) = (src.width as i64, src.height as i64);
    let px = |x: i64, y: i64| -> [f64; 3] {
        if x < 0 || y < 0 || x >= w || y >= h {
            [0.0; 3]
        } else {
            let p = src.data[(y * w + x) as usize];
            [p[0] as f64, p[1] as f64, p[2] as f64]
        }
    };
    for v in 0..n {
        let ys = win.src_y(v, n);
        let y0f = ys.floor();
        let fy = ys - y0f;
        let y0 = y0f as i64;
        for u in 0..n {
            let xs = win.src_x(u, n);
            let x0f = xs.floor();
            let fx = xs - x0f;
            let x0 = x0f as i64;
            let (p00, p01) = (px(x0, y0), px(x0 + 1, y0));
            let (p10, p11) = (px(x0, y0 + 1), px(x0 + 1, y0 + 1));
            let o = &mut out[(v * n + u) as usize];
            for c in 0..3 {
                let top = p00[c] * (1.0 - fx) + p01[c] * fx;
                let bot = p10[c] * (1.0 - fx) + p11[c] * fx;
                let val = top * (1.0 - fy) + bot * fy;
                o[c] = (val + 0.5).floor().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok(())
}

/// Normalises a depth crop (mm, 0 = none) to `u8` in `out`: valid pixels are those with
/// depth > 0 and, when `mask` is given, mask != 0. With `d_min`, `d_max` over the valid
/// pixels, `v = floor(1 + 254 * (d_max - d) / (d_max - d_min) + 0.5)` (near 255, far 1);
/// invalid pixels are 0; if `d_max == d_min` every valid pixel is 255.
pub fn normalise_depth_into(
    depth: &[f32],
    mask: Option<&[u8]>,
    out: &mut [u8],
) -> Result<(), PreprocessError> {
    if out.len() != depth.len() {
        return Err(PreprocessError::BufferSize {
            what: "depth output",
            got: out.len(),
            expected: depth.len(),
        });
    }
    if let Some(m) = mask {
        if m.len() != depth.len() {
            return Err(PreprocessError::BufferSize {
                what: "mask",
                got: m.len(),
                expected: depth.len(),
            });
        }
    }
    let valid = |i: usize| depth[i] > 0.0 && mask.is_none_or(|m| m[i] != 0);
    let (mut dmin, mut dmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, &d) in depth.iter().enumerate() {
        if valid(i) {
            dmin = dmin.min(d as f64);
            dmax = dmax.max(d as f64);
        }
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = if !valid(i) {
            0
        } else if dmax == dmin {
            255
        } else {
            let t = (dmax - depth[i] as f64) / (dmax - dmin);
            (1.0 + 254.0 * t + 0.5).floor() as u8
        };
    }
    Ok(())
}

/// The feature-cell mask of an `n x n` mask crop: cell `(i, j)` of the `cells x cells` grid
/// is 1 when any pixel of its `n / cells` block is non-zero.
pub fn cell_mask_into(
    mask: &[u8],
    n: u32,
    cells: u32,
    out: &mut [u8],
) -> Result<(), PreprocessError> {
    if cells == 0 || !n.is_multiple_of(cells) {
        return Err(PreprocessError::BadSize { size: n, cells });
    }
    check_len("mask", mask.len(), n)?;
    check_len("cell mask", out.len(), cells)?;
    let b = (n / cells) as usize;
    out.fill(0);
    for (y, row) in mask.chunks_exact(n as usize).enumerate() {
        for (x, &m) in row.iter().enumerate() {
            if m != 0 {
                out[(y / b) * cells as usize + x / b] = 1;
            }
        }
    }
    Ok(())
}

/// Network-ready crops of one box.
#[derive(Clone, Debug, PartialEq)]
pub struct Crops {
    /// RGB crop.
    pub rgb: RgbImage,
    /// Normalised depth, `u8` (near 255, far 1, none 0).
    pub depth: GreyImage,
    /// Mask crop, 0/1 (all 0 when no mask was given).
    pub mask: MaskImage,
}

impl Crops {
    /// Zeroed crops of side `n`, to be filled by [`preprocess_into`].
    pub fn new(n: u32) -> Self {
        Self {
            rgb: RgbImage::new(n, n),
            depth: GreyImage::new(n, n),
            mask: MaskImage::new(n, n),
        }
    }
}

/// Crops and normalises one box into `out` (side `out.rgb.width`); `scratch` holds the
/// depth crop in mm (`n * n`). Allocates nothing.
pub fn preprocess_into(
    rgb: &RgbImage,
    depth: &DepthImage,
    mask: Option<&MaskImage>,
    bbox: BBox,
    mode: DepthMode,
    out: &mut Crops,
    scratch: &mut [f32],
) -> Result<(), PreprocessError> {
    let (w, h) = (depth.width, depth.height);
    let same = |what, iw, ih| {
        if (iw, ih) == (w, h) {
            Ok(())
        } else {
            Err(PreprocessError::SizeMismatch {
                what,
                got_w: iw,
                got_h: ih,
                w,
                h,
            })
        }
    };
    same("rgb", rgb.width, rgb.height)?;
    if let Some(m) = mask {
        same("mask", m.width, m.height)?;
    }
    if mode.uses_mask() && mask.is_none() {
        return Err(PreprocessError::MaskRequired(mode));
    }
    let n = out.rgb.width;
    let win = CropWindow::from_bbox(bbox)?;
    crop_rgb_into(rgb, &win, n, &mut out.rgb.data)?;
    crop_nearest_into(depth, &win, n, scratch)?;
    match mask {
        Some(m) => {
            crop_nearest_into(m, &win, n, &mut out.mask.data)?;
            for v in out.mask.data.iter_mut() {
                *v = (*v != 0) as u8;
            }
        }
        None => check_len("mask", out.mask.data.len(), n).map(|_| out.mask.data.fill(0))?,
    }
    let m = mode.uses_mask().then_some(&out.mask.data[..]);
    normalise_depth_into(scratch, m, &mut out.depth.data)
}

/// Allocating convenience wrapper of [`preprocess_into`] for crops of side `n`.
pub fn preprocess(
    rgb: &RgbImage,
    depth: &DepthImage,
    mask: Option<&MaskImage>,
    bbox: BBox,
    mode: DepthMode,
    n: u32,
) -> Result<Crops, PreprocessError> {
    if n == 0 {
        return Err(PreprocessError::BadSize { size: n, cells: 0 });
    }
    let mut out = Crops::new(n);
    let mut scratch = vec![0.0f32; n as usize * n as usize];
    preprocess_into(rgb, depth, mask, bbox, mode, &mut out, &mut scratch)?;
    Ok(out)
}

/// Writes the crops as the ONNX model's inputs: `rgb` as planar `3 x n x n` and `depth` as
/// `k x n x n` (the normalised depth repeated in each of the `k` planes the model takes:
/// 1 for the dual-channel model, 3 for a trunk that wants depth as RGB), both `f32` in
/// 0..255 (the model scales them itself). The one conversion from a crop to network input:
/// bank building, queries and the parity tests all call it. Allocates nothing.
pub fn to_input_planes(
    crops: &Crops,
    rgb_out: &mut [f32],
    depth_out: &mut [f32],
) -> Result<(), PreprocessError> {
    let px = crops.rgb.data.len();
    if rgb_out.len() != 3 * px {
        return Err(PreprocessError::BufferSize {
            what: "rgb plane",
            got: rgb_out.len(),
            expected: 3 * px,
        });
    }
    if px == 0
        || depth_out.is_empty()
        || !depth_out.len().is_multiple_of(px)
        || crops.depth.data.len() != px
    {
        return Err(PreprocessError::BufferSize {
            what: "depth planes",
            got: depth_out.len(),
            expected: px,
        });
    }
    for (i, p) in crops.rgb.data.iter().enumerate() {
        for (c, &v) in p.iter().enumerate() {
            rgb_out[c * px + i] = f32::from(v);
        }
    }
    for plane in depth_out.chunks_exact_mut(px) {
        for (o, &d) in plane.iter_mut().zip(&crops.depth.data) {
            *o = f32::from(d);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_of_box_covers_pixel_extent() {
        let w = CropWindow::from_bbox(BBox {
            x: 10,
            y: 20,
            w: 20,
            h: 10,
        })
        .unwrap();
        assert_eq!(w.side, 21.0);
        assert_eq!(w.left, 9.5);
        assert_eq!(w.top, 14.5);
        // With n == side, output pixel u samples source pixel 10 + u exactly.
        assert_eq!(w.src_x(0, 21), 10.0);
        assert_eq!(w.src_x(20, 21), 30.0);
        assert!(CropWindow::from_bbox(BBox {
            x: 0,
            y: 0,
            w: -1,
            h: 3
        })
        .is_err());
    }

    /// Issue 10, defect 3: boxes outside the frame are refused, without i32 overflow.
    #[test]
    fn boxes_outside_the_frame_are_refused_without_overflow() {
        let b = |x, y, w, h| BBox { x, y, w, h };
        let why = |r: Result<(), PreprocessError>| match r {
            Err(PreprocessError::OutsideFrame { why, .. }) => why,
            other => panic!("expected OutsideFrame, got {other:?}"),
        };
        assert!(why(check_box_inside(b(i32::MAX, 0, 1, 1), 640, 480)).contains("ends right"));
        assert!(why(check_box_inside(b(0, 0, i32::MAX, i32::MAX), 640, 480)).contains("ends"));
        assert!(why(check_box_inside(b(-5, 10, 20, 20), 640, 480)).contains("starts"));
        assert!(why(check_box_inside(b(10, i32::MIN, 20, 20), 640, 480)).contains("starts"));
        assert!(why(check_box_inside(b(10, 10, 0, 20), 640, 480)).contains("positive"));
        assert!(why(check_box_inside(b(10, 10, 20, -3), 640, 480)).contains("positive"));
        // Partly outside: the last column (x + w) would be column 640.
        assert!(why(check_box_inside(b(600, 10, 40, 20), 640, 480)).contains("ends right"));
        assert!(why(check_box_inside(b(10, 470, 20, 10), 640, 480)).contains("ends"));
        check_box_inside(b(600, 10, 39, 20), 640, 480).unwrap();
        check_box_inside(b(0, 0, 639, 479), 640, 480).unwrap();
        // The crop window of a huge box is finite (no overflow, no panic in debug).
        let w = CropWindow::from_bbox(b(i32::MAX, 0, i32::MAX, 1)).unwrap();
        assert_eq!(w.side, f64::from(i32::MAX) + 1.0);
    }

    #[test]
    fn identity_crop_reproduces_pixels_and_zero_fill_outside() {
        let mut img = RgbImage::new(4, 4);
        for (i, p) in img.data.iter_mut().enumerate() {
            *p = [i as u8 * 10, 7, 200];
        }
        let win = CropWindow::from_bbox(BBox {
            x: 0,
            y: 0,
            w: 3,
            h: 3,
        })
        .unwrap();
        let mut out = vec![[0u8; 3]; 16];
        crop_rgb_into(&img, &win, 4, &mut out).unwrap();
        assert_eq!(out, img.data);
        // Shift the window half out of the image: the left two columns are outside.
        let shifted = CropWindow { left: -2.5, ..win };
        let mut d = DepthImage::filled(4, 4, 500.0);
        *d.get_mut(0, 0) = 0.0;
        let mut dc = vec![1.0f32; 16];
        crop_nearest_into(&d, &shifted, 4, &mut dc).unwrap();
        assert_eq!(&dc[0..4], &[0.0, 0.0, 0.0, 500.0]);
        crop_rgb_into(&img, &shifted, 4, &mut out).unwrap();
        assert_eq!(out[0], [0, 0, 0]);
        assert_eq!(out[2], img.data[0]);
    }

    #[test]
    fn depth_normalisation_near_is_255_far_is_1() {
        let depth = [0.0, 500.0, 600.0, 550.0];
        let mut out = [9u8; 4];
        normalise_depth_into(&depth, None, &mut out).unwrap();
        assert_eq!(out, [0, 255, 1, 128]);
        normalise_depth_into(&depth, Some(&[1, 0, 0, 1]), &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 255]); // one valid pixel: flat
        normalise_depth_into(&depth, Some(&[1, 0, 0, 0]), &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 0]); // the only masked pixel is a hole
    }

    #[test]
    fn input_planes_are_planar_and_repeat_depth() {
        let mut crops = Crops::new(2);
        crops.rgb.data = vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]];
        crops.depth.data = vec![255, 1, 0, 128];
        let mut rgb = [0.0; 12];
        let mut depth = [9.0; 12];
        to_input_planes(&crops, &mut rgb, &mut depth).unwrap();
        assert_eq!(rgb[..4], [1.0, 4.0, 7.0, 10.0]);
        assert_eq!(rgb[8..], [3.0, 6.0, 9.0, 12.0]);
        for plane in depth.chunks_exact(4) {
            assert_eq!(plane, [255.0, 1.0, 0.0, 128.0]);
        }
        let mut one = [0.0; 4];
        to_input_planes(&crops, &mut rgb, &mut one).unwrap();
        assert_eq!(one, [255.0, 1.0, 0.0, 128.0]);
        assert!(to_input_planes(&crops, &mut rgb, &mut [0.0; 5]).is_err());
        assert!(to_input_planes(&crops, &mut [0.0; 11], &mut one).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let rgb = RgbImage::new(4, 4);
        let depth = DepthImage::new(4, 3);
        let b = BBox {
            x: 0,
            y: 0,
            w: 2,
            h: 2,
        };
        assert!(matches!(
            preprocess(&rgb, &depth, None, b, DepthMode::Basic, 8),
            Err(PreprocessError::SizeMismatch { what: "rgb", .. })
        ));
        let depth = DepthImage::new(4, 4);
        assert_eq!(
            preprocess(&rgb, &depth, None, b, DepthMode::Masked, 8),
            Err(PreprocessError::MaskRequired(DepthMode::Masked))
        );
        let mut out = [0u8; 4];
        assert!(cell_mask_into(&[0; 9], 3, 2, &mut out).is_err());
    }
}
