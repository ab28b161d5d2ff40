//! Rendered pictures and their encodings.

use crate::error::RenderError;

/// A picture as 8-bit sRGB RGBA, rows top to bottom, no padding.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 4` bytes.
    pub rgba: Vec<u8>,
}

impl Image {
    /// The RGBA bytes of pixel (x, y), (0, 0) at the top left.
    ///
    /// # Panics
    /// If (x, y) is outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        assert!(x < self.width && y < self.height, "pixel ({x}, {y}) outside {}x{}", self.width, self.height);
        let i = ((y * self.width + x) * 4) as usize;
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2], self.rgba[i + 3]]
    }

    /// Baseline JPEG (what the WebSocket streams carry); `quality` 1..=100, 80 is a good default.
    /// The alpha channel is dropped.
    ///
    /// Encoding is a third of a frame's time on a CPU rasteriser, so where there are two cores
    /// the top and bottom halves are encoded at once and joined at a restart marker (a JPEG's
    /// restart intervals are coded independently): the bytes are those of encoding the whole
    /// image with that restart interval (tested), which every decoder reads.
    pub fn to_jpeg(&self, quality: u8) -> Result<Vec<u8>, RenderError> {
        let (w, h) = self.dims16()?;
        let quality = quality.clamp(1, 100);
        let two_cores = std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2);
        match JpegHalves::of(w, h, quality) {
            Some(halves) if two_cores => halves.encode(&self.rgba, w, h, quality),
            _ => encode_jpeg(&self.rgba, w, h, quality, None),
        }
    }

    /// Lossless PNG (RGBA, fast compression): snapshots, exports and golden test images.
    pub fn to_png(&self) -> Result<Vec<u8>, RenderError> {
        self.check_len()?;
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgba);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().map_err(|e| RenderError::Encode(e.to_string()))?;
            w.write_image_data(&self.rgba).map_err(|e| RenderError::Encode(e.to_string()))?;
            w.finish().map_err(|e| RenderError::Encode(e.to_string()))?;
        }
        Ok(out)
    }

    /// Reads an 8-bit RGB or RGBA PNG (e.g. a golden image) back into an [`Image`].
    pub fn read_png(bytes: &[u8]) -> Result<Image, RenderError> {
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = dec.read_info().map_err(|e| RenderError::Decode(e.to_string()))?;
        let size = reader.output_buffer_size().ok_or_else(|| RenderError::Decode("image too large".into()))?;
        let mut buf = vec![0; size];
        let info = reader.next_frame(&mut buf).map_err(|e| RenderError::Decode(e.to_string()))?;
        if info.bit_depth != png::BitDepth::Eight {
            return Err(RenderError::Decode(format!("unsupported bit depth {:?}", info.bit_depth)));
        }
        let px = (info.width * info.height) as usize;
        let rgba = match info.color_type {
            png::ColorType::Rgba => buf[..px * 4].to_vec(),
            png::ColorType::Rgb => buf[..px * 3].chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect(),
            other => return Err(RenderError::Decode(format!("unsupported colour type {other:?}"))),
        };
        Ok(Image { width: info.width, height: info.height, rgba })
    }

    fn check_len(&self) -> Result<(), RenderError> {
        if self.rgba.len() != self.width as usize * self.height as usize * 4 {
            return Err(RenderError::Encode(format!(
                "{} bytes for a {}x{} RGBA image",
                self.rgba.len(),
                self.width,
                self.height
            )));
        }
        Ok(())
    }

    fn dims16(&self) -> Result<(u16, u16), RenderError> {
        self.check_len()?;
        match (u16::try_from(self.width), u16::try_from(self.height)) {
            (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
            _ => Err(RenderError::Encode(format!("{}x{} is too large for JPEG", self.width, self.height))),
        }
    }
}

fn encode_jpeg(rgba: &[u8], w: u16, h: u16, quality: u8, restart: Option<u16>) -> Result<Vec<u8>, RenderError> {
    let mut out = Vec::with_capacity(rgba.len() / 12);
    let mut enc = jpeg_encoder::Encoder::new(&mut out, quality);
    enc.set_restart_interval(restart.unwrap_or(0));
    enc.encode(rgba, w, h, jpeg_encoder::ColorType::Rgba).map_err(|e| RenderError::Encode(e.to_string()))?;
    Ok(out)
}

/// A JPEG cut into a top half of whole MCU rows (the encoder's 16 x 16 blocks below quality 90,
/// 8 x 8 at and above) and the rest, with a restart interval of the top half's MCUs, so the
/// halves' entropy-coded data join with one restart marker between them.
#[derive(Debug, PartialEq, Eq)]
struct JpegHalves {
    /// Pixel rows in the top half.
    top_rows: u16,
    /// MCUs in the top half: the restart interval.
    interval: u16,
}

impl JpegHalves {
    /// `None` where the image has a single MCU row, or too many MCUs for a restart interval.
    fn of(w: u16, h: u16, quality: u8) -> Option<JpegHalves> {
        let mcu: usize = if quality < 90 { 16 } else { 8 };
        let (cols, rows) = (usize::from(w).div_ceil(mcu), usize::from(h).div_ceil(mcu));
        let top = rows.div_ceil(2);
        if rows < 2 {
            return None;
        }
        Some(JpegHalves { top_rows: u16::try_from(top * mcu).ok()?, interval: u16::try_from(top * cols).ok()? })
    }

    fn encode(&self, rgba: &[u8], w: u16, h: u16, quality: u8) -> Result<Vec<u8>, RenderError> {
        let (top, bottom) = rgba.split_at(usize::from(self.top_rows) * usize::from(w) * 4);
        let restart = Some(self.interval);
        let (top, bottom) = std::thread::scope(|scope| {
            let bottom = scope.spawn(move || encode_jpeg(bottom, w, h - self.top_rows, quality, restart));
            let top = encode_jpeg(top, w, self.top_rows, quality, restart);
            (top, bottom.join().unwrap_or_else(|_| Err(RenderError::Encode("JPEG worker panicked".into()))))
        });
        join_at_restart(&top?, &bottom?, h)
    }
}

/// The top half's headers (its frame height set to the whole image's `height`) and entropy-coded
/// data, restart marker 0, the bottom half's entropy-coded data, end of image. The bottom half
/// holds at most one interval, so it has no restart markers of its own to renumber.
fn join_at_restart(top: &[u8], bottom: &[u8], height: u16) -> Result<Vec<u8>, RenderError> {
    let bad = |what: &str| RenderError::Encode(format!("joining JPEG halves: {what}"));
    // (offset of the frame header's height field, offset where the entropy-coded data starts)
    let layout = |jpeg: &[u8]| -> Result<(usize, usize), RenderError> {
        if !jpeg.starts_with(&[0xFF, 0xD8]) || !jpeg.ends_with(&[0xFF, 0xD9]) {
            return Err(bad("not a whole JPEG"));
        }
        let (mut at, mut height_at) = (2, None);
        loop {
            let (marker, len) = match jpeg.get(at..at + 4) {
                Some(&[0xFF, m, hi, lo]) => (m, usize::from(u16::from_be_bytes([hi, lo]))),
                _ => return Err(bad("a segment without a marker")),
            };
            match marker {
                0xC0 => height_at = Some(at + 5),
                0xDA => return Ok((height_at.ok_or_else(|| bad("no baseline frame header"))?, at + 2 + len)),
                _ => {}
            }
            at += 2 + len;
        }
    };
    let ((height_at, top_data), (_, bottom_data)) = (layout(top)?, layout(bottom)?);
    if height_at + 2 > top_data || top_data > top.len() - 2 || bottom_data > bottom.len() - 2 {
        return Err(bad("a scan header past the end"));
    }
    let mut out = Vec::with_capacity(top.len() + bottom.len() - bottom_data + 2);
    out.extend_from_slice(&top[..top.len() - 2]);
    out[height_at..height_at + 2].copy_from_slice(&height.to_be_bytes());
    out.extend_from_slice(&[0xFF, 0xD0]);
    out.extend_from_slice(&bottom[bottom_data..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_exactly() {
        let img = Image { width: 3, height: 2, rgba: (0..24).map(|i| (i * 10) as u8).collect() };
        assert_eq!(Image::read_png(&img.to_png().unwrap()).unwrap(), img);
    }

    /// A seeded picture with detail everywhere (a JPEG of a flat image would hide a misjoin).
    fn busy(width: u32, height: u32, seed: u32) -> Image {
        let rgba = (0..width * height)
            .flat_map(|i| {
                let (x, y) = (i % width, i / width);
                let v = (x * 7 + y * 13 + seed).wrapping_mul(2654435761) >> 24;
                [v as u8, (x * 255 / width) as u8, (y * 255 / height.max(1)) as u8, 255]
            })
            .collect();
        Image { width, height, rgba }
    }

    #[test]
    fn halves_encoded_at_once_are_the_whole_image_with_a_restart_interval() {
        for (w, h, q) in [(960, 540, 80), (33, 17, 80), (100, 31, 80), (50, 47, 95), (17, 9, 95), (64, 64, 50)] {
            let img = busy(w, h, w + h);
            let (w16, h16) = (w as u16, h as u16);
            let halves = JpegHalves::of(w16, h16, q).expect("two MCU rows or more");
            let joined = halves.encode(&img.rgba, w16, h16, q).unwrap();
            let whole = encode_jpeg(&img.rgba, w16, h16, q, Some(halves.interval)).unwrap();
            assert_eq!(joined, whole, "{w}x{h} q{q}: the joined halves are not the whole image's encoding");
            // and it decodes to the pixels of the plain encoding (restart markers change no value)
            let decode = |bytes: &[u8]| jpeg_decoder::Decoder::new(bytes).decode().unwrap();
            let plain = encode_jpeg(&img.rgba, w16, h16, q, None).unwrap();
            assert_eq!(decode(&joined), decode(&plain), "{w}x{h} q{q}");
            assert_eq!(decode(&img.to_jpeg(q).unwrap()), decode(&plain));
        }
        // one MCU row: nothing to split
        assert_eq!(JpegHalves::of(960, 16, 80), None);
        assert_eq!(JpegHalves::of(960, 17, 80), Some(JpegHalves { top_rows: 16, interval: 60 }));
    }

    #[test]
    fn joining_refuses_what_is_not_a_jpeg() {
        let img = busy(32, 32, 1);
        let good = encode_jpeg(&img.rgba, 32, 32, 80, Some(2)).unwrap();
        assert!(join_at_restart(&good, &good, 64).is_ok());
        for bad in [&b""[..], &b"\xFF\xD8\xFF\xD9"[..], &good[..good.len() - 1], &good[1..]] {
            assert!(matches!(join_at_restart(bad, &good, 64), Err(RenderError::Encode(_))));
            assert!(matches!(join_at_restart(&good, bad, 64), Err(RenderError::Encode(_))));
        }
    }

    #[test]
    fn wrong_length_is_an_error_not_a_panic() {
        let img = Image { width: 3, height: 2, rgba: vec![0; 5] };
        assert!(matches!(img.to_png(), Err(RenderError::Encode(_))));
        assert!(matches!(img.to_jpeg(80), Err(RenderError::Encode(_))));
        assert!(matches!(Image::read_png(b"not a png"), Err(RenderError::Decode(_))));
    }
}
