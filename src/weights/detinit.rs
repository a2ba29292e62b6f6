//! Deterministic weights (MODEL.md section 13): every tensor computed from (seed, name, shape).

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(GOLDEN);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The per-tensor hash `h` of section 13.
pub fn tensor_hash(name: &str, seed: u64) -> u64 {
    fnv1a64(name.as_bytes()) ^ seed.wrapping_mul(GOLDEN)
}

/// The scale of a tensor, rounded to f32 once; `None` for `.gamma` (which uses `1 + 0.1 u`).
pub fn scale(name: &str, shape: &[usize]) -> Option<f32> {
    if name.ends_with(".gamma") {
        return None;
    }
    if name.ends_with(".bias") || name.ends_with(".beta") || name.contains("rpe") || shape.len() < 2 {
        return Some(0.02);
    }
    let r: usize = shape[..shape.len() - 2].iter().product();
    let fan_in = (r * shape[shape.len() - 2]) as f64;
    let fan_out = (r * shape[shape.len() - 1]) as f64;
    Some((6.0 / (fan_in + fan_out)).sqrt() as f32)
}

/// Every element of tensor `name` with `shape`, row-major.
pub fn tensor(name: &str, shape: &[usize], seed: u64) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let h = tensor_hash(name, seed);
    let s = scale(name, shape);
    (0..n as u64)
        .map(|i| {
            let x = splitmix64(h.wrapping_add(i));
            let u = (x >> 40) as f32 * (2.0f32).powi(-23) - 1.0;
            match s {
                Some(s) => s * u,
                None => 1.0 + 0.1f32 * u,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first(name: &str, shape: &[usize], seed: u64, expect: &[f64]) {
        let t = tensor(name, shape, seed);
        for (i, &e) in expect.iter().enumerate() {
            assert_eq!(t[i], e as f32, "{name} element {i}");
        }
    }

    #[test]
    fn model_md_test_vectors() {
        first(
            "encoder.patch_embed.ogm.weight",
            &[4, 4, 22, 96],
            1,
            &[0.020360294729471207, -0.04464219883084297, -0.020076686516404152, 0.028055956587195396],
        );
        first("x.gamma", &[8], 1, &[1.0354957580566406, 0.9358991980552673, 0.9334101676940918, 1.0395485162734985]);
        first("x.bias", &[3], 1, &[0.0073349736630916595, 0.003616547444835305, -0.006893377285450697]);
    }

    /// (tensor, shape, seed, tensor hash, scale (None: not drawn from the seed), first three
    /// values, last value): MODEL.md section 13 test vectors.
    type Vector<'a> = (&'a str, &'a [usize], u64, u64, Option<f64>, [f64; 3], f64);

    #[test]
    fn model_md_real_tensor_vectors() {
        let cases: &[Vector] = &[
            (
                "encoder.patch_embed.ogm.weight",
                &[4, 4, 11, 96],
                1,
                0xfb639b69bf433835,
                Some(0.0592002794),
                [0.021381255239248276, -0.04688076674938202, -0.021083425730466843],
                -0.015573492273688316,
            ),
            (
                "encoder.stage1.block0.attn.rpe_table",
                &[225, 3],
                1,
                0xdc4ac6861dd4a541,
                Some(0.02),
                [0.006436946336179972, 0.012798954732716084, 3.85475141229108e-05],
                -0.0021982884500175714,
            ),
            (
                "fgmsa.rpe_table",
                &[31, 31, 8],
                2,
                0x933af92fb3d1140f,
                Some(0.02),
                [0.018407249823212624, -0.008831774815917015, 0.013314768671989441],
                0.005944135133177042,
            ),
            (
                "encoder.embed_norm.gamma",
                &[96],
                3,
                0x72870b4147ad7f53,
                None,
                [1.098463535308838, 1.0410228967666626, 1.080582857131958],
                1.0854464769363403,
            ),
            (
                "decoder.skip0.weight",
                &[8, 1, 1, 192, 192],
                4,
                0x2bcd11eb0d23dbb6,
                Some(0.0441941731),
                [0.04214278608560562, 0.025935662910342216, 0.016174791380763054],
                -0.0016715123783797026,
            ),
            (
                "cross.wp7.attn.query.weight",
                &[3, 384, 42],
                1,
                0xc6d6a37ccffc3f8f,
                Some(0.0685188696),
                [0.03630010783672333, 0.04600322246551514, 0.005910394247621298],
                -0.028798947110772133,
            ),
        ];
        for &(name, shape, seed, h, sc, firsts, last) in cases {
            assert_eq!(tensor_hash(name, seed), h, "{name}: hash");
            match (scale(name, shape), sc) {
                (Some(a), Some(b)) => assert!((a as f64 - b).abs() < 1e-9, "{name}: scale {a} vs {b}"),
                (None, None) => {}
                (a, b) => panic!("{name}: scale {a:?} vs {b:?}"),
            }
            let t = tensor(name, shape, seed);
            for i in 0..3 {
                assert_eq!(t[i], firsts[i] as f32, "{name} element {i}");
            }
            assert_eq!(*t.last().unwrap(), last as f32, "{name} last element");
        }
    }
}
