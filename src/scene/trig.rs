//! TensorFlow's float32 sine and cosine on the CPU, bit for bit.
//!
//! `tf.sin` / `tf.cos` of a tensor of 8 or more floats do not call the C library: TensorFlow's
//! Eigen evaluates them 8 lanes at a time with its own polynomial (`psincos_float` in Eigen's
//! `GenericPacketMathFunctions.h`, the version TensorFlow 2.12 ships), which is within 2 ulp of
//! the true value but not always the correctly rounded float the C library returns. Waymo's
//! occupancy grids and the authors' preprocessing take the sine and cosine of every agent's
//! heading that way, and a one-ulp difference moves a box-lattice point that lies on a cell
//! boundary into the next cell (the `Scenario` golden has one: a flow value of 7.5 instead of
//! 7.667). So the scene pipeline computes agent headings' sines and cosines here.
//!
//! This is Eigen's algorithm as compiled for TensorFlow's x86 wheels (AVX, no FMA: every
//! multiply-add rounds twice): reduce by the nearest multiple of pi/2 with a four-part
//! Cody-Waite split of pi/2 (Payne-Hanek for |x| beyond 25966 / 18838), then a degree-7 odd
//! polynomial for sin or a degree-8 even one for cos on [-pi/4, pi/4], chosen by the quadrant.
//! Checked against `tf.sin` / `tf.cos` of TensorFlow 2.12 on 4096 inputs (see the tests).

/// `a * b + c` as Eigen's `pmadd` without FMA: two roundings.
#[inline(always)]
fn madd(a: f32, b: f32, c: f32) -> f32 {
    a * b + c
}

/// Eigen's `trig_reduce_huge`: `x - q pi/2` for large `x`, with `q` (mod 4 is what matters).
fn reduce_huge(xf: f32) -> (f32, i32) {
    const PIO2_62: f64 = 3.4061215800865545e-19; // pi/2 * 2^-62
    const HALF: u64 = 1 << 61; // 0.5 in 2.62 fixed point
                               // 192 bits of 2/pi, as Eigen stores them (shifted copies, 8 bits apart).
    const TWO_OVER_PI: [u32; 26] = [
        0x00000028, 0x000028be, 0x0028be60, 0x28be60db, 0xbe60db93, 0x60db9391, 0xdb939105, 0x9391054a, 0x91054a7f, 0x054a7f09,
        0x4a7f09d5, 0x7f09d5f4, 0x09d5f47d, 0xd5f47d4d, 0xf47d4d37, 0x7d4d3770, 0x4d377036, 0x377036d8, 0x7036d8a5, 0x36d8a566,
        0xd8a5664f, 0xa5664f10, 0x664f10e4, 0x4f10e410, 0x10e41000, 0xe4100000,
    ];
    let bits = xf.to_bits();
    let e = (bits >> 23).wrapping_sub(118);
    let xi = ((bits & 0x007f_ffff) | 0x0080_0000) << (e & 7);
    let i = (e >> 3) as usize;
    let (t1, t2, t3) = (TWO_OVER_PI[i - 1], TWO_OVER_PI[i + 3], TWO_OVER_PI[i + 7]);
    let mut p = u64::from(xi) * u64::from(t3);
    p = u64::from(xi) * u64::from(t2) + (p >> 32);
    p = (u64::from(xi.wrapping_mul(t1)) << 32).wrapping_add(p);
    let q = p.wrapping_add(HALF) >> 62;
    p = p.wrapping_sub(q << 62);
    ((p as i64 as f64 * PIO2_62) as f32, q as i32)
}

/// Eigen's constants, as float bits (its decimal literals rounded to float).
mod k {
    /// 2/pi.
    pub const TWO_OVER_PI: u32 = 0x3f22f983;
    /// 1.5 * 2^23: adding and subtracting it rounds to an integer.
    pub const ROUNDING_MAGIC: u32 = 0x4b400000;
    /// -pi/2 in four parts (the split Eigen uses without FMA).
    pub const MINUS_PIO2: [u32; 4] = [0xbfc90000, 0xb9fdc000, 0x342ee000, 0x2e74b9ee];
    /// The cosine polynomial in x^2, highest degree first (then -0.5 and 1).
    pub const COS: [u32; 3] = [0x37cc730b, 0xbab6036e, 0x3d2aaa9e];
    /// The sine polynomial in x^2, highest degree first.
    pub const SIN: [u32; 3] = [0xb94d70ca, 0x3c0885d3, 0xbe2aaaa8];
}

/// Eigen's `psincos_float` for one lane: `sin(x)` if `sine`, else `cos(x)`.
fn sincos(x_in: f32, sine: bool) -> f32 {
    let f = f32::from_bits;
    let magic = f(k::ROUNDING_MAGIC);
    let mut x = x_in.abs();
    let y_round = x * f(k::TWO_OVER_PI) + magic;
    let mut y_int = y_round.to_bits() as i32;
    let y = y_round - magic;
    for part in k::MINUS_PIO2 {
        x = madd(y, f(part), x);
    }
    let huge = if sine { 25966.0 } else { 18838.0 };
    if x_in.abs() >= huge && x_in.is_finite() {
        (x, y_int) = reduce_huge(x_in.abs());
    }
    let sign_source = if sine { x_in.to_bits() ^ ((y_int as u32) << 30) } else { (y_int.wrapping_add(1) as u32) << 30 };
    let sign = sign_source & 0x8000_0000;
    let x2 = x * x;
    let mut c = f(k::COS[0]);
    c = madd(c, x2, f(k::COS[1]));
    c = madd(c, x2, f(k::COS[2]));
    c = madd(c, x2, -0.5);
    c = madd(c, x2, 1.0);
    let mut s = f(k::SIN[0]);
    s = madd(s, x2, f(k::SIN[1]));
    s = madd(s, x2, f(k::SIN[2]));
    s *= x2;
    s = madd(s, x, x);
    // Even quadrants take the sine polynomial for sin and the cosine one for cos.
    let even_quadrant = y_int & 1 == 0;
    let v = if sine == even_quadrant { s } else { c };
    f32::from_bits(v.to_bits() ^ sign)
}

/// `tf.sin(x)` as TensorFlow computes it for a float32 tensor of 8 or more elements.
pub fn tf_sin(x: f32) -> f32 {
    sincos(x, true)
}

/// `tf.cos(x)` as TensorFlow computes it for a float32 tensor of 8 or more elements.
pub fn tf_cos(x: f32) -> f32 {
    sincos(x, false)
}
