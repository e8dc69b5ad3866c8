//! Rendered images and their output: EXR (linear, unclamped) or PNG (sRGB after the tone map).

use std::path::Path;

use glam::Vec3;

use crate::error::{Error, Result};

/// Linear RGB radiance, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Vec3>,
}

/// The sRGB transfer function (IEC 61966-2-1) of a linear value in [0, 1].
pub fn linear_to_srgb(x: f32) -> f32 {
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 }
}

/// The PNG tone map: scale by 2^exposure, clamp to [0, 1], encode as sRGB, round to 8 bits.
pub fn tone_map(c: Vec3, exposure: f32) -> [u8; 3] {
    let s = c * exposure.exp2();
    let q = |x: f32| (linear_to_srgb(if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 }) * 255.0 + 0.5) as u8;
    [q(s.x), q(s.y), q(s.z)]
}

/// An exposure must be a finite number of stops: NaN would turn every tone-mapped pixel black
/// and ±inf every lit one black or white, silently.
pub fn check_exposure(exposure: f32) -> Result<()> {
    if exposure.is_finite() {
        Ok(())
    } else {
        Err(Error::Invalid(format!("exposure {exposure} is not a finite number of stops")))
    }
}

impl Image {
    pub fn mean(&self) -> Vec3 {
        self.pixels.iter().copied().sum::<Vec3>() / self.pixels.len().max(1) as f32
    }

    pub fn at(&self, x: u32, y: u32) -> Vec3 {
        self.pixels[(y * self.width + x) as usize]
    }

    /// Writes `.png` or `.exr` by extension, atomically: the file appears complete or not at all.
    pub fn write(&self, path: &Path, exposure: f32) -> Result<()> {
        check_exposure(exposure)?;
        let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
        let encoded: Vec<u8> = match ext.as_deref() {
            Some("png") => {
                let rgb: Vec<u8> = self.pixels.iter().flat_map(|&c| tone_map(c, exposure)).collect();
                let img = image::RgbImage::from_raw(self.width, self.height, rgb).expect("pixel count");
                encode(image::DynamicImage::ImageRgb8(img), image::ImageFormat::Png, path)?
            }
            Some("exr") => {
                let rgb: Vec<f32> = self.pixels.iter().flat_map(|c| c.to_array()).collect();
                let img = image::Rgb32FImage::from_raw(self.width, self.height, rgb).expect("pixel count");
                encode(image::DynamicImage::ImageRgb32F(img), image::ImageFormat::OpenExr, path)?
            }
            _ => return Err(Error::Invalid(format!("{}: the output must end in .png or .exr", path.display()))),
        };
        write_atomically(path, &encoded)
    }

    /// Reads an EXR or PNG back (PNG decoded from sRGB); used by tests.
    pub fn read(path: &Path) -> Result<Image> {
        let img = image::open(path).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        let rgb = img.to_rgb32f();
        let pixels = rgb.pixels().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
        Ok(Image { width: rgb.width(), height: rgb.height(), pixels })
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it: readers see the whole file
/// or none, and a failure leaves nothing behind.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let io = |source| Error::Io { path: path.to_path_buf(), source };
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

/// PNG-encodes 8-bit sRGB pixels (row-major RGB) and writes them atomically.
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(width, height, rgb).ok_or_else(|| Error::Invalid(format!("{}: pixel count", path.display())))?;
    write_atomically(path, &encode(image::DynamicImage::ImageRgb8(img), image::ImageFormat::Png, path)?)
}

fn encode(img: image::DynamicImage, format: image::ImageFormat, path: &Path) -> Result<Vec<u8>> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format).map_err(|e| Error::Invalid(format!("{}: encoding failed: {e}", path.display())))?;
    Ok(bytes.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tone_map_scales_by_exposure_clamps_and_encodes_srgb() {
        assert_eq!(tone_map(Vec3::ZERO, 0.0), [0, 0, 0]);
        assert_eq!(tone_map(Vec3::ONE, 0.0), [255, 255, 255]);
        assert_eq!(tone_map(Vec3::splat(7.0), 0.0), [255, 255, 255], "clamped");
        // 0.5 linear is 0.7354 in sRGB: 187.5 rounds to 188. One stop down halves the input first.
        assert_eq!(tone_map(Vec3::splat(0.5), 0.0), [188, 188, 188]);
        assert_eq!(tone_map(Vec3::splat(1.0), -1.0), [188, 188, 188]);
        assert_eq!(tone_map(Vec3::new(f32::NAN, 0.0, f32::INFINITY), 0.0), [0, 0, 0]);
        assert!((linear_to_srgb(0.0031308) - 0.0404492).abs() < 1e-6);
    }

    #[test]
    fn exr_round_trips_unclamped_linear_values_and_writes_atomically() {
        let dir = std::env::temp_dir().join(format!("strahl-image-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let img = Image { width: 2, height: 1, pixels: vec![Vec3::new(0.25, 3.5, 100.0), Vec3::new(0.0, 1e-3, 0.5)] };
        let path = dir.join("x.exr");
        img.write(&path, 0.0).unwrap();
        assert_eq!(Image::read(&path).unwrap(), img);
        assert!(img.write(&dir.join("x.bmp"), 0.0).is_err());
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("x.exr")], "no temporary file left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
