//! Quantisation and compression of one waypoint's grids, as the authors' `inference.py` (and
//! Waymo's proto comments) do it with numpy:
//!
//! * occupancy: `np.round(p * 255).astype(np.uint8)` — `p * 255` in float32, numpy's round is
//!   half to even;
//! * flow: `np.clip(np.round(f), -128, 127).astype(np.int8)`, (dx, dy) interleaved;
//! * each array `zlib.compress`ed (level 6, the zlib default).
//!
//! Values numpy would silently wrap (NaN, a probability outside [0, 1]) are errors here.

use std::io::{Read, Write};

/// zlib level used by Python's `zlib.compress` default.
const ZLIB_LEVEL: u32 = 6;

/// Why a value cannot be packed: index into the array and the value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BadValue {
    /// Flat index of the value in the array passed in.
    pub index: usize,
    /// The value itself.
    pub value: f32,
}

/// Probabilities to uint8 `round(p * 255)` (half to even); the first value outside [0, 1] (NaN
/// included) is the error.
pub fn quantize_occupancy(p: &[f32]) -> Result<Vec<u8>, BadValue> {
    p.iter()
        .enumerate()
        .map(|(index, &value)| {
            if (0.0..=1.0).contains(&value) {
                Ok((value * 255.0).round_ties_even() as u8)
            } else {
                Err(BadValue { index, value })
            }
        })
        .collect()
}

/// Flow in cells to int8 `clip(round(f), -128, 127)` (half to even), stored as the int8's byte;
/// the first NaN is the error (infinities clip).
pub fn quantize_flow(f: &[f32]) -> Result<Vec<u8>, BadValue> {
    f.iter()
        .enumerate()
        .map(|(index, &value)| {
            if value.is_nan() {
                Err(BadValue { index, value })
            } else {
                Ok(value.round_ties_even().clamp(-128.0, 127.0) as i8 as u8)
            }
        })
        .collect()
}

/// `zlib.compress(bytes)` at level 6: a zlib stream (header, deflate, Adler-32).
///
/// ```
/// use strajnet::submit::pack::{unzlib, zlib};
/// let grid = vec![7u8; 256 * 256];
/// let z = zlib(&grid);
/// assert!(z.len() < 1000);
/// assert_eq!(unzlib(&z, grid.len()).unwrap(), grid);
/// assert!(unzlib(&z, 10).is_err()); // the size must be exact
/// ```
pub fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::ZlibEncoder::new(Vec::with_capacity(bytes.len() / 8), flate2::Compression::new(ZLIB_LEVEL));
    z.write_all(bytes).expect("writing to a Vec cannot fail");
    z.finish().expect("writing to a Vec cannot fail")
}

/// Inflate one array, requiring exactly `len` bytes; `Err` is the problem (corrupt stream or
/// wrong size) as a sentence.
pub fn unzlib(bytes: &[u8], len: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(len);
    flate2::read::ZlibDecoder::new(bytes)
        .take(len as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("corrupt zlib stream: {e}"))?;
    if out.len() != len {
        return Err(format!("inflates to {} bytes, expected {len}", out.len()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn rounding_is_half_to_even() {
        // 0.5/255 * 255 is 0.5 (ties to 0), 1.5/255 * 255 = 1.5 (ties to 2) in f32.
        assert_eq!(quantize_occupancy(&[0.0, 1.0, 0.5 / 255.0, 1.5 / 255.0]).unwrap(), vec![0, 255, 0, 2]);
        assert_eq!(
            quantize_flow(&[0.5, 1.5, -0.5, -2.5, 300.0, -300.0, 127.5]).unwrap(),
            [0i8, 2, 0, -2, 127, -128, 127].map(|v| v as u8).to_vec()
        );
        assert_eq!(quantize_occupancy(&[0.2, f32::NAN]).unwrap_err().index, 1);
        assert!(quantize_occupancy(&[1.01]).is_err());
        assert!(quantize_flow(&[f32::NAN]).is_err());
    }
    #[test]
    fn zlib_round_trip() {
        let data: Vec<u8> = (0..5000u32).map(|i| (i % 7) as u8).collect();
        assert_eq!(unzlib(&zlib(&data), data.len()).unwrap(), data);
        assert!(unzlib(&zlib(&data), data.len() + 1).is_err());
        assert!(unzlib(b"junk", 4).is_err());
    }
}
