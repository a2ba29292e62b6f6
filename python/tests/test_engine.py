"""Engine.run against the golden cases (the authors' TensorFlow outputs), dtypes, batches, the
outputs' layout and the GIL."""

import threading
import time

import numpy as np
import pytest
import strajnet

from conftest import ABS_TOL, REL_TOL, case, case_inputs, errors, golden_logits


def engine_for(i):
    _, meta = case(i)
    return strajnet.Engine(preset=meta["preset"], seed=int(meta["weights_seed"]), backend="cpu")


@pytest.mark.parametrize("i", [1, 2, 3, 4, 5])
def test_golden_case(i):
    e = engine_for(i)
    assert e.preset == case(i)[1]["preset"]
    out = e.run(case_inputs(i))
    ours, ref = golden_logits(i, out["output.logits"])
    rel, mx = errors(ours, ref)
    print(f"case-{i}: rel L2 {rel:.2e}, max abs {mx:.2e}")
    assert rel < REL_TOL and mx < ABS_TOL, (rel, mx)


def test_outputs_layout_and_derived_tensors(engine1):
    out = engine1.run(case_inputs(1))
    assert set(out) == set(strajnet.OUTPUT_NAMES)
    logits = out["output.logits"]
    assert logits.shape == (1, 256, 256, 32) and logits.dtype == np.float32
    for name in ["output.observed_occupancy", "output.occluded_occupancy"]:
        assert out[name].shape == (1, 8, 256, 256) and out[name].dtype == np.float32
    assert out["output.flow"].shape == (1, 8, 256, 256, 2)
    # Channel 4k + c: waypoint k; sigmoid of c = 0 / 1, flow = c = 2, 3.
    lg = logits.astype(np.float64)
    obs = 1 / (1 + np.exp(-lg[..., 0::4].transpose(0, 3, 1, 2)))
    occ = 1 / (1 + np.exp(-lg[..., 1::4].transpose(0, 3, 1, 2)))
    np.testing.assert_allclose(out["output.observed_occupancy"], obs, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(out["output.occluded_occupancy"], occ, rtol=1e-5, atol=1e-7)
    flow = np.stack([logits[..., 2::4], logits[..., 3::4]], axis=-1).transpose(0, 3, 1, 2, 4)
    np.testing.assert_array_equal(out["output.flow"], flow)
    # The vectors moved into numpy: writeable arrays viewing the engine's buffers, not copies.
    for a in out.values():
        assert a.flags.writeable and a.flags.c_contiguous
        assert not a.flags.owndata and a.base is not None and a.base.size == a.size


def test_dtypes_are_read_as_the_cli_reads_them(engine1):
    """uint8 / bool / float32 occupancy and float16 / float32 floats give the same outputs
    (float16 values are exact in float32)."""
    stored = case_inputs(1)
    assert stored["input.ogm"].dtype == np.uint8 and stored["input.map_image"].dtype == np.float16
    base = engine1.run(stored)["output.logits"]
    converted = {
        "input.ogm": stored["input.ogm"].astype(bool),
        "input.map_image": stored["input.map_image"].astype(np.float32),
        "input.vec_flow": stored["input.vec_flow"].astype(np.float32),
        "input.actors": stored["input.actors"],
        "input.occl_actors": stored["input.occl_actors"],
    }
    np.testing.assert_array_equal(engine1.run(converted)["output.logits"], base)
    as_float = dict(stored, **{"input.ogm": stored["input.ogm"].astype(np.float32)})
    np.testing.assert_array_equal(engine1.run(as_float)["output.logits"], base)
    # Non-contiguous views and extra keys are fine.
    big = np.zeros((1, 256, 256, 11, 4), np.uint8)
    big[..., ::2] = stored["input.ogm"]
    view = dict(stored, **{"input.ogm": big[..., ::2], "truth.whatever": np.zeros(3), "scenario_id": "x"})
    assert not view["input.ogm"].flags.c_contiguous
    np.testing.assert_array_equal(engine1.run(view)["output.logits"], base)


def test_batch_is_the_leading_dimension():
    e = engine_for(5)  # seed 4, paper
    one = {k: v for k, v in case_inputs(5).items()}
    other = case_inputs(1)
    batch = {k: np.concatenate([one[k].astype(np.float32), other[k].astype(np.float32)]) for k in one}
    out = e.run(batch)
    assert out["output.logits"].shape[0] == 2
    ours, ref = golden_logits(5, out["output.logits"][:1])
    rel, mx = errors(ours, ref)
    assert rel < REL_TOL and mx < ABS_TOL, (rel, mx)
    alone = e.run(other)["output.logits"]
    rel, mx = errors(out["output.logits"][1:], alone)
    assert rel < REL_TOL and mx < ABS_TOL, (rel, mx)


def test_the_gil_is_released_while_the_engine_runs(engine1):
    inputs = case_inputs(2)
    done = threading.Event()
    result = {}

    def work():
        result["out"] = engine1.run(inputs)
        done.set()

    t = threading.Thread(target=work)
    ticks = 0
    start = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    elapsed = time.perf_counter() - start
    # With the GIL held for the whole forward pass (~0.5 s or more) this thread could not tick.
    assert elapsed > 0.2 and ticks > 50, (elapsed, ticks)
    assert result["out"]["output.logits"].shape == (1, 256, 256, 32)


def test_engine_properties_and_threads(engine1):
    assert engine1.grid == 256 and engine1.device.startswith("cpu")
    assert engine1.parameters == 13_277_788
    assert "seed 1" in engine1.weights
    assert "paper" in repr(engine1)
    ch = strajnet.Engine(preset="challenge", seed=2, backend="cpu")
    assert ch.grid == 512 and ch.parameters == 12_510_452
    # Two threads share one engine: calls are serialised, both succeed.
    inputs = case_inputs(2)
    outs = []
    threads = [threading.Thread(target=lambda: outs.append(engine1.run(inputs))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(outs) == 2
    np.testing.assert_array_equal(outs[0]["output.logits"], outs[1]["output.logits"])


def test_weights_from_files(tmp_path):
    """A safetensors weights file and a TF checkpoint load like the CLI loads them."""
    import os

    from conftest import GOLDEN

    ckpt = os.path.join(GOLDEN, "tf-checkpoint", "paper.tf.index")
    if not os.path.exists(ckpt):
        pytest.skip("no golden checkpoint")
    # The golden checkpoint's data shard is gzip-compressed in the repository: unpack it next to
    # a copy of the index.
    import gzip
    import shutil

    for name in ["paper.tf.index", "paper.tf.data-00000-of-00001.gz"]:
        src = os.path.join(GOLDEN, "tf-checkpoint", name)
        dst = tmp_path / name.removesuffix(".gz")
        if name.endswith(".gz"):
            with gzip.open(src) as f, open(dst, "wb") as g:
                shutil.copyfileobj(f, g)
        else:
            shutil.copy(src, dst)
    e = strajnet.Engine(weights=tmp_path / "paper.tf", backend="cpu")
    assert e.preset == "paper" and e.parameters == 13_277_788
    e2 = strajnet.Engine(weights=str(tmp_path / "paper.tf.index"), backend="cpu")
    assert e2.preset == "paper"
    # The checkpoint's pattern weights run (the values mean nothing; they must be finite).
    out = e2.run(case_inputs(2))
    assert np.isfinite(out["output.logits"]).all()
    with pytest.raises(ValueError, match="challenge"):
        strajnet.Engine(weights=tmp_path / "paper.tf", preset="challenge", backend="cpu")


def test_cpu_kernel_sets():
    """Every CPU kernel set the machine runs gives the golden logits; an unknown or unsupported
    set is a ValueError naming it."""
    c = case_inputs(2)
    base = strajnet.Engine(seed=1, backend="cpu", cpu_kernels="fallback")
    assert "gemm crate" in base.device
    ref = base.run(c)["output.logits"]
    for k in ("avx2", "avx512"):
        try:
            e = strajnet.Engine(seed=1, backend="cpu", cpu_kernels=k)
        except ValueError as err:
            assert k in str(err)
            continue
        got = e.run(c)["output.logits"]
        assert np.linalg.norm(got - ref) <= 1e-5 * np.linalg.norm(ref)
    with pytest.raises(ValueError, match="sse9"):
        strajnet.Engine(backend="cpu", cpu_kernels="sse9")
