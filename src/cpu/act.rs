//! Activations and the bilinear sampler (MODEL.md section 1).

use crate::model::Act;

/// `e^x` in f32 for every finite input, written so that loops over slices vectorise (no
/// libm call): Cody-Waite reduction `x = n ln2 + r`, |r| <= ln2/2, a degree-6 polynomial for
/// `e^r`, and `2^n` built from the exponent bits. Within 2 ulp of the exact value where that is
/// a normal number; exactly 0 below -87.3, where `e^x` is subnormal or rounds to 0 (so masked
/// softmax entries, `exp(-1e10)`, are 0 as in TF, and never feed subnormal operands, which cost
/// a microcode assist per operation on many x86 cores, into the products after them).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Below -87.3 e^x is subnormal: compute on the clamped value (2^n stays a normal number)
    // and return 0 there.
    let tiny = x < -87.3;
    let x = x.clamp(-87.3, 88.7);
    // round-to-nearest via the 1.5 * 2^23 trick (vectorises, unlike f32::round)
    let magic = 12_582_912.0f32;
    let t = x * LOG2E + magic;
    let n = t - magic;
    // the integer n sits in the low mantissa bits of t (no float-to-int conversion needed)
    let n_int = t.to_bits() as i32 - magic.to_bits() as i32;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (0.166_666_67 + r * (0.041_666_668 + r * (0.008_333_452 + r * 0.001_388_89)))));
    let scale = f32::from_bits(((n_int + 127) << 23) as u32);
    if tiny {
        0.0
    } else {
        p * scale
    }
}

/// GELU, tanh approximation: `0.5 x (1 + tanh(y))` with `y = sqrt(2/pi) (x + 0.044715 x³)`,
/// computed as `x / (1 + e^{-2y})` (the same function: `(1 + tanh y) / 2` is the logistic of
/// `2y`), which saturates correctly at both ends and takes one `exp` and one division, six
/// operations fewer than through `tanh`. `-2y = x (A + B x²)` with `A = -2 sqrt(2/pi)` and
/// `B = 0.044715 A` in f32.
#[inline(always)]
pub fn gelu_tanh(x: f32) -> f32 {
    const A: f32 = -2.0 * 0.797_884_6;
    const B: f32 = 0.044715 * A;
    x / (1.0 + exp(x * (A + B * (x * x))))
}

#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        exp(x) - 1.0
    }
}

#[inline(always)]
pub fn apply(act: Act, x: f32) -> f32 {
    match act {
        Act::None => x,
        Act::Gelu => gelu_tanh(x),
        Act::Elu => elu(x),
        Act::Tanh(s) => x.tanh() * s,
    }
}

/// `act` over a slice; one loop per activation so that each vectorises (for AVX-512 and
/// AVX2 too, chosen at run time).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
pub fn apply_slice(act: Act, xs: &mut [f32]) {
    match act {
        Act::None => {}
        Act::Gelu => xs.iter_mut().for_each(|x| *x = gelu_tanh(*x)),
        Act::Elu => xs.iter_mut().for_each(|x| *x = elu(*x)),
        Act::Tanh(s) => xs.iter_mut().for_each(|x| *x = x.tanh() * s),
    }
}

/// Bilinear sample of a single-channel image `img [h,w]` at `(x = column, y = row)`, pixel
/// centres at integer coordinates, zero outside; computed as TF does (pad one ring of zeros,
/// shift by one, clamp the floor to the padded image, interpolate top then bottom).
#[cfg(test)]
pub fn bilinear_zero_border(img: &[f32], h: usize, w: usize, x: f32, y: f32) -> f32 {
    let (hp, wp) = (h as i64 + 2, w as i64 + 2);
    let at = |r: i64, c: i64| -> f32 {
        // padded coordinates: image pixel (r-1, c-1), zero on the ring
        if r >= 1 && r <= h as i64 && c >= 1 && c <= w as i64 {
            img[(r - 1) as usize * w + (c - 1) as usize]
        } else {
            0.0
        }
    };
    let (qx, qy) = (x + 1.0, y + 1.0);
    let fx = (qx.floor() as i64).clamp(0, wp - 2);
    let fy = (qy.floor() as i64).clamp(0, hp - 2);
    let ax = (qx - fx as f32).clamp(0.0, 1.0);
    let ay = (qy - fy as f32).clamp(0.0, 1.0);
    let tl = at(fy, fx);
    let tr = at(fy, fx + 1);
    let bl = at(fy + 1, fx);
    let br = at(fy + 1, fx + 1);
    let top = tl + ax * (tr - tl);
    let bottom = bl + ax * (br - bl);
    top + ay * (bottom - top)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn sampler_is_zero_outside_and_exact_on_pixels() {
        let img = [1.0, 2.0, 3.0, 4.0]; // 2x2
        assert_eq!(bilinear_zero_border(&img, 2, 2, 0.0, 0.0), 1.0);
        assert_eq!(bilinear_zero_border(&img, 2, 2, 1.0, 1.0), 4.0);
        assert_eq!(bilinear_zero_border(&img, 2, 2, 0.5, 0.0), 1.5);
        assert_eq!(bilinear_zero_border(&img, 2, 2, -0.5, 0.0), 0.5);
        assert_eq!(bilinear_zero_border(&img, 2, 2, -1.0, 0.0), 0.0);
        assert_eq!(bilinear_zero_border(&img, 2, 2, 5.0, -7.0), 0.0);
        assert_eq!(bilinear_zero_border(&img, 2, 2, 1.5, 1.0), 2.0);
    }
    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let e = (x as f64).exp();
            let rel = ((exp(x) as f64 - e) / e).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 3.0 * f32::EPSILON as f64, "exp worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        for x in [-87.31f32, -100.0, -1e10, f32::MIN] {
            assert_eq!(exp(x), 0.0, "exp({x}) is 0, never subnormal");
        }
        assert!(exp(-87.3).is_normal());
    }
    #[test]
    fn activations() {
        assert_eq!(elu(2.0), 2.0);
        assert!((elu(-1.0) - (-0.632_120_56)).abs() < 1e-7);
        assert!((gelu_tanh(1.0) - 0.841_192).abs() < 1e-5);
        for &x in &[-30.0f32, -9.0, -3.0, -0.1, 0.0, 1e-4, 0.7, 5.0, 40.0, 1e20, -1e20] {
            let exact = 0.5 * x as f64 * (1.0 + (0.7978845608f64 * (x as f64 + 0.044715 * (x as f64).powi(3))).tanh());
            assert!((gelu_tanh(x) as f64 - exact).abs() < 1e-6 * (1.0 + exact.abs()), "gelu({x})");
            assert!((elu(x) as f64 - if x > 0.0 { x as f64 } else { (x as f64).exp_m1() }).abs() < 1e-7, "elu({x})");
        }
        assert_eq!(apply(Act::Tanh(8.0), 0.0), 0.0);
    }
}
