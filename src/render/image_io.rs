//! Image files: PNG (RGBA8) and the EXR AOVs (32-bit float, uncompressed scanlines),
//! each written to a temporary file beside the target and renamed, so a failure leaves no
//! partial output.

use super::error::{RenderError, RenderResult};
use super::shade::heatmap;
use std::io::Write;
use std::path::Path;

fn output_err(path: &Path, reason: impl std::fmt::Display) -> RenderError {
    RenderError::Output { path: path.display().to_string(), reason: reason.to_string() }
}

/// Writes `bytes` to `path` through a temporary file in the same folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> RenderResult<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| output_err(path, e))?;
    tmp.write_all(bytes).map_err(|e| output_err(path, e))?;
    // Temporary files are private (0600); an image is an ordinary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))
            .map_err(|e| output_err(path, e))?;
    }
    tmp.persist(path).map_err(|e| output_err(path, e.error))?;
    Ok(())
}

/// PNG bytes of a row-major RGBA8 image.
pub fn encode_png(width: u32, height: u32, rgba: &[u8]) -> RenderResult<Vec<u8>> {
    let img = image::RgbaImage::from_raw(width, height, rgba.to_vec()).ok_or_else(|| {
        RenderError::InvalidArgument(format!("{} bytes for a {width}x{height} RGBA image", rgba.len()))
    })?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| RenderError::InvalidArgument(e.to_string()))?;
    Ok(out.into_inner())
}

pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> RenderResult<()> {
    write_atomic(path, &encode_png(width, height, rgba)?)
}

/// The iterations AOV as a heatmap PNG (the ramp of `--shading iterations`).
pub fn write_iterations_png(path: &Path, width: u32, height: u32, iterations: &[u32]) -> RenderResult<()> {
    write_atomic(path, &encode_iterations_png(width, height, iterations)?)
}

/// PNG bytes of the iterations heatmap.
pub fn encode_iterations_png(width: u32, height: u32, iterations: &[u32]) -> RenderResult<Vec<u8>> {
    let rgba: Vec<u8> = iterations
        .iter()
        .flat_map(|&i| {
            let c = heatmap(i);
            [c.x, c.y, c.z].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).into_iter().chain([255])
        })
        .collect();
    encode_png(width, height, &rgba)
}

/// An uncompressed scanline OpenEXR file with FLOAT channels `B`, `G`, `R` (stored in that
/// alphabetical order) from per-pixel RGB values, row 0 at the top.
pub fn encode_exr_rgb(width: u32, height: u32, rgb: &[[f32; 3]]) -> RenderResult<Vec<u8>> {
    if width == 0 || height == 0 || rgb.len() != width as usize * height as usize {
        return Err(RenderError::InvalidArgument(format!("{} pixels for a {width}x{height} EXR", rgb.len())));
    }
    let mut h: Vec<u8> = Vec::new();
    h.extend_from_slice(&20000630u32.to_le_bytes()); // magic 0x762f3101
    h.extend_from_slice(&2u32.to_le_bytes()); // version 2, scanline, short names
    let attr = |h: &mut Vec<u8>, name: &str, ty: &str, value: &[u8]| {
        h.extend_from_slice(name.as_bytes());
        h.push(0);
        h.extend_from_slice(ty.as_bytes());
        h.push(0);
        h.extend_from_slice(&(value.len() as u32).to_le_bytes());
        h.extend_from_slice(value);
    };
    let mut chlist = Vec::new();
    for name in ["B", "G", "R"] {
        chlist.extend_from_slice(name.as_bytes());
        chlist.push(0);
        chlist.extend_from_slice(&2i32.to_le_bytes()); // FLOAT
        chlist.extend_from_slice(&[0, 0, 0, 0]); // pLinear + reserved
        chlist.extend_from_slice(&1i32.to_le_bytes());
        chlist.extend_from_slice(&1i32.to_le_bytes());
    }
    chlist.push(0);
    let window: Vec<u8> =
        [0i32, 0, width as i32 - 1, height as i32 - 1].iter().flat_map(|v| v.to_le_bytes()).collect();
    attr(&mut h, "channels", "chlist", &chlist);
    attr(&mut h, "compression", "compression", &[0]);
    attr(&mut h, "dataWindow", "box2i", &window);
    attr(&mut h, "displayWindow", "box2i", &window);
    attr(&mut h, "lineOrder", "lineOrder", &[0]);
    attr(&mut h, "pixelAspectRatio", "float", &1.0f32.to_le_bytes());
    attr(&mut h, "screenWindowCenter", "v2f", &[0u8; 8]);
    attr(&mut h, "screenWindowWidth", "float", &1.0f32.to_le_bytes());
    h.push(0); // end of header
    let line_bytes = width as u64 * 3 * 4;
    let table_end = h.len() as u64 + height as u64 * 8;
    for y in 0..height as u64 {
        h.extend_from_slice(&(table_end + y * (8 + line_bytes)).to_le_bytes());
    }
    for y in 0..height as usize {
        h.extend_from_slice(&(y as i32).to_le_bytes());
        h.extend_from_slice(&(line_bytes as u32).to_le_bytes());
        let row = &rgb[y * width as usize..(y + 1) * width as usize];
        for ch in [2usize, 1, 0] {
            for p in row {
                h.extend_from_slice(&p[ch].to_le_bytes());
            }
        }
    }
    Ok(h)
}

/// The depth AOV: the value in every channel (+inf on a miss).
pub fn write_depth_exr(path: &Path, width: u32, height: u32, depth: &[f32]) -> RenderResult<()> {
    write_atomic(path, &encode_depth_exr(width, height, depth)?)
}

/// EXR bytes of the depth AOV.
pub fn encode_depth_exr(width: u32, height: u32, depth: &[f32]) -> RenderResult<Vec<u8>> {
    let rgb: Vec<[f32; 3]> = depth.iter().map(|&d| [d; 3]).collect();
    encode_exr_rgb(width, height, &rgb)
}

/// The normal AOV: world-space unit normal in R, G, B (zero on a miss).
pub fn write_normal_exr(path: &Path, width: u32, height: u32, normal: &[[f32; 3]]) -> RenderResult<()> {
    write_atomic(path, &encode_exr_rgb(width, height, normal)?)
}

/// Reads back what [`encode_exr_rgb`] writes (the subset of EXR it produces): tests and tools.
pub fn decode_exr_rgb(bytes: &[u8]) -> Option<(u32, u32, Vec<[f32; 3]>)> {
    let u32_at = |o: usize| bytes.get(o..o + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    if u32_at(0)? != 20000630 {
        return None;
    }
    let mut o = 8;
    let (mut w, mut h) = (0u32, 0u32);
    loop {
        let name_end = o + bytes.get(o..)?.iter().position(|&b| b == 0)?;
        if name_end == o {
            o += 1;
            break;
        }
        let name = std::str::from_utf8(&bytes[o..name_end]).ok()?;
        let ty_end = name_end + 1 + bytes.get(name_end + 1..)?.iter().position(|&b| b == 0)?;
        let size = u32_at(ty_end + 1)? as usize;
        let v = ty_end + 5;
        if name == "dataWindow" {
            w = u32_at(v + 8)? + 1;
            h = u32_at(v + 12)? + 1;
        }
        o = v + size;
    }
    let mut px = vec![[0f32; 3]; (w * h) as usize];
    for y in 0..h as usize {
        let start = u64::from_le_bytes(bytes.get(o + y * 8..o + y * 8 + 8)?.try_into().ok()?) as usize + 8;
        for (k, ch) in [2usize, 1, 0].into_iter().enumerate() {
            for x in 0..w as usize {
                let at = start + (k * w as usize + x) * 4;
                px[y * w as usize + x][ch] = f32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?);
            }
        }
    }
    Some((w, h, px))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_keeps_infinity() {
        let px =
            vec![[1.0, 2.0, 3.0], [f32::INFINITY; 3], [0.5, -0.5, 0.0], [4.0, 5.0, 6.0], [0.0; 3], [7.0; 3]];
        let bytes = encode_exr_rgb(3, 2, &px).expect("encode");
        assert_eq!(&bytes[..4], &[0x76, 0x2f, 0x31, 0x01]);
        let (w, h, back) = decode_exr_rgb(&bytes).expect("decode");
        assert_eq!((w, h), (3, 2));
        assert_eq!(back, px);
    }
}
