//! Camera images of scenes: PNG or JPEG files decoded to row-major 8-bit RGB.
//!
//! The format is taken from the file's first bytes (PNG's `\x89PNG` signature, JPEG's `FF D8 FF` start of image),
//! not its name. PNG: 8- or 16-bit RGB, RGBA, grey or grey-alpha (16-bit samples keep their high byte, alpha is
//! dropped, palettes are expanded). JPEG (baseline and progressive, as NAVSIM's OpenScene `sensor_blobs` are):
//! decoded by `zune-jpeg` with its portable code paths only (no CPU-specific intrinsics), so the pixels do not
//! depend on the machine, converted to RGB (grey replicated). Both are refused above [`MAX_IMAGE_PIXELS`] before
//! any pixel buffer is allocated.

/// Most pixels an image may have (8192 × 8192): the decoded buffer stays under 200 MB whatever the header says.
pub const MAX_IMAGE_PIXELS: u64 = 8192 * 8192;

/// A decoded image: width, height and `width · height · 3` bytes of RGB.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Decodes a PNG or JPEG file's bytes; the error says what is wrong (without the path: callers name it).
///
/// # Examples
///
/// ```
/// let e = s2sim_eval::camera_image::decode_rgb(b"GIF89a").unwrap_err();
/// assert!(e.contains("neither a PNG nor a JPEG image"));
/// ```
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, String> {
    let image = if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes)?
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        decode_jpeg(bytes)?
    } else {
        return Err("neither a PNG nor a JPEG image (unknown signature)".into());
    };
    if image.width == 0 || image.height == 0 {
        return Err("empty image".into());
    }
    Ok(image)
}

/// Reads only the header of a PNG or JPEG file's bytes: its width and height, with the same signature and size
/// checks as [`decode_rgb`] but no pixel decoded (a file corrupt past its header passes here and fails there).
///
/// # Examples
///
/// ```
/// let e = s2sim_eval::camera_image::probe_size(b"\xFF\xD8\xFF\xE0\0\x10").unwrap_err();
/// assert!(e.contains("not a JPEG image"));
/// ```
pub fn probe_size(bytes: &[u8]) -> Result<(u32, u32), String> {
    let (w, h) = if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        let reader =
            png::Decoder::new(std::io::Cursor::new(bytes)).read_info().map_err(|e| format!("not a PNG image: {e}"))?;
        (reader.info().width, reader.info().height)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        let mut dec = jpeg_decoder(bytes);
        dec.decode_headers().map_err(|e| format!("not a JPEG image: {e}"))?;
        let (w, h) = dec.dimensions().ok_or("not a JPEG image: no frame header")?;
        (w as u32, h as u32)
    } else {
        return Err("neither a PNG nor a JPEG image (unknown signature)".into());
    };
    check_size(w as u64, h as u64)?;
    if w == 0 || h == 0 {
        return Err("empty image".into());
    }
    Ok((w, h))
}

fn check_size(width: u64, height: u64) -> Result<(), String> {
    if width * height > MAX_IMAGE_PIXELS {
        return Err(format!("image is {width} × {height} pixels, more than the {MAX_IMAGE_PIXELS} read"));
    }
    Ok(())
}

fn decode_png(bytes: &[u8]) -> Result<RgbImage, String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("not a PNG image: {e}"))?;
    let (w, h) = (reader.info().width, reader.info().height);
    check_size(w as u64, h as u64)?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or("image too large")?];
    let info = reader.next_frame(&mut buf).map_err(|e| format!("corrupt PNG image: {e}"))?;
    let px = &buf[..info.buffer_size()];
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        other => return Err(format!("unsupported colour type {other:?}")),
    };
    let mut rgb = Vec::with_capacity(info.width as usize * info.height as usize * 3);
    for p in px.chunks_exact(channels) {
        if channels >= 3 {
            rgb.extend_from_slice(&p[..3]);
        } else {
            rgb.extend_from_slice(&[p[0], p[0], p[0]]);
        }
    }
    Ok(RgbImage { width: info.width, height: info.height, rgb })
}

/// zune-jpeg's decoder as both readers configure it: strict, portable, RGB out.
fn jpeg_decoder(bytes: &[u8]) -> zune_jpeg::JpegDecoder<zune_jpeg::zune_core::bytestream::ZCursor<&[u8]>> {
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let side = 65_535;
    let options = DecoderOptions::new_safe()
        .set_strict_mode(true)
        .set_max_width(side)
        .set_max_height(side)
        .jpeg_set_out_colorspace(ColorSpace::RGB);
    zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options)
}

fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, String> {
    let mut dec = jpeg_decoder(bytes);
    dec.decode_headers().map_err(|e| format!("not a JPEG image: {e}"))?;
    let (w, h) = dec.dimensions().ok_or("not a JPEG image: no frame header")?;
    check_size(w as u64, h as u64)?;
    let rgb = dec.decode().map_err(|e| format!("corrupt JPEG image: {e}"))?;
    if rgb.len() != w * h * 3 {
        return Err(format!("corrupt JPEG image: {} bytes decoded for {w} × {h} RGB", rgb.len()));
    }
    Ok(RgbImage { width: w as u32, height: h as u32, rgb })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_and_unknown_files_are_errors() {
        assert!(decode_rgb(b"").unwrap_err().contains("unknown signature"));
        assert!(decode_rgb(&[0xFF, 0xD8, 0xFF, 0xE0, 0, 16]).unwrap_err().contains("JPEG"));
        assert!(decode_rgb(b"\x89PNG\r\n\x1a\n\0\0").unwrap_err().contains("PNG"));
        assert!(probe_size(b"").unwrap_err().contains("unknown signature"));
        assert!(probe_size(b"\x89PNG\r\n\x1a\n\0\0").unwrap_err().contains("PNG"));
    }

    /// The probe reads a good file's size without decoding it, and passes a file whose pixel data is cut off
    /// (which only decoding finds).
    #[test]
    fn probe_reads_the_header_only() {
        let mut png_bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut png_bytes, 5, 3);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header().unwrap().write_image_data(&[7; 5 * 3 * 3]).unwrap();
        }
        assert_eq!(probe_size(&png_bytes).unwrap(), (5, 3));
        assert_eq!(decode_rgb(&png_bytes).unwrap().rgb.len(), 45);
        let cut = &png_bytes[..png_bytes.len() - 20];
        assert_eq!(probe_size(cut).unwrap(), (5, 3));
        assert!(decode_rgb(cut).is_err());
    }
}
