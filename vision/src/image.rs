//! Small owned, row-major image buffers used across the pipeline.
//!
//! Depth is `f32` millimetres along the optical axis with `0.0` meaning "no measurement";
//! masks are `u8` with `0` outside and non-zero inside.

/// A row-major image of `T` with its size.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major pixels, `width * height` of them.
    pub data: Vec<T>,
}

/// Depth in millimetres, `0.0` where there is none.
pub type DepthImage = Image<f32>;
/// A binary mask: `0` outside, non-zero inside.
pub type MaskImage = Image<u8>;
/// An 8-bit grey image.
pub type GreyImage = Image<u8>;
/// An 8-bit RGB image.
pub type RgbImage = Image<[u8; 3]>;

impl<T: Clone> Image<T> {
    /// An image filled with `value`.
    pub fn filled(width: u32, height: u32, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }

    /// Wraps a buffer; `None` if its length does not match the size.
    pub fn from_vec(width: u32, height: u32, data: Vec<T>) -> Option<Self> {
        (data.len() == width as usize * height as usize).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// The pixel at column `x`, row `y` (panics when out of range).
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> &T {
        &self.data[y as usize * self.width as usize + x as usize]
    }

    /// A mutable reference to the pixel at column `x`, row `y`.
    #[inline]
    pub fn get_mut(&mut self, x: u32, y: u32) -> &mut T {
        &mut self.data[y as usize * self.width as usize + x as usize]
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True for a 0x0 image.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

impl<T: Clone + Default> Image<T> {
    /// An image filled with `T::default()`.
    pub fn new(width: u32, height: u32) -> Self {
        Self::filled(width, height, T::default())
    }
}

/// The 4-neighbours of pixel `i` of a row-major image `w` pixels wide and `h` high.
pub fn neighbours4(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % w, i / w);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < w).then(|| i + 1),
        (y > 0).then(|| i - w),
        (y + 1 < h).then(|| i + w),
    ]
    .into_iter()
    .flatten()
}

/// An axis-aligned pixel box `[x, y, w, h]` in BOP's integer convention.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct BBox {
    /// Left column.
    pub x: i32,
    /// Top row.
    pub y: i32,
    /// Width.
    pub w: i32,
    /// Height.
    pub h: i32,
}

impl BBox {
    /// The box of the non-zero pixels of `mask` as BOP's `scene_gt_info` writes it
    /// (`w = x_max - x_min`, `h = y_max - y_min`, the bop_toolkit `calc_2d_bbox` rule),
    /// or `None` for an empty mask. See docs/conventions.md for the box rule.
    pub fn of_mask(mask: &MaskImage) -> Option<BBox> {
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
        for y in 0..mask.height {
            let row = &mask.data[(y * mask.width) as usize..((y + 1) * mask.width) as usize];
            for (x, &m) in row.iter().enumerate() {
                if m != 0 {
                    let x = x as u32;
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        (x0 != u32::MAX).then(|| BBox {
            x: x0 as i32,
            y: y0 as i32,
            w: (x1 - x0) as i32,
            h: (y1 - y0) as i32,
        })
    }

    /// The box as BOP's `[x, y, w, h]`.
    pub fn to_array(&self) -> [i32; 4] {
        [self.x, self.y, self.w, self.h]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bbox_of_mask_follows_bop_rule() {
        let mut m = MaskImage::new(10, 8);
        *m.get_mut(2, 3) = 1;
        *m.get_mut(5, 6) = 1;
        assert_eq!(
            BBox::of_mask(&m),
            Some(BBox {
                x: 2,
                y: 3,
                w: 3,
                h: 3
            })
        );
        assert_eq!(BBox::of_mask(&MaskImage::new(4, 4)), None);
    }
}
