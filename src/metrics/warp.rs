//! The flow warp of Waymo's `_flow_warp`: the flow-origin occupancy of a waypoint sampled
//! bilinearly where the predicted backward flow points to.
//!
//! Waymo builds an identity grid (x = column, y = row, pixel centres at integer coordinates,
//! `PixelType.INTEGER`), adds the predicted flow, zero-pads the image by one cell (adding 1 to
//! the coordinates), and hands it to `tensorflow_graphics.image.transformer.sample` with its
//! default zero border, which pads once more (adding 1 again) and calls
//! `tfa.image.interpolate_bilinear`. That clamps the lower corner to the padded image and the
//! interpolation weights to [0, 1]. The net effect is bilinear sampling of the origin image
//! extended by zeros: points more than one cell outside read 0. This function reproduces the
//! same f32 operations in the same order, so the GPU kernel and any port can match it exactly.

use super::Occupancy;

/// Warp `origin` (`h*w`, row-major) by `flow` (`h*w*2`, interleaved dx, dy in cells):
/// output cell (row, col) is `origin` sampled at `(x, y) = (col + dx, row + dy)`.
///
/// The result equals [`sample`] at every cell, bit for bit (the same f32 operations); it reads
/// a zero-padded copy of the origin instead of testing every corner against the border.
pub fn flow_warp(origin: &[f32], flow: &[f32], h: usize, w: usize) -> Vec<f32> {
    assert_eq!(flow.len(), h * w * 2, "flow_warp: flow must hold h*w*2 values");
    let mut padded = vec![];
    let sampler = Sampler::new(origin, h, w, &mut padded);
    let mut out = vec![0.0; h * w];
    warp_rows(&sampler, flow, &mut out);
    out
}

/// The origin of a warp, zero-padded twice as `sample` pads it, with the constants of its
/// coordinates: the bilinear sampling of [`flow_warp`] one cell or one block of cells at a time.
pub(crate) struct Sampler<'a> {
    padded: &'a [f32],
    h: usize,
    w: usize,
    x_max: f32,
    y_max: f32,
}

impl<'a> Sampler<'a> {
    /// Pad `origin` (`h*w` occupancies of any [`Occupancy`] type) into `padded`, which is
    /// resized and overwritten, so that a caller warping many grids reuses its memory (fresh
    /// pages cost a fault each).
    pub(crate) fn new<T: Occupancy>(origin: &[T], h: usize, w: usize, padded: &'a mut Vec<f32>) -> Self {
        assert_eq!(origin.len(), h * w, "flow_warp: origin must hold h*w values");
        assert!((h + 4).checked_mul(w + 4).is_some_and(|n| n <= u32::MAX as usize), "flow_warp: a {h}x{w} grid is too large");
        // The twice-padded image of `sample`: padded (r, c) is original (r - 2, c - 2), else 0.
        let pw = w + 4;
        padded.clear();
        padded.resize((h + 4) * pw, 0.0);
        for r in 0..h {
            for (p, o) in padded[(r + 2) * pw + 2..][..w].iter_mut().zip(&origin[r * w..][..w]) {
                *p = o.value();
            }
        }
        Sampler { padded, h, w, x_max: (w + 2) as f32, y_max: (h + 2) as f32 }
    }

    /// Rows and columns of the grid.
    pub(crate) fn size(&self) -> (usize, usize) {
        (self.h, self.w)
    }

    /// Where cell (row, col) with flow (dx, dy) samples: the index of its top-left corner in the
    /// padded image and the two interpolation weights. As in `sample`: coordinates in the
    /// padded image, floors clamped to it, weights to [0, 1].
    #[inline(always)]
    pub(crate) fn locate(&self, col: f32, row: f32, dx: f32, dy: f32) -> (u32, f32, f32) {
        // The clamped floors are whole numbers in 0..=w+2 (a NaN becomes 0: `max` ignores it).
        let axis = |q: f32, max: f32| -> (f32, f32) {
            let floor = q.floor().max(0.0).min(max);
            (floor, (q - floor).clamp(0.0, 1.0))
        };
        let (x, y) = (col + dx, row + dy);
        let (fx, wx) = axis((x + 1.0) + 1.0, self.x_max);
        let (fy, wy) = axis((y + 1.0) + 1.0, self.y_max);
        // SAFETY: `axis` gives whole numbers in 0..=h+2 and 0..=w+2 (never NaN or infinite;
        // `new` asserts the sizes fit), so the conversions are exact; unchecked (and to a signed
        // integer, which every x86 vector unit converts to), they are one instruction each and
        // a block of cells vectorises.
        let (ix, iy) = unsafe { (fx.to_int_unchecked::<i32>() as u32, fy.to_int_unchecked::<i32>() as u32) };
        // In 32 bits (`new` asserts the padded image's cells fit), so that it vectorises.
        (iy * (self.w as u32 + 4) + ix, wx, wy)
    }

    /// The four corners (top-left, top-right, bottom-left, bottom-right) at a located index.
    #[inline(always)]
    pub(crate) fn corners(&self, at: u32) -> [f32; 4] {
        let (at, pw) = (at as usize, self.w + 4);
        let (t, b) = (&self.padded[at..][..2], &self.padded[at + pw..][..2]);
        [t[0], t[1], b[0], b[1]]
    }

    /// The bilinear interpolation of the corners with the weights, in `sample`'s order.
    #[inline(always)]
    pub(crate) fn interpolate([tl, tr, bl, br]: [f32; 4], wx: f32, wy: f32) -> f32 {
        let lerp = |a: f32, t: f32, b: f32| a * (b - t) + t;
        lerp(wy, lerp(wx, tl, tr), lerp(wx, bl, br))
    }
}

/// The loop of [`flow_warp`], compiled for wider instruction sets too (`floor` is one
/// instruction with SSE4.1; no fused multiply-add is formed, so the results do not change).
/// Cells go in blocks of 8 whose coordinates, corners and interpolations are computed side by
/// side, lane by lane, so that they vectorise.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn warp_rows(sampler: &Sampler, flow: &[f32], out: &mut [f32]) {
    const L: usize = 8;
    let (h, w) = sampler.size();
    for row in 0..h {
        let flow_row = &flow[row * w * 2..][..w * 2];
        let out_row = &mut out[row * w..][..w];
        let blocks = w / L * L;
        for c0 in (0..blocks).step_by(L) {
            let f = &flow_row[2 * c0..][..2 * L];
            let (mut at, mut wx, mut wy) = ([0u32; L], [0f32; L], [0f32; L]);
            for l in 0..L {
                (at[l], wx[l], wy[l]) = sampler.locate((c0 + l) as f32, row as f32, f[2 * l], f[2 * l + 1]);
            }
            let corners: [[f32; 4]; L] = std::array::from_fn(|l| sampler.corners(at[l]));
            for l in 0..L {
                out_row[c0 + l] = Sampler::interpolate(corners[l], wx[l], wy[l]);
            }
        }
        for col in blocks..w {
            let (at, wx, wy) = sampler.locate(col as f32, row as f32, flow_row[2 * col], flow_row[2 * col + 1]);
            out_row[col] = Sampler::interpolate(sampler.corners(at), wx, wy);
        }
    }
}

/// Bilinear sample of `origin` at (x, y) with the zero border, computed as the two paddings and
/// `interpolate_bilinear` compute it.
pub fn sample(origin: &[f32], h: usize, w: usize, x: f32, y: f32) -> f32 {
    // Coordinates in the twice-padded image of (h + 4) x (w + 4) cells.
    let (xp, yp) = ((x + 1.0) + 1.0, (y + 1.0) + 1.0);
    let axis = |q: f32, size: usize| -> (i64, f32) {
        let floor = q.floor().max(0.0).min((size + 4 - 2) as f32);
        let alpha = (q - floor).clamp(0.0, 1.0);
        (floor as i64, alpha)
    };
    let (x0, ax) = axis(xp, w);
    let (y0, ay) = axis(yp, h);
    // A padded index i is original index i - 2; everything outside the original is 0.
    let at = |yi: i64, xi: i64| -> f32 {
        let (r, c) = (yi - 2, xi - 2);
        if r < 0 || c < 0 || r >= h as i64 || c >= w as i64 {
            0.0
        } else {
            origin[r as usize * w + c as usize]
        }
    };
    let (tl, tr) = (at(y0, x0), at(y0, x0 + 1));
    let (bl, br) = (at(y0 + 1, x0), at(y0 + 1, x0 + 1));
    let top = ax * (tr - tl) + tl;
    let bottom = ax * (br - bl) + bl;
    ay * (bottom - top) + top
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_flow_is_identity_and_shifts_move_content() {
        let (h, w) = (4, 5);
        let origin: Vec<f32> = (0..h * w).map(|i| (i % 7) as f32 / 7.0).collect();
        assert_eq!(flow_warp(&origin, &vec![0.0; h * w * 2], h, w), origin);
        // dx = +1: every cell reads its right neighbour; the last column reads the zero border.
        let shift: Vec<f32> = (0..h * w).flat_map(|_| [1.0, 0.0]).collect();
        let out = flow_warp(&origin, &shift, h, w);
        for r in 0..h {
            for c in 0..w {
                let want = if c + 1 < w { origin[r * w + c + 1] } else { 0.0 };
                assert_eq!(out[r * w + c], want);
            }
        }
    }

    #[test]
    fn equals_sample_at_every_cell() {
        // Irregular flows (fractions, borders, far outside, exact integers, infinities, NaN), on
        // grids with and without a partial block of 8 columns.
        let mut next = crate::metrics::test_uniform(12345);
        for (h, w) in [(9, 13), (5, 16), (3, 7), (1, 1)] {
            let origin: Vec<f32> = (0..h * w).map(|i| ((i * 37) % 11) as f32 / 10.0).collect();
            for scale in [0.3f32, 2.0, 9.0, 40.0, 1e6, f32::INFINITY] {
                let flow: Vec<f32> = (0..h * w * 2)
                    .map(|i| match i % 13 {
                        5 => f32::NAN,
                        9 => 1.0,
                        _ => (next() - 0.5) * scale,
                    })
                    .collect();
                let got = flow_warp(&origin, &flow, h, w);
                for r in 0..h {
                    for c in 0..w {
                        let (dx, dy) = (flow[(r * w + c) * 2], flow[(r * w + c) * 2 + 1]);
                        let want = sample(&origin, h, w, c as f32 + dx, r as f32 + dy);
                        let g = got[r * w + c];
                        let same = g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan());
                        assert!(same, "{h}x{w}, cell ({r}, {c}), scale {scale}: {g} vs {want}");
                    }
                }
            }
        }
    }

    #[test]
    fn half_cell_and_border() {
        // One occupied cell at (row 1, col 1) of a 3x3 grid.
        let mut origin = vec![0.0; 9];
        origin[4] = 1.0;
        assert_eq!(sample(&origin, 3, 3, 1.5, 1.0), 0.5);
        assert_eq!(sample(&origin, 3, 3, 1.5, 1.5), 0.25);
        assert_eq!(sample(&origin, 3, 3, 0.75, 1.0), 0.75);
        // Half a cell outside the grid, next to an occupied border cell: half of it.
        let ones = vec![1.0; 9];
        assert_eq!(sample(&ones, 3, 3, -0.5, 1.0), 0.5);
        assert_eq!(sample(&ones, 3, 3, 2.5, 2.5), 0.25);
        // Far outside: 0.
        assert_eq!(sample(&ones, 3, 3, -7.0, 1.0), 0.0);
        assert_eq!(sample(&ones, 3, 3, 1.0, 40.0), 0.0);
    }
}
