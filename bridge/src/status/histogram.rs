//! Owns the status page's histograms: counting values into equal bins over a range
//! ([`Histogram`]), a "nice" range for values with no natural one ([`nice_ceiling`]),
//! and drawing one as inline SVG (bars with their counts as tooltips, the range and the
//! largest count as labels). No script and nothing fetched: the page works offline.

use std::fmt::Write;

/// Counts of values in `bins` equal bins over `[lo, hi]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub lo: f64,
    /// Upper edge of the last bin.
    pub hi: f64,
    /// Count per bin; values below `lo` count in the first bin, above `hi` in the last.
    pub counts: Vec<u32>,
}

impl Histogram {
    /// Counts `values` (non-finite ones are skipped) into `bins` bins (at least one)
    /// over `[lo, hi]` (`hi > lo`, else `lo + 1`).
    pub fn new(values: impl IntoIterator<Item = f64>, bins: usize, lo: f64, hi: f64) -> Self {
        let bins = bins.max(1);
        let hi = if hi > lo { hi } else { lo + 1.0 };
        let mut counts = vec![0u32; bins];
        let width = (hi - lo) / bins as f64;
        for v in values.into_iter().filter(|v| v.is_finite()) {
            let i = ((v - lo) / width).floor();
            let i = if i < 0.0 {
                0
            } else {
                (i as usize).min(bins - 1)
            };
            counts[i] += 1;
        }
        Self { lo, hi, counts }
    }

    /// Values counted.
    pub fn total(&self) -> u32 {
        self.counts.iter().sum()
    }

    /// The edges of bin `i`.
    pub fn edges(&self, i: usize) -> (f64, f64) {
        let w = (self.hi - self.lo) / self.counts.len() as f64;
        (self.lo + w * i as f64, self.lo + w * (i + 1) as f64)
    }

    /// An SVG picture, `id` as its element id, `unit` after the axis numbers (all
    /// three are the page's own constants, written as they are).
    pub fn svg(&self, id: &str, title: &str, unit: &str) -> String {
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let (w, h, left, bottom, top) = (SVG_W, SVG_H, 34.0, 22.0, 18.0);
        let plot_w = w - left - 8.0;
        let plot_h = h - bottom - top;
        let max = self.counts.iter().copied().max().unwrap_or(0).max(1);
        let bar_w = plot_w / self.counts.len() as f64;
        let mut s = String::new();
        let _ = write!(
            s,
            "<svg id=\"{id}\" class=\"hist\" xmlns=\"http://www.w3.org/2000/svg\" \
             width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">\
             <title>{title}</title>\
             <text x=\"{left}\" y=\"12\" class=\"t\">{title} (n = {n})</text>",
            n = self.total(),
        );
        let base = top + plot_h;
        let _ = write!(
            s,
            "<line x1=\"{left}\" y1=\"{base}\" x2=\"{x2}\" y2=\"{base}\" class=\"axis\"/>\
             <text x=\"{lx}\" y=\"{ty}\" class=\"l\" text-anchor=\"end\">{max}</text>\
             <text x=\"{lx}\" y=\"{base}\" class=\"l\" text-anchor=\"end\">0</text>",
            x2 = left + plot_w,
            lx = left - 4.0,
            ty = top + 8.0,
        );
        for (i, &c) in self.counts.iter().enumerate() {
            let bh = plot_h * c as f64 / max as f64;
            let x = left + bar_w * i as f64;
            let (a, b) = self.edges(i);
            let _ = write!(
                s,
                "<rect class=\"bar\" x=\"{x:.1}\" y=\"{y:.1}\" width=\"{bw:.1}\" height=\"{bh:.1}\">\
                 <title>{a}..{b}{unit}: {c}</title></rect>",
                y = base - bh,
                bw = (bar_w - 1.0).max(0.5),
                a = short(a),
                b = short(b),
            );
        }
        let ly = h - 6.0;
        let _ = write!(
            s,
            "<text x=\"{left}\" y=\"{ly}\" class=\"l\">{lo}</text>\
             <text x=\"{mx}\" y=\"{ly}\" class=\"l\" text-anchor=\"middle\">{mid}{unit}</text>\
             <text x=\"{rx}\" y=\"{ly}\" class=\"l\" text-anchor=\"end\">{hi}</text></svg>",
            lo = short(self.lo),
            mx = left + plot_w / 2.0,
            mid = short((self.lo + self.hi) / 2.0),
            rx = left + plot_w,
            hi = short(self.hi),
        );
        s
    }
}

/// The SVG's size in pixels.
pub const SVG_W: f64 = 420.0;
/// The SVG's size in pixels.
pub const SVG_H: f64 = 150.0;

/// A number as an axis writes it (at most 3 significant decimals, no trailing zeros).
fn short(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// The smallest of 1, 2, 5 times a power of ten that is at least `x` (1 for `x <= 0`).
pub fn nice_ceiling(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 || !x.is_finite() {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|v| *v >= x * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_fall_in_their_bins_and_outliers_in_the_end_bins() {
        let h = Histogram::new(
            [0.0, 0.05, 0.1, 0.55, 0.99, 1.0, 7.0, -3.0, f64::NAN],
            10,
            0.0,
            1.0,
        );
        assert_eq!(h.counts, [3, 1, 0, 0, 0, 1, 0, 0, 0, 3]);
        assert_eq!(h.total(), 8, "NaN is skipped");
        let (a, b) = h.edges(5);
        assert!(
            (a - 0.5).abs() < 1e-12 && (b - 0.6).abs() < 1e-12,
            "{a} {b}"
        );
        let empty = Histogram::new([], 0, 2.0, 2.0);
        assert_eq!((empty.counts.len(), empty.hi, empty.total()), (1, 3.0, 0));
    }

    #[test]
    fn nice_ceilings() {
        for (x, want) in [
            (0.0, 1.0),
            (0.3, 0.5),
            (1.0, 1.0),
            (1.2, 2.0),
            (42.0, 50.0),
            (51.0, 100.0),
            (200.0, 200.0),
        ] {
            assert_eq!(nice_ceiling(x), want, "{x}");
        }
    }

    /// The `height` of every bar, in order.
    fn bar_heights(svg: &str) -> Vec<f64> {
        svg.split("<rect class=\"bar\"")
            .skip(1)
            .map(|r| {
                let h = r.split("height=\"").nth(1).unwrap();
                h[..h.find('"').unwrap()].parse().unwrap()
            })
            .collect()
    }

    #[test]
    fn svg_bars_scale_to_the_largest_count() {
        let h = Histogram::new([1.0, 1.0, 1.0, 1.0, 3.0, 3.0], 4, 0.0, 4.0);
        let svg = h.svg("hist-x", "Cycle time", "ms");
        assert!(
            svg.starts_with("<svg id=\"hist-x\"") && svg.ends_with("</svg>"),
            "{svg}"
        );
        let hs = bar_heights(&svg);
        let full = SVG_H - 22.0 - 18.0;
        assert_eq!(hs, [0.0, full, 0.0, (full / 2.0 * 10.0).round() / 10.0]);
        assert!(svg.contains("<title>1..2 ms: 4</title>"), "{svg}");
        assert!(svg.contains("Cycle time (n = 6)"), "{svg}");
        let none = Histogram::new([], 3, 0.0, 1.0).svg("e", "Score", "");
        assert_eq!(bar_heights(&none), [0.0, 0.0, 0.0]);
    }
}
