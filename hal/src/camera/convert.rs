//! Pure pixel conversions for raw camera buffers: packed YUYV (YUV 4:2:2) and MJPEG to
//! RGB, and 16-bit depth (`Z16`) to millimetres. They write into caller-owned buffers;
//! YUYV and Z16 never allocate (the JPEG decoder keeps its own scratch memory).
//!
//! YUYV uses ITU-R BT.601 limited range ("studio swing", Y 16..235, chroma 16..240), the
//! range UVC webcams send, with the usual 8-bit fixed-point coefficients:
//! `R = (298 C + 409 E + 128) >> 8`, `G = (298 C - 100 D - 208 E + 128) >> 8`,
//! `B = (298 C + 516 D + 128) >> 8`, with `C = Y - 16`, `D = U - 128`, `E = V - 128`,
//! each clamped to 0..255.

/// A raw buffer that does not fit the frame it should fill.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The raw buffer has the wrong length for the image size.
    #[error("{format} buffer has {got} bytes, expected {expected} for {width}x{height}")]
    Length {
        /// The pixel format.
        format: &'static str,
        /// Bytes found.
        got: usize,
        /// Bytes needed.
        expected: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// The image width is odd (YUYV packs two pixels per four bytes).
    #[error("YUYV needs an even width, got {0}")]
    OddWidth(u32),
    /// A JPEG frame did not decode.
    #[error("MJPEG frame does not decode: {0}")]
    Jpeg(#[source] image::ImageError),
    /// A JPEG frame has another size or colour type than expected.
    #[error("MJPEG frame is {got_w}x{got_h} {color}, expected {want_w}x{want_h} RGB")]
    JpegShape {
        /// Decoded width.
        got_w: u32,
        /// Decoded height.
        got_h: u32,
        /// Decoded colour type.
        color: String,
        /// Expected width.
        want_w: u32,
        /// Expected height.
        want_h: u32,
    },
}

fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// One BT.601 limited-range YUV sample to RGB.
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = 298 * (i32::from(y) - 16);
    let d = i32::from(u) - 128;
    let e = i32::from(v) - 128;
    [
        clamp_u8((c + 409 * e + 128) >> 8),
        clamp_u8((c - 100 * d - 208 * e + 128) >> 8),
        clamp_u8((c + 516 * d + 128) >> 8),
    ]
}

fn check_len(
    format: &'static str,
    got: usize,
    expected: usize,
    width: u32,
    height: u32,
) -> Result<(), ConvertError> {
    if got == expected {
        Ok(())
    } else {
        Err(ConvertError::Length {
            format,
            got,
            expected,
            width,
            height,
        })
    }
}

/// Converts a packed YUYV frame (`Y0 U Y1 V` per pixel pair, rows without padding) of
/// `width x height` into `dst` (`width * height` pixels).
pub fn yuyv_to_rgb(
    src: &[u8],
    width: u32,
    height: u32,
    dst: &mut [[u8; 3]],
) -> Result<(), ConvertError> {
    if !width.is_multiple_of(2) {
        return Err(ConvertError::OddWidth(width));
    }
    let n = width as usize * height as usize;
    check_len("YUYV", src.len(), n * 2, width, height)?;
    check_len("RGB", dst.len() * 2, n * 2, width, height)?;
    for (quad, out) in src.chunks_exact(4).zip(dst.chunks_exact_mut(2)) {
        let (y0, u, y1, v) = (quad[0], quad[1], quad[2], quad[3]);
        out[0] = yuv_to_rgb(y0, u, v);
        out[1] = yuv_to_rgb(y1, u, v);
    }
    Ok(())
}

/// Decodes an MJPEG frame (one baseline JPEG) of the expected size into `dst`.
pub fn mjpeg_to_rgb(
    src: &[u8],
    width: u32,
    height: u32,
    dst: &mut [[u8; 3]],
) -> Result<(), ConvertError> {
    use image::ImageDecoder;
    let n = width as usize * height as usize;
    check_len("RGB", dst.len(), n, width, height)?;
    let decoder = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(src))
        .map_err(ConvertError::Jpeg)?;
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    if (w, h) != (width, height) || color != image::ColorType::Rgb8 {
        return Err(ConvertError::JpegShape {
            got_w: w,
            got_h: h,
            color: format!("{color:?}"),
            want_w: width,
            want_h: height,
        });
    }
    decoder
        .read_image(dst.as_flattened_mut())
        .map_err(ConvertError::Jpeg)
}

/// Converts a little-endian 16-bit depth frame (`Z16`) to millimetres:
/// `mm = raw * depth_scale`, raw `0` staying "no measurement".
pub fn z16_to_depth(
    src: &[u8],
    width: u32,
    height: u32,
    depth_scale: f64,
    dst: &mut [f32],
) -> Result<(), ConvertError> {
    let n = width as usize * height as usize;
    check_len("Z16", src.len(), n * 2, width, height)?;
    check_len("depth", dst.len(), n, width, height)?;
    let scale = depth_scale as f32;
    for (raw, out) in src.chunks_exact(2).zip(dst.iter_mut()) {
        *out = f32::from(u16::from_le_bytes([raw[0], raw[1]])) * scale;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bt601_reference_colours_convert_exactly() {
        assert_eq!(yuv_to_rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(235, 128, 128), [255, 255, 255]);
        assert_eq!(yuv_to_rgb(126, 128, 128), [128, 128, 128]);
        // 75 % colour-bar style primaries (BT.601 limited range, 100 % saturation).
        assert_eq!(yuv_to_rgb(81, 90, 240), [255, 0, 0]);
        assert_eq!(yuv_to_rgb(145, 54, 34), [0, 255, 1]); // B rounds to 1 in 8-bit
        assert_eq!(yuv_to_rgb(41, 240, 110), [0, 0, 255]);
    }

    #[test]
    fn yuyv_pairs_share_chroma_and_rows_stay_in_order() {
        // 4x2: row 0 = black, white | red, red ; row 1 = grey x4.
        let src = [
            16, 128, 235, 128, 81, 90, 81, 240, //
            126, 128, 126, 128, 126, 128, 126, 128,
        ];
        let mut dst = vec![[9u8; 3]; 8];
        yuyv_to_rgb(&src, 4, 2, &mut dst).unwrap();
        assert_eq!(
            dst,
            [
                [0, 0, 0],
                [255, 255, 255],
                [255, 0, 0],
                [255, 0, 0],
                [128, 128, 128],
                [128, 128, 128],
                [128, 128, 128],
                [128, 128, 128]
            ]
        );
        let err = yuyv_to_rgb(&src[..14], 4, 2, &mut dst)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("14 bytes") && err.contains("expected 16"),
            "{err}"
        );
        assert!(matches!(
            yuyv_to_rgb(&src, 3, 2, &mut dst),
            Err(ConvertError::OddWidth(3))
        ));
    }

    #[test]
    fn mjpeg_decodes_a_synthetic_frame_close_to_its_source() {
        let (w, h) = (16u32, 8u32);
        let mut raw = Vec::new();
        for y in 0..h {
            for x in 0..w {
                raw.extend_from_slice(&[(x * 16) as u8, (y * 32) as u8, 100]);
            }
        }
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode(&raw, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        let mut dst = vec![[0u8; 3]; (w * h) as usize];
        mjpeg_to_rgb(&jpeg, w, h, &mut dst).unwrap();
        let max_err = dst
            .as_flattened()
            .iter()
            .zip(&raw)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(max_err <= 12, "max error {max_err}");
        let err = mjpeg_to_rgb(&jpeg, 8, 8, &mut dst[..64])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("16x8") && err.contains("expected 8x8"),
            "{err}"
        );
        assert!(matches!(
            mjpeg_to_rgb(b"not a jpeg", w, h, &mut dst),
            Err(ConvertError::Jpeg(_))
        ));
    }

    #[test]
    fn z16_scales_little_endian_units_and_keeps_zero_invalid() {
        let src = [0u8, 0, 0xE8, 0x03, 0x10, 0x27]; // 0, 1000, 10000
        let mut dst = [7.0f32; 3];
        z16_to_depth(&src, 3, 1, 0.1, &mut dst).unwrap();
        assert_eq!(dst[0], 0.0);
        assert!((dst[1] - 100.0).abs() < 1e-4 && (dst[2] - 1000.0).abs() < 1e-3);
        assert!(z16_to_depth(&src, 2, 2, 1.0, &mut [0.0; 4]).is_err());
    }
}
