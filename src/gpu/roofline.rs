//! A roofline: published peak rates of named devices and the lower-bound time of work with a
//! given FLOP count and memory traffic on them (`max(flops / peak, bytes / bandwidth)`).
//! The figures are vendors' data-sheet peaks for dense work (no sparsity), boost clocks.

/// One device's published peaks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DevicePeak {
    /// Short name for `--roofline` (`h100-sxm`, ...).
    pub key: &'static str,
    /// Full device name (`NVIDIA H100 SXM5 80GB`, ...).
    pub name: &'static str,
    /// f32 vector peak, TFLOP/s. (The f16 figures are the vector and the tensor-core peaks.)
    pub f32_tflops: f64,
    /// f16 vector peak, TFLOP/s.
    pub f16_tflops: f64,
    /// f16 tensor-core (matrix) peak, TFLOP/s.
    pub tensor_f16_tflops: f64,
    /// Memory bandwidth, GB/s.
    pub mem_gbps: f64,
}

/// The devices `strajnet graph --roofline` knows.
pub const DEVICES: [DevicePeak; 6] = [
    DevicePeak {
        key: "h100-sxm",
        name: "NVIDIA H100 SXM5 80GB",
        f32_tflops: 66.9,
        f16_tflops: 133.8,
        tensor_f16_tflops: 989.4,
        mem_gbps: 3350.0,
    },
    DevicePeak {
        key: "h100-pcie",
        name: "NVIDIA H100 PCIe 80GB",
        f32_tflops: 51.2,
        f16_tflops: 102.4,
        tensor_f16_tflops: 756.0,
        mem_gbps: 2000.0,
    },
    DevicePeak {
        key: "a100",
        name: "NVIDIA A100 SXM4 80GB",
        f32_tflops: 19.5,
        f16_tflops: 78.0,
        tensor_f16_tflops: 312.0,
        mem_gbps: 2039.0,
    },
    DevicePeak { key: "l4", name: "NVIDIA L4", f32_tflops: 30.3, f16_tflops: 30.3, tensor_f16_tflops: 121.0, mem_gbps: 300.0 },
    DevicePeak {
        key: "rtx4090",
        name: "NVIDIA GeForce RTX 4090",
        f32_tflops: 82.6,
        f16_tflops: 82.6,
        tensor_f16_tflops: 165.2,
        mem_gbps: 1008.0,
    },
    DevicePeak {
        key: "m2",
        name: "Apple M2 (10-core GPU)",
        f32_tflops: 3.6,
        f16_tflops: 3.6,
        tensor_f16_tflops: 3.6,
        mem_gbps: 100.0,
    },
];

/// The device with key `key` (case-insensitive; `-` and `_` alike).
pub fn device(key: &str) -> Option<DevicePeak> {
    let k = key.to_lowercase().replace('_', "-");
    DEVICES.iter().copied().find(|d| d.key == k)
}

/// Which compute peak bounds the arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Peak {
    /// The f32 vector peak.
    F32,
    /// The f16 vector peak.
    F16,
    /// The f16 tensor-core (matrix) peak.
    TensorF16,
}

impl DevicePeak {
    /// Peak `p` of this device, in TFLOP/s.
    pub fn tflops(&self, p: Peak) -> f64 {
        match p {
            Peak::F32 => self.f32_tflops,
            Peak::F16 => self.f16_tflops,
            Peak::TensorF16 => self.tensor_f16_tflops,
        }
    }
    /// Lower-bound seconds for `flops` and `bytes` moved.
    pub fn bound_s(&self, flops: u64, bytes: u64, p: Peak) -> f64 {
        (flops as f64 / (self.tflops(p) * 1e12)).max(bytes as f64 / (self.mem_gbps * 1e9))
    }
    /// Whether the work is memory-bound on this device.
    pub fn memory_bound(&self, flops: u64, bytes: u64, p: Peak) -> bool {
        bytes as f64 / (self.mem_gbps * 1e9) > flops as f64 / (self.tflops(p) * 1e12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds() {
        let h = device("H100_SXM").unwrap();
        // 67 GFLOP of f32 work is 1 ms of compute; 3.35 GB is 1 ms of traffic.
        assert!((h.bound_s(66_900_000_000, 0, Peak::F32) - 1e-3).abs() < 1e-9);
        assert!((h.bound_s(0, 3_350_000_000, Peak::F32) - 1e-3).abs() < 1e-9);
        assert!(h.memory_bound(1, 1 << 30, Peak::F32));
        assert_eq!(DEVICES.len(), 6);
    }
}
