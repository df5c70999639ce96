//! Owns the small plots `dcspose inspect` writes: a histogram (score distribution,
//! cycle times) with an optional marked value (the acceptance score, a percentile), and a
//! series of values in trigger order (cycle time per result). Axes are labelled with the
//! built-in font; no plotting library.

use super::font::{draw_text, text_size, LINE_H};
use super::{draw_line, fill_rect, Colour, BLACK};
use crate::image::RgbImage;
use glam::DVec2;

const W: u32 = 640;
const H: u32 = 320;
const LEFT: i32 = 56;
const RIGHT: i32 = 16;
const TOP: i32 = 28;
const BOTTOM: i32 = 36;
const BAR: Colour = [70, 110, 170];
const MARK: Colour = [220, 40, 40];
const GRID: Colour = [215, 215, 215];

/// Counts of `values` in `bins` equal bins over `lo..hi` (values outside are clamped into
/// the first or last bin; non-finite values are skipped).
pub fn histogram(values: &[f64], bins: usize, lo: f64, hi: f64) -> Vec<u32> {
    let bins = bins.max(1);
    let mut counts = vec![0u32; bins];
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    for v in values.iter().filter(|v| v.is_finite()) {
        let i = (((v - lo) / span) * bins as f64).floor();
        counts[(i.max(0.0) as usize).min(bins - 1)] += 1;
    }
    counts
}

/// The range a plot of `values` spans: `range` if given, else min..max of the finite
/// values (widened when they are all equal).
fn span_of(values: &[f64], range: Option<(f64, f64)>) -> (f64, f64) {
    if let Some(r) = range {
        return r;
    }
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let lo = finite.clone().fold(f64::INFINITY, f64::min);
    let hi = finite.fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        let pad = (lo.abs() * 0.05).max(0.5);
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

/// A short form of `v` for axis labels.
fn short(v: f64) -> String {
    if v.abs() >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// A white canvas with the title, the axes and the x axis' labels at `lo`, the middle
/// and `hi`; returns it with the plot area `(x0, y0, x1, y1)`.
fn canvas(title: &str, x_label: &str, lo: f64, hi: f64) -> (RgbImage, [i32; 4]) {
    let mut img = RgbImage::filled(W, H, [255, 255, 255]);
    let area = [LEFT, TOP, W as i32 - RIGHT, H as i32 - BOTTOM];
    draw_text(&mut img, LEFT, 8, title, 2, BLACK);
    let [x0, _, x1, y1] = area;
    for (f, v) in [(0.0, lo), (0.5, (lo + hi) / 2.0), (1.0, hi)] {
        let x = x0 + ((x1 - x0) as f64 * f) as i32;
        let s = short(v);
        let (tw, _) = text_size(&s, 1);
        draw_line(
            &mut img,
            DVec2::new(x as f64, y1 as f64),
            DVec2::new(x as f64, (y1 + 4) as f64),
            BLACK,
            1,
        );
        draw_text(&mut img, x - tw as i32 / 2, y1 + 7, &s, 1, BLACK);
    }
    let (lw, _) = text_size(x_label, 1);
    draw_text(
        &mut img,
        (x0 + x1) / 2 - lw as i32 / 2,
        y1 + 9 + LINE_H as i32,
        x_label,
        1,
        BLACK,
    );
    (img, area)
}

/// Draws the axes' lines and the y axis' labels (0 and `y_max`).
fn axes(img: &mut RgbImage, area: [i32; 4], y_max: f64) {
    let [x0, y0, x1, y1] = area;
    fill_rect(img, x0, y0, x1 - x0, 1, GRID);
    fill_rect(img, x0, y1, x1 - x0 + 1, 1, BLACK);
    fill_rect(img, x0, y0, 1, y1 - y0 + 1, BLACK);
    for (v, y) in [(0.0, y1), (y_max, y0)] {
        let s = short(v);
        let (tw, th) = text_size(&s, 1);
        draw_text(img, x0 - 6 - tw as i32, y - th as i32 / 2, &s, 1, BLACK);
    }
}

/// Draws a vertical marker at `v` with its label, if it lies in `lo..=hi`.
fn marker(img: &mut RgbImage, area: [i32; 4], lo: f64, hi: f64, v: f64, label: &str) {
    let [x0, y0, x1, y1] = area;
    if !(lo..=hi).contains(&v) {
        return;
    }
    let x = x0 + ((v - lo) / (hi - lo) * (x1 - x0) as f64).round() as i32;
    fill_rect(img, x, y0, 2, y1 - y0, MARK);
    draw_text(img, x + 4, y0 + 2, label, 1, MARK);
}

/// A histogram of `values` in `bins` bins over `range` (default: their min..max), with an
/// optional marked value and its label.
pub fn histogram_plot(
    values: &[f64],
    bins: usize,
    range: Option<(f64, f64)>,
    title: &str,
    x_label: &str,
    mark: Option<(f64, &str)>,
) -> RgbImage {
    let (lo, hi) = span_of(values, range);
    let counts = histogram(values, bins, lo, hi);
    let (mut img, area) = canvas(title, x_label, lo, hi);
    let [x0, y0, x1, y1] = area;
    let top = counts.iter().copied().max().unwrap_or(0).max(1);
    let bw = (x1 - x0) as f64 / counts.len() as f64;
    for (i, &c) in counts.iter().enumerate() {
        let h = ((y1 - y0) as f64 * c as f64 / top as f64).round() as i32;
        let bx = x0 + (i as f64 * bw).round() as i32;
        let bx1 = x0 + ((i + 1) as f64 * bw).round() as i32;
        fill_rect(&mut img, bx + 1, y1 - h, (bx1 - bx - 1).max(1), h, BAR);
    }
    axes(&mut img, area, top as f64);
    if let Some((v, label)) = mark {
        marker(&mut img, area, lo, hi, v, label);
    }
    img
}

/// `values` in order (one point per result, joined by lines) over a y range from 0 to
/// their maximum, with an optional horizontal marked value.
pub fn series_plot(
    values: &[f64],
    title: &str,
    x_label: &str,
    mark: Option<(f64, &str)>,
) -> RgbImage {
    let n = values.len();
    let (mut img, area) = canvas(title, x_label, 0.0, n.saturating_sub(1) as f64);
    let [x0, y0, x1, y1] = area;
    let top = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(mark.map_or(0.0, |m| m.0))
        .max(1e-9)
        * 1.05;
    let at = |i: usize, v: f64| {
        let fx = if n > 1 {
            i as f64 / (n - 1) as f64
        } else {
            0.5
        };
        DVec2::new(
            x0 as f64 + fx * (x1 - x0) as f64,
            y1 as f64 - (v / top).clamp(0.0, 1.0) * (y1 - y0) as f64,
        )
    };
    if let Some((v, label)) = mark {
        let y = at(0, v).y.round() as i32;
        fill_rect(&mut img, x0, y, x1 - x0, 1, MARK);
        draw_text(&mut img, x0 + 4, y - LINE_H as i32 - 1, label, 1, MARK);
    }
    let mut prev: Option<DVec2> = None;
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            prev = None;
            continue;
        }
        let p = at(i, v);
        if let Some(q) = prev {
            draw_line(&mut img, q, p, BAR, 1);
        }
        super::fill_disc(&mut img, p, 1.5, BAR);
        prev = Some(p);
    }
    axes(&mut img, area, top);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_and_clamps() {
        let c = histogram(
            &[0.0, 0.1, 0.55, 0.99, 1.0, 7.0, -3.0, f64::NAN],
            4,
            0.0,
            1.0,
        );
        assert_eq!(c, vec![3, 0, 1, 3]);
    }

    #[test]
    fn bars_are_as_tall_as_their_counts() {
        let img = histogram_plot(&[0.1, 0.1, 0.9], 2, Some((0.0, 1.0)), "S", "x", None);
        let [x0, y0, x1, y1] = [LEFT, TOP, W as i32 - RIGHT, H as i32 - BOTTOM];
        let column_height = |x: i32| {
            (y0..y1)
                .filter(|&y| *img.get(x as u32, y as u32) == BAR)
                .count() as i32
        };
        let left = column_height(x0 + (x1 - x0) / 4);
        let right = column_height(x0 + 3 * (x1 - x0) / 4);
        // The top row is the plot's grid line.
        assert!((left - (y1 - y0)).abs() <= 1, "{left}");
        assert!((right - (y1 - y0) / 2).abs() <= 1, "{right}");
    }

    #[test]
    fn marker_and_series_draw_inside_the_plot() {
        let img = histogram_plot(&[], 5, Some((0.0, 1.0)), "T", "x", Some((0.5, "MIN")));
        let x = LEFT + (W as i32 - RIGHT - LEFT) / 2;
        assert_eq!(*img.get(x as u32, (TOP + 40) as u32), MARK);
        let s = series_plot(&[10.0, 20.0, f64::NAN, 5.0], "C", "n", Some((15.0, "P99")));
        assert!(s.data.contains(&BAR));
        assert!(s.data.contains(&MARK));
    }
}
