#!/usr/bin/env python3
"""make-tf-trig.py OUT: test vectors of TensorFlow's float32 tf.sin / tf.cos (CPU, a tensor of
4096 elements, so Eigen's 8-lane polynomial path), for tests/scene_trig.rs.

Run with the TF 2.12 environment of ../shared/bench/setup-tf-venv.sh:
    ~/.cache/tf212/bin/python scripts/make-tf-trig.py tests/golden/tf-trig.safetensors
    gzip -9 -n tests/golden/tf-trig.safetensors
The inputs: agent headings as WOMD has them (uniform in [-2pi, 2pi] plus the rotation into
the SDC frame, so up to about 4pi), values at and near multiples of pi/4, and a few large ones
(up to 1e6) that take Eigen's Payne-Hanek branch.
"""
import os
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402
from safetensors.numpy import save_file  # noqa: E402

rng = np.random.default_rng(20261222)
parts = [
    rng.uniform(-4 * np.pi, 4 * np.pi, 3072),
    np.repeat(np.arange(-16, 17) * (np.pi / 4), 16) * (1 + rng.uniform(-1e-6, 1e-6, 33 * 16)),
    rng.uniform(-1e6, 1e6, 4096 - 3072 - 33 * 16),
]
x = np.concatenate(parts).astype(np.float32)
assert x.size == 4096
save_file(
    {"x": x, "sin": tf.sin(x).numpy(), "cos": tf.cos(x).numpy()},
    sys.argv[1],
    metadata={"tensorflow": tf.__version__, "made_by": "scripts/make-tf-trig.py"},
)
print(f"wrote {sys.argv[1]}: {x.size} values, tensorflow {tf.__version__}")
