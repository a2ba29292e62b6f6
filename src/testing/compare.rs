//! Tensor comparison (relative L2, max abs, worst element) with the golden files' two crop
//! conventions: a `NAME.crop` tensor with a JSON `crop` window `{"y0","x0","h","w"}` in the
//! metadata (case files), and a tensor whose metadata `crop.NAME` says
//! `rows a..b cols c..d` (half-open; the inter file). Either is compared with that window of
//! the full tensor `NAME` in the other file.

use crate::error::{Error, Result};
use crate::stats::error_stats;
use crate::tensors::{Array, TensorFile};

/// How one tensor of a file compares with its reference (see [`errors`] and
/// [`compare_files`]).
#[derive(Clone, Debug)]
pub struct Comparison {
    /// Tensor name (without `.crop`).
    pub name: String,
    /// Which window of the full tensor was compared, if cropped.
    pub window: Option<String>,
    /// Relative L2 error `||a-b|| / ||b||`, `b` the reference (see [`crate::testing::error_stats`]).
    pub rel_l2: f64,
    /// The largest absolute difference `max |a-b|`.
    pub max_abs: f64,
    /// Multi-index of the largest absolute difference (in the compared shape).
    pub worst: Vec<usize>,
    /// Elements compared.
    pub numel: usize,
}

impl Comparison {
    /// Whether both errors are strictly below their tolerances: `rel_l2 < rel` and
    /// `max_abs < abs`, or zero (so that a tolerance of 0 asks for identical values); false for
    /// any NaN, whose errors are infinite.
    pub fn within(&self, rel: f64, abs: f64) -> bool {
        let below = |err: f64, tol: f64| err < tol || err == 0.0;
        below(self.rel_l2, rel) && below(self.max_abs, abs)
    }
}

/// Relative L2 `||a-b|| / ||b||` (b is the reference), max abs, worst index, as a
/// [`Comparison`] named `name` (no window).
///
/// Returns [`Error::Tensor`] when the shapes differ.
///
/// ```
/// use strajnet::tensors::Array;
/// use strajnet::testing::errors;
/// let a = Array::new(&[2, 2], vec![1., 2., 3., 4.]);
/// let b = Array::new(&[2, 2], vec![1., 2., 3., 5.]);
/// let c = errors("x", &a, &b).unwrap();
/// assert_eq!((c.max_abs, c.worst.clone(), c.numel), (1.0, vec![1, 1], 4));
/// assert!(c.within(0.2, 1.5) && !c.within(0.1, 1.5) && !c.within(0.0, 0.0));
/// assert!(errors("x", &b, &b).unwrap().within(0.0, 0.0)); // tolerance 0: identical values
/// ```
pub fn errors(name: &str, a: &Array, reference: &Array) -> Result<Comparison> {
    if a.shape != reference.shape {
        return Err(Error::tensor(name, format!("shapes differ: {:?} vs {:?}", a.shape, reference.shape)));
    }
    let (rel_l2, max_abs, worst) = error_stats(&a.data, &reference.data);
    let mut idx = vec![0; a.shape.len()];
    let mut rem = worst;
    for ax in (0..a.shape.len()).rev() {
        idx[ax] = rem % a.shape[ax];
        rem /= a.shape[ax];
    }
    Ok(Comparison { name: name.to_string(), window: None, rel_l2, max_abs, worst: idx, numel: a.len() })
}

/// Rows `y0..y1`, columns `x0..x1` of the spatial axes `(ay, ay+1)` of `a` (half-open), every
/// other axis whole: `[B,H,W,C]` with `ay = 1` gives `[B,y1-y0,x1-x0,C]`.
///
/// Returns [`Error::Other`] when the window is empty or does not fit the shape.
pub fn crop(a: &Array, ay: usize, y0: usize, y1: usize, x0: usize, x1: usize) -> Result<Array> {
    let s = &a.shape;
    if s.len() < ay + 2 || y1 > s[ay] || x1 > s[ay + 1] || y0 >= y1 || x0 >= x1 {
        return Err(Error::other("crop", format!("window rows {y0}..{y1} cols {x0}..{x1} does not fit shape {s:?}")));
    }
    let outer: usize = s[..ay].iter().product();
    let inner: usize = s[ay + 2..].iter().product();
    let (h, w) = (s[ay], s[ay + 1]);
    let mut data = Vec::with_capacity(outer * (y1 - y0) * (x1 - x0) * inner);
    for o in 0..outer {
        for r in y0..y1 {
            let start = ((o * h + r) * w + x0) * inner;
            data.extend_from_slice(&a.data[start..start + (x1 - x0) * inner]);
        }
    }
    let mut shape = s.clone();
    shape[ay] = y1 - y0;
    shape[ay + 1] = x1 - x0;
    Ok(Array::new(&shape, data))
}

/// The reference tensor `name` of a golden file and the same cells of `got` (the full tensor of
/// that name from a run): both whole when the file stores `name`, else the file's `name.crop`
/// and that window of `got` (the golden cases store a 128 x 128 window of the challenge logits).
///
/// Returns [`Error::Tensor`] when the file has neither, and the errors of [`crop`].
pub fn golden_window(file: &TensorFile, name: &str, got: &Array) -> Result<(Array, Array)> {
    if file.contains(name) {
        return Ok((file.f32(name)?, got.clone()));
    }
    let cropped = format!("{name}.crop");
    if !file.contains(&cropped) {
        return Err(Error::tensor(name, format!("{} holds neither `{name}` nor `{cropped}`", file.origin)));
    }
    let Some((_, (y0, y1, x0, x1))) = window_of(file, &cropped)? else { unreachable!("a `.crop` name always has a window") };
    let want = file.f32_of(&cropped, &[safetensors::Dtype::F32, safetensors::Dtype::F16])?;
    Ok((want, crop(got, spatial_axis(got.shape.len()), y0, y1, x0, x1)?))
}

/// The first spatial axis of a tensor: 1 for `[B,H,W,C]`, 2 for `[B,8,H,W,C]`.
fn spatial_axis(rank: usize) -> usize {
    if rank >= 5 {
        2
    } else {
        1
    }
}

/// Parse `rows a..b cols c..d`.
fn parse_rows_cols(s: &str) -> Option<(usize, usize, usize, usize)> {
    let w: Vec<&str> = s.split_whitespace().collect();
    let range = |t: &str| -> Option<(usize, usize)> {
        let (a, b) = t.split_once("..")?;
        Some((a.parse().ok()?, b.parse().ok()?))
    };
    if w.len() >= 4 && w[0] == "rows" && w[2] == "cols" {
        let (y0, y1) = range(w[1])?;
        let (x0, x1) = range(w[3])?;
        return Some((y0, y1, x0, x1));
    }
    None
}

/// Rows `y0..y1` and columns `x0..x1` of a tensor's two spatial axes.
type Window = (usize, usize, usize, usize);

/// How a tensor of one file relates to the full tensors of the other: the full tensor's name and
/// the window of it that was stored.
fn window_of(file: &TensorFile, stored: &str) -> Result<Option<(String, Window)>> {
    if let Some(base) = stored.strip_suffix(".crop") {
        let meta =
            file.meta("crop").ok_or_else(|| Error::tensor(stored, "a `.crop` tensor but the file has no `crop` metadata"))?;
        let v: serde_json::Value =
            serde_json::from_str(meta).map_err(|e| Error::format(&file.origin, format!("metadata `crop` is not JSON: {e}")))?;
        let g = |k: &str| v.get(k).and_then(|x| x.as_u64()).map(|x| x as usize);
        let (y0, x0, h, w) = match (g("y0"), g("x0"), g("h"), g("w")) {
            (Some(a), Some(b), Some(c), Some(d)) => (a, b, c, d),
            _ => return Err(Error::format(&file.origin, format!("metadata `crop` lacks y0/x0/h/w: {meta}"))),
        };
        return Ok(Some((base.to_string(), (y0, y0 + h, x0, x0 + w))));
    }
    if let Some(m) = file.meta(&format!("crop.{stored}")) {
        let win = parse_rows_cols(m)
            .ok_or_else(|| Error::format(&file.origin, format!("metadata `crop.{stored}` is not `rows a..b cols c..d`: {m}")))?;
        return Ok(Some((stored.to_string(), win)));
    }
    Ok(None)
}

/// Compare every tensor the two files share (`b` is the reference), including cropped ones.
///
/// A cropped tensor of either file (the module's two conventions) is compared with that window
/// of the full tensor of the same name in the other file (`[B,H,W,C]`, or `[B,8,H,W,C]` with the
/// window on axes 2 and 3); a tensor present in only one file is skipped. The cropped side must
/// be F32 or F16, the full side a floating dtype. Returns [`Error::Tensor`] for a `.crop`
/// tensor without `crop` metadata or an unreadable dtype, [`Error::Format`] for malformed crop
/// metadata, and the errors of [`crop`] and [`errors`].
pub fn compare_files(a: &TensorFile, b: &TensorFile) -> Result<Vec<Comparison>> {
    let mut out = Vec::new();
    let mut done = std::collections::BTreeSet::new();
    // Cropped tensors in either file against the full tensor in the other.
    for (cropped, full, cropped_is_ref) in [(b, a, true), (a, b, false)] {
        for name in cropped.tensors.keys() {
            let Some((base, (y0, y1, x0, x1))) = window_of(cropped, name)? else { continue };
            // Both stored with the same crop: compare directly below.
            let Some(_) = full.tensors.get(&base) else { continue };
            if full.contains(name) && window_of(full, name)?.is_some() {
                continue;
            }
            let small = cropped.f32_of(name, &[safetensors::Dtype::F32, safetensors::Dtype::F16])?;
            let big = full.f32(&base)?;
            let win = crop(&big, spatial_axis(big.shape.len()), y0, y1, x0, x1)?;
            let mut c = if cropped_is_ref { errors(&base, &win, &small)? } else { errors(&base, &small, &win)? };
            c.window = Some(format!("rows {y0}..{y1} cols {x0}..{x1}"));
            done.insert(base.clone());
            out.push(c);
        }
    }
    for (name, ta) in &a.tensors {
        if done.contains(name) || !b.contains(name) {
            continue;
        }
        let tb = b.get(name)?;
        let (x, y) = (a.f32_of(name, &[ta.dtype])?, b.f32_of(name, &[tb.dtype])?);
        out.push(errors(name, &x, &y)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn errors_and_crop() {
        let a = Array::new(&[1, 2, 2, 1], vec![1., 2., 3., 4.]);
        let b = Array::new(&[1, 2, 2, 1], vec![1., 2., 3., 5.]);
        let c = errors("x", &a, &b).unwrap();
        assert_eq!(c.max_abs, 1.0);
        assert_eq!(c.worst, vec![0, 1, 1, 0]);
        let w = crop(&a, 1, 1, 2, 0, 2).unwrap();
        assert_eq!(w.data, vec![3., 4.]);
        assert_eq!(parse_rows_cols("rows 28..36 cols 1..2 of the full tensor"), Some((28, 36, 1, 2)));
    }
}
