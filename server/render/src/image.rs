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
    pub fn to_jpeg(&self, quality: u8) -> Result<Vec<u8>, RenderError> {
        let (w, h) = self.dims16()?;
        let mut out = Vec::with_capacity(self.rgba.len() / 12);
        let enc = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
        enc.encode(&self.rgba, w, h, jpeg_encoder::ColorType::Rgba).map_err(|e| RenderError::Encode(e.to_string()))?;
        Ok(out)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_exactly() {
        let img = Image { width: 3, height: 2, rgba: (0..24).map(|i| (i * 10) as u8).collect() };
        assert_eq!(Image::read_png(&img.to_png().unwrap()).unwrap(), img);
    }

    #[test]
    fn wrong_length_is_an_error_not_a_panic() {
        let img = Image { width: 3, height: 2, rgba: vec![0; 5] };
        assert!(matches!(img.to_png(), Err(RenderError::Encode(_))));
        assert!(matches!(img.to_jpeg(80), Err(RenderError::Encode(_))));
        assert!(matches!(Image::read_png(b"not a png"), Err(RenderError::Decode(_))));
    }
}
