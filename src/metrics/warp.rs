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

/// Warp `origin` (`h*w`, row-major) by `flow` (`h*w*2`, interleaved dx, dy in cells):
/// output cell (row, col) is `origin` sampled at `(x, y) = (col + dx, row + dy)`.
///
/// The result equals [`sample`] at every cell, bit for bit (the same f32 operations); it reads
/// a zero-padded copy of the origin instead of testing every corner against the border.
pub fn flow_warp(origin: &[f32], flow: &[f32], h: usize, w: usize) -> Vec<f32> {
    let mut out = vec![];
    flow_warp_into(origin, flow, h, w, &mut vec![], &mut out);
    out
}

/// [`flow_warp`] into `out`, with `padded` as scratch: both are resized and overwritten, so
/// that a caller warping many grids reuses their memory (fresh pages cost a fault each).
pub fn flow_warp_into(origin: &[f32], flow: &[f32], h: usize, w: usize, padded: &mut Vec<f32>, out: &mut Vec<f32>) {
    assert_eq!(origin.len(), h * w, "flow_warp: origin must hold h*w values");
    assert_eq!(flow.len(), h * w * 2, "flow_warp: flow must hold h*w*2 values");
    assert!(h.max(w) < i32::MAX as usize / 2, "flow_warp: a {h}x{w} grid is too large");
    // The twice-padded image of `sample`: padded (r, c) is original (r - 2, c - 2), else 0.
    let pw = w + 4;
    padded.clear();
    padded.resize((h + 4) * pw, 0.0);
    for r in 0..h {
        padded[(r + 2) * pw + 2..][..w].copy_from_slice(&origin[r * w..][..w]);
    }
    out.clear();
    out.resize(h * w, 0.0);
    warp_padded(padded, flow, h, w, out);
}

/// The loop of [`flow_warp`], compiled for wider instruction sets too (`floor` is one
/// instruction with SSE4.1; no fused multiply-add is formed, so the results do not change).
/// Cells go in blocks of 8 whose coordinates, weights and interpolations are computed side by
/// side, lane by lane with the operations of [`sample`], so that they vectorise.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1"))]
fn warp_padded(padded: &[f32], flow: &[f32], h: usize, w: usize, out: &mut [f32]) {
    const L: usize = 8;
    let pw = w + 4;
    let (x_max, y_max) = ((w + 2) as f32, (h + 2) as f32);
    // As in `sample`: coordinates in the padded image, floors clamped to it, weights to [0, 1].
    // The clamped floors are whole numbers in 0..=w+2 (a NaN becomes 0: `max` ignores it).
    let axis = |q: f32, max: f32| -> (f32, f32) {
        let floor = q.floor().max(0.0).min(max);
        (floor, (q - floor).clamp(0.0, 1.0))
    };
    let lerp = |a: f32, t: f32, b: f32| a * (b - t) + t;
    for row in 0..h {
        let flow_row = &flow[row * w * 2..][..w * 2];
        let out_row = &mut out[row * w..][..w];
        let (blocks, rest) = (w / L * L, w % L);
        for c0 in (0..blocks).step_by(L) {
            let f = &flow_row[2 * c0..][..2 * L];
            let (mut at, mut ax, mut ay) = ([0usize; L], [0f32; L], [0f32; L]);
            for l in 0..L {
                let (x, y) = ((c0 + l) as f32 + f[2 * l], row as f32 + f[2 * l + 1]);
                let (fx, wx) = axis((x + 1.0) + 1.0, x_max);
                let (fy, wy) = axis((y + 1.0) + 1.0, y_max);
                // SAFETY: `axis` gives whole numbers in 0..=h+2 and 0..=w+2 (never NaN or
                // infinite; `flow_warp` asserts the sizes fit), so the conversions are exact.
                let (ix, iy) = unsafe { (fx.to_int_unchecked::<u32>(), fy.to_int_unchecked::<u32>()) };
                at[l] = iy as usize * pw + ix as usize;
                (ax[l], ay[l]) = (wx, wy);
            }
            let (mut tl, mut tr, mut bl, mut br) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L]);
            for l in 0..L {
                let (t, b) = (&padded[at[l]..][..2], &padded[at[l] + pw..][..2]);
                (tl[l], tr[l], bl[l], br[l]) = (t[0], t[1], b[0], b[1]);
            }
            let o = &mut out_row[c0..][..L];
            for l in 0..L {
                let (top, bottom) = (lerp(ax[l], tl[l], tr[l]), lerp(ax[l], bl[l], br[l]));
                o[l] = lerp(ay[l], top, bottom);
            }
        }
        for col in blocks..blocks + rest {
            let (x, y) = (col as f32 + flow_row[2 * col], row as f32 + flow_row[2 * col + 1]);
            let (fx, ax) = axis((x + 1.0) + 1.0, x_max);
            let (fy, ay) = axis((y + 1.0) + 1.0, y_max);
            let at = fy as usize * pw + fx as usize;
            let (t, b) = (&padded[at..][..2], &padded[at + pw..][..2]);
            out_row[col] = lerp(ay, lerp(ax, t[0], t[1]), lerp(ax, b[0], b[1]));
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
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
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
