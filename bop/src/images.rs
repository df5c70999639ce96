//! Image files: 16-bit depth PNGs scaled by `depth_scale`, 8-bit RGB and grey images,
//! and 0/255 masks, converted to and from the vision crate's buffers.

use crate::error::{BopError, Result};
use dcspose_vision::{DepthImage, GreyImage, MaskImage, RgbImage};
use image::{ImageBuffer, Luma, Rgb};
use std::path::Path;

fn open(path: &Path) -> Result<image::DynamicImage> {
    let reader = image::ImageReader::open(path).map_err(|e| BopError::io(path, e))?;
    let reader = reader
        .with_guessed_format()
        .map_err(|e| BopError::io(path, e))?;
    reader.decode().map_err(|e| BopError::Image {
        path: path.into(),
        source: e,
    })
}

fn save<P, C>(path: &Path, buf: &ImageBuffer<P, C>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| BopError::io(parent, e))?;
    }
    buf.save(path).map_err(|e| BopError::Image {
        path: path.into(),
        source: e,
    })
}

/// Reads a 16-bit depth PNG and scales it to millimetres (`mm = value * depth_scale`).
pub fn read_depth(path: &Path, depth_scale: f64) -> Result<DepthImage> {
    let img = open(path)?;
    let img = match img {
        image::DynamicImage::ImageLuma16(b) => b,
        other => {
            return Err(BopError::invalid(
                path,
                format!("depth must be a 16-bit grey PNG, found {:?}", other.color()),
            ))
        }
    };
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|v| (v as f64 * depth_scale) as f32)
        .collect();
    Ok(DepthImage {
        width: w,
        height: h,
        data,
    })
}

/// Depth (mm) as 16-bit values `round(mm / depth_scale)`, saturating at 65535; `0` stays
/// "no measurement". `path` names the file in errors.
fn depth_buffer(
    path: &Path,
    depth: &DepthImage,
    depth_scale: f64,
) -> Result<ImageBuffer<Luma<u16>, Vec<u16>>> {
    let data: Vec<u16> = depth
        .data
        .iter()
        .map(|&mm| (mm as f64 / depth_scale).round().clamp(0.0, 65535.0) as u16)
        .collect();
    ImageBuffer::<Luma<u16>, _>::from_raw(depth.width, depth.height, data)
        .ok_or_else(|| BopError::invalid(path, "depth buffer size does not match its dimensions"))
}

/// Writes depth (mm) as a 16-bit PNG with `value = round(mm / depth_scale)`, saturating
/// at 65535; `0` stays "no measurement".
pub fn write_depth(path: &Path, depth: &DepthImage, depth_scale: f64) -> Result<()> {
    save(path, &depth_buffer(path, depth, depth_scale)?)
}

/// The PNG file [`write_depth`] writes, in memory (for writers that do their own file
/// I/O; `path` names the file in errors).
pub fn encode_depth_png(path: &Path, depth: &DepthImage, depth_scale: f64) -> Result<Vec<u8>> {
    png_bytes(path, &depth_buffer(path, depth, depth_scale)?)
}

/// The PNG file [`write_rgb`] writes for a `.png` path, in memory.
pub fn encode_rgb_png(path: &Path, rgb: &RgbImage) -> Result<Vec<u8>> {
    png_bytes(path, &rgb_buffer(path, rgb)?)
}

fn png_bytes<P, C>(path: &Path, buf: &ImageBuffer<P, C>) -> Result<Vec<u8>>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut out = std::io::Cursor::new(Vec::new());
    buf.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| BopError::Image {
            path: path.into(),
            source: e,
        })?;
    Ok(out.into_inner())
}

/// Reads a colour image (PNG or JPEG) as RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    let img = open(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    Ok(RgbImage {
        width: w,
        height: h,
        data,
    })
}

/// Writes an RGB image (format from the extension).
pub fn write_rgb(path: &Path, rgb: &RgbImage) -> Result<()> {
    save(path, &rgb_buffer(path, rgb)?)
}

fn rgb_buffer(path: &Path, rgb: &RgbImage) -> Result<ImageBuffer<Rgb<u8>, Vec<u8>>> {
    let raw: Vec<u8> = rgb.data.iter().flatten().copied().collect();
    ImageBuffer::<Rgb<u8>, _>::from_raw(rgb.width, rgb.height, raw)
        .ok_or_else(|| BopError::invalid(path, "RGB buffer size does not match its dimensions"))
}

/// Reads an 8-bit grey image (converting colour if needed).
pub fn read_grey(path: &Path) -> Result<GreyImage> {
    let img = open(path)?.into_luma8();
    let (w, h) = img.dimensions();
    Ok(GreyImage {
        width: w,
        height: h,
        data: img.into_raw(),
    })
}

/// Writes an 8-bit grey image.
pub fn write_grey(path: &Path, grey: &GreyImage) -> Result<()> {
    let buf = ImageBuffer::<Luma<u8>, _>::from_raw(grey.width, grey.height, grey.data.clone())
        .ok_or_else(|| BopError::invalid(path, "grey buffer size does not match its dimensions"))?;
    save(path, &buf)
}

/// Reads a mask PNG: non-zero pixels become 1.
pub fn read_mask(path: &Path) -> Result<MaskImage> {
    let mut m = read_grey(path)?;
    m.data.iter_mut().for_each(|v| *v = u8::from(*v != 0));
    Ok(m)
}

/// Writes a mask as a 0/255 PNG, the way BOP stores masks.
pub fn write_mask(path: &Path, mask: &MaskImage) -> Result<()> {
    let data = mask
        .data
        .iter()
        .map(|&v| if v != 0 { 255 } else { 0 })
        .collect();
    write_grey(
        path,
        &GreyImage {
            width: mask.width,
            height: mask.height,
            data,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_round_trips_at_a_tenth_of_a_millimetre() {
        let dir = std::env::temp_dir().join(format!("dcspose-img-test-{}", std::process::id()));
        let path = dir.join("d.png");
        let depth = DepthImage {
            width: 3,
            height: 1,
            data: vec![0.0, 812.34, 1500.0],
        };
        write_depth(&path, &depth, 0.1).unwrap();
        let back = read_depth(&path, 0.1).unwrap();
        assert_eq!(back.data[0], 0.0);
        assert!((back.data[1] - 812.3).abs() < 1e-3);
        assert!((back.data[2] - 1500.0).abs() < 1e-3);
        let grey = dir.join("g.png");
        write_grey(&grey, &GreyImage::new(2, 2)).unwrap();
        let err = read_depth(&grey, 0.1).unwrap_err().to_string();
        assert!(err.contains("g.png") && err.contains("16-bit"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn encoded_pngs_are_the_files_the_writers_write() {
        let dir = std::env::temp_dir().join(format!("dcspose-img-enc-{}", std::process::id()));
        let depth = DepthImage {
            width: 2,
            height: 2,
            data: vec![0.0, 500.0, 812.3, 65535.0 * 0.1 + 9.0],
        };
        let mut rgb = RgbImage::new(2, 2);
        rgb.data[3] = [10, 20, 30];
        let (dp, rp) = (dir.join("d.png"), dir.join("c.png"));
        write_depth(&dp, &depth, 0.1).unwrap();
        write_rgb(&rp, &rgb).unwrap();
        assert_eq!(
            std::fs::read(&dp).unwrap(),
            encode_depth_png(&dp, &depth, 0.1).unwrap()
        );
        assert_eq!(
            std::fs::read(&rp).unwrap(),
            encode_rgb_png(&rp, &rgb).unwrap()
        );
        assert_eq!(read_rgb(&rp).unwrap(), rgb);
        std::fs::remove_dir_all(&dir).ok();
    }
}
