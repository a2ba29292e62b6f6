//! The scene pipeline's sine and cosine against TensorFlow's (`tf.sin` / `tf.cos` of TF 2.12 on
//! the CPU, test vectors made by scripts/make-tf-trig.py), bit for bit.

use strajnet::scene::trig::{tf_cos, tf_sin};
use strajnet::tensors::TensorFile;

#[test]
fn sin_and_cos_equal_tensorflows_bit_for_bit() {
    let f = TensorFile::open(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/tf-trig.safetensors.gz")).unwrap();
    let (x, sin, cos) = (f.f32("x").unwrap().data, f.f32("sin").unwrap().data, f.f32("cos").unwrap().data);
    assert_eq!(x.len(), 4096);
    let mut bad = Vec::new();
    let mut libm_differs = 0;
    for i in 0..x.len() {
        let (s, c) = (tf_sin(x[i]), tf_cos(x[i]));
        if s.to_bits() != sin[i].to_bits() || c.to_bits() != cos[i].to_bits() {
            bad.push((x[i], s, sin[i], c, cos[i]));
        }
        libm_differs += (x[i].sin().to_bits() != sin[i].to_bits() || x[i].cos().to_bits() != cos[i].to_bits()) as usize;
    }
    println!("{} of {} values differ from TensorFlow; the C library's sin/cos differ on {libm_differs}", bad.len(), x.len());
    assert!(bad.is_empty(), "first mismatches (x, ours sin, tf sin, ours cos, tf cos): {:?}", &bad[..bad.len().min(8)]);
    // The test can fail: the C library's functions are not TensorFlow's.
    assert!(libm_differs > 0);
}
