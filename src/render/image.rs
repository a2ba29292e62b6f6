//! A plain RGB8 image with the few operations the pictures need, written with the `png` crate.

use crate::error::{Error, Result};
use std::path::Path;

/// An RGB picture, 8 bits per channel, `(0, 0)` at the top left.
///
/// ```
/// use strajnet::render::Image;
/// let mut img = Image::new(4, 3, [0, 0, 0]);
/// img.fill_rect(1, 1, 2, 5, [255, 0, 0]); // clipped at the bottom edge
/// assert_eq!(img.get(2, 2), [255, 0, 0]);
/// assert_eq!(img.get(0, 0), [0, 0, 0]);
/// assert_eq!(img.rgb.len(), 4 * 3 * 3);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB bytes, `width * height * 3` of them: pixel (x, y) at `(y * width + x) * 3`.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `width x height` image with every pixel `fill`.
    pub fn new(width: usize, height: usize, fill: [u8; 3]) -> Self {
        Image { width, height, rgb: fill.iter().copied().cycle().take(width * height * 3).collect() }
    }

    /// The pixel at column `x`, row `y`, which must lie inside the image: coordinates outside it
    /// read a wrong pixel or panic (only the bounds of [`rgb`](Self::rgb) are checked).
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Set a pixel; coordinates outside the image are ignored.
    pub fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fill the `w x h` rectangle with its top-left corner at (x, y); the part outside the image
    /// is ignored.
    pub fn fill_rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// Copy `src` with its top-left corner at (x, y); the part outside this image is dropped.
    pub fn blit(&mut self, src: &Image, x: usize, y: usize) {
        for yy in 0..src.height {
            for xx in 0..src.width {
                self.set(x + xx, y + yy, src.get(xx, yy));
            }
        }
    }

    /// Write as an 8-bit RGB PNG file at `path` (the directory must exist).
    ///
    /// Returns [`Error::Io`] when the file cannot be created and [`Error::Format`] when PNG
    /// encoding or writing fails.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let mut file = crate::atomic::AtomicFile::create(path)?;
        let mut enc = png::Encoder::new(&mut file, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let png_err = |e: png::EncodingError| match e {
            png::EncodingError::IoError(e) => Error::io(path.display(), e),
            e => Error::format(path.display(), format!("PNG encoding failed: {e}")),
        };
        let mut w = enc.write_header().map_err(png_err)?;
        w.write_image_data(&self.rgb).map_err(png_err)?;
        w.finish().map_err(png_err)?;
        file.commit().map(drop)
    }
}
