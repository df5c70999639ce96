//! Intensity edges of the colour frame: the outline evidence that depth lacks for thin
//! parts (docs/ppf.md, "RGB edges").
//!
//! A plate a few millimetres thick lying on a table barely steps the depth, so the
//! verification's depth-step rule calls its outline unsupported whether the pose is right
//! or shifted by a centimetre. Its outline is usually plain in the colour image (another
//! reflectance, another shading). [`rgb_edges`] marks the pixels where the grey level
//! changes fast: grey = mean of R, G, B; a 3 x 3 binomial blur (the sensor's noise); the
//! Sobel gradient; a pixel is an edge where the gradient reaches
//! [`EdgeParams::min_gradient`] grey levels per pixel. The map is then grown by
//! [`EdgeParams::grow`] pixels (a square), so that an outline rendered a pixel or two off
//! still finds the edge. The verifier reads it as one more kind of outline support
//! ([`crate::verify::OutlineEvidence`]), where the measured surfaces on the edge's two
//! sides are parallel ([`crate::verify::VerifyParams::edge_slope_tol`]).
//!
//! Cost: five passes over the frame (grey, two blur passes, the gradient, the growth); not
//! timed on its own, as the joint selection leaves it off by default.

use crate::image::{MaskImage, RgbImage};

/// Edge-map settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeParams {
    /// Least gradient magnitude (grey levels per pixel, after the blur) of an edge pixel.
    pub min_gradient: f32,
    /// Edge pixels are grown by this many pixels in every direction (a square).
    pub grow: u32,
}

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            min_gradient: 6.0,
            grow: 1,
        }
    }
}

/// Scratch buffers for [`rgb_edges`] (no allocation once sized).
#[derive(Debug, Default)]
pub struct EdgeScratch {
    grey: Vec<f32>,
    blur: Vec<f32>,
    raw: Vec<u8>,
    rows: Vec<u8>,
}

/// Writes the edge map of `rgb` into `out` (resized to the frame; 1 = edge, 0 = not).
pub fn rgb_edges(rgb: &RgbImage, params: &EdgeParams, out: &mut MaskImage, s: &mut EdgeScratch) {
    let (w, h) = (rgb.width as usize, rgb.height as usize);
    out.width = rgb.width;
    out.height = rgb.height;
    out.data.clear();
    out.data.resize(w * h, 0);
    if w < 3 || h < 3 || rgb.data.len() != w * h {
        return;
    }
    s.grey.clear();
    s.grey.extend(
        rgb.data
            .iter()
            .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0),
    );
    // Separable binomial blur [1 2 1] / 4, rows then columns (borders: clamped).
    s.blur.clear();
    s.blur.resize(w * h, 0.0);
    for y in 0..h {
        let row = &s.grey[y * w..(y + 1) * w];
        for x in 0..w {
            let l = row[x.saturating_sub(1)];
            let r = row[(x + 1).min(w - 1)];
            s.blur[y * w + x] = 0.25 * (l + 2.0 * row[x] + r);
        }
    }
    for y in 0..h {
        let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            s.grey[y * w + x] =
                0.25 * (s.blur[up * w + x] + 2.0 * s.blur[y * w + x] + s.blur[down * w + x]);
        }
    }
    // Sobel: its kernels weigh the slope 8 times, so |g| / 8 is grey levels per pixel.
    let g = &s.grey;
    let min2 = (8.0 * params.min_gradient).powi(2);
    s.raw.clear();
    s.raw.resize(w * h, 0);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let at = |dx: isize, dy: isize| {
                g[(y as isize + dy) as usize * w + (x as isize + dx) as usize]
            };
            let gx =
                at(1, -1) + 2.0 * at(1, 0) + at(1, 1) - at(-1, -1) - 2.0 * at(-1, 0) - at(-1, 1);
            let gy =
                at(-1, 1) + 2.0 * at(0, 1) + at(1, 1) - at(-1, -1) - 2.0 * at(0, -1) - at(1, -1);
            if gx * gx + gy * gy >= min2 {
                s.raw[y * w + x] = 1;
            }
        }
    }
    grow(
        &s.raw,
        w,
        h,
        params.grow as usize,
        &mut s.rows,
        &mut out.data,
    );
}

/// `out` = `raw` grown by `r` pixels (a square): a horizontal pass into `rows` (scratch)
/// by the distance to the nearest set pixel of the row, then a vertical one into `out`.
fn grow(raw: &[u8], w: usize, h: usize, r: usize, rows: &mut Vec<u8>, out: &mut [u8]) {
    if r == 0 {
        out.copy_from_slice(raw);
        return;
    }
    rows.clear();
    rows.resize(w * h, 0);
    for y in 0..h {
        let src = &raw[y * w..(y + 1) * w];
        let dst = &mut rows[y * w..(y + 1) * w];
        let mut last: Option<usize> = None;
        for x in 0..w {
            if src[x] != 0 {
                last = Some(x);
            }
            if last.is_some_and(|l| x - l <= r) {
                dst[x] = 1;
            }
        }
        let mut next: Option<usize> = None;
        for x in (0..w).rev() {
            if src[x] != 0 {
                next = Some(x);
            }
            if next.is_some_and(|n| n - x <= r) {
                dst[x] = 1;
            }
        }
    }
    for x in 0..w {
        let mut last: Option<usize> = None;
        for y in 0..h {
            if rows[y * w + x] != 0 {
                last = Some(y);
            }
            out[y * w + x] = u8::from(last.is_some_and(|l| y - l <= r));
        }
        let mut next: Option<usize> = None;
        for y in (0..h).rev() {
            if rows[y * w + x] != 0 {
                next = Some(y);
            }
            if next.is_some_and(|n| n - y <= r) {
                out[y * w + x] = 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of grey `a` left of column `edge` and `b` from it on, with +-`noise`
    /// deterministic speckle.
    fn step(a: u8, b: u8, edge: usize, noise: i32) -> RgbImage {
        let (w, h) = (64u32, 48u32);
        let mut img = RgbImage::new(w, h);
        let mut state = 12345u32;
        for y in 0..h as usize {
            for x in 0..w as usize {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                let n = ((state >> 16) % (2 * noise as u32 + 1)) as i32 - noise;
                let base = if x < edge { a } else { b } as i32;
                let v = (base + n).clamp(0, 255) as u8;
                img.data[y * w as usize + x] = [v, v, v];
            }
        }
        img
    }

    #[test]
    fn a_reflectance_step_is_an_edge_and_sensor_noise_is_not() {
        let img = step(90, 140, 30, 4);
        let mut out = MaskImage::new(0, 0);
        let mut s = EdgeScratch::default();
        rgb_edges(&img, &EdgeParams::default(), &mut out, &mut s);
        let w = img.width as usize;
        for y in 3..45 {
            // The step (between columns 29 and 30) and the grown pixel beside it.
            for x in 28..=31 {
                assert_eq!(out.data[y * w + x], 1, "edge missing at ({x}, {y})");
            }
            // Flat noise far from the step.
            for x in (3..24).chain(37..61) {
                assert_eq!(out.data[y * w + x], 0, "noise marked at ({x}, {y})");
            }
        }
    }

    #[test]
    fn growing_reaches_exactly_the_set_distance() {
        let img = step(60, 200, 20, 0);
        let mut out = MaskImage::new(0, 0);
        let mut s = EdgeScratch::default();
        let tight = EdgeParams {
            grow: 0,
            ..EdgeParams::default()
        };
        rgb_edges(&img, &tight, &mut out, &mut s);
        let w = img.width as usize;
        let cols =
            |m: &MaskImage| -> Vec<usize> { (0..w).filter(|&x| m.data[10 * w + x] != 0).collect() };
        let narrow = cols(&out);
        assert!(!narrow.is_empty());
        let wide_p = EdgeParams {
            grow: 2,
            ..EdgeParams::default()
        };
        rgb_edges(&img, &wide_p, &mut out, &mut s);
        let wide = cols(&out);
        assert_eq!(wide.first().copied(), narrow.first().map(|x| x - 2));
        assert_eq!(wide.last().copied(), narrow.last().map(|x| x + 2));
        assert_eq!(wide.len(), narrow.len() + 4, "the band is contiguous");
    }
}
