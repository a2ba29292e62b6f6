"""Shared fixtures of the Python tests: the repository's golden files, read here with a small
reader of our own (gzip + the safetensors layout), independent of the package under test."""

from __future__ import annotations

import functools
import gzip
import json
import os
import struct
import zlib

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN = os.path.join(REPO, "tests", "golden")
SCENES = os.path.join(GOLDEN, "scenes")
RECORDS = os.path.join(SCENES, "womd-synth.tfrecord.gz")
IDS = ["0248922f6360c618", "3d63edc20a45a9d5", "17947e2ff5815a06"]

# The project's tolerance on the logits (tests/common/mod.rs).
REL_TOL = 1e-5
ABS_TOL = 1e-3

_DTYPES = {
    "F64": np.float64, "F32": np.float32, "F16": np.float16, "I64": np.int64, "I32": np.int32,
    "I16": np.int16, "I8": np.int8, "U8": np.uint8, "BOOL": np.bool_, "U16": np.uint16,
    "U32": np.uint32, "U64": np.uint64,
}


def read_safetensors(path: str):
    """(tensors, metadata) of a plain or gzip-compressed safetensors file."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:2] == b"\x1f\x8b":
        raw = gzip.decompress(raw)
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {}) or {}
    base = 8 + n
    tensors = {}
    for name, t in header.items():
        a, b = t["data_offsets"]
        tensors[name] = np.frombuffer(raw[base + a : base + b], dtype=_DTYPES[t["dtype"]]).reshape(t["shape"])
    return tensors, meta


@functools.lru_cache(maxsize=None)
def golden(rel: str):
    return read_safetensors(os.path.join(GOLDEN, rel))


def case(i: int):
    """Golden case i: (file tensors, metadata)."""
    return golden(f"case-{i}.safetensors.gz")


def case_inputs(i: int):
    t, _ = case(i)
    return {k: v for k, v in t.items() if k.startswith("input.")}


def golden_logits(i: int, logits: np.ndarray):
    """(ours, golden) logits of case i, ours cropped to the stored window where the file holds a crop."""
    t, meta = case(i)
    if "output.logits" in t:
        return logits, t["output.logits"]
    c = json.loads(meta["crop"])
    y0, x0, h, w = c["y0"], c["x0"], c["h"], c["w"]
    return logits[:, y0 : y0 + h, x0 : x0 + w, :], t["output.logits.crop"]


def errors(ours: np.ndarray, ref: np.ndarray):
    """Relative L2 and max abs error (in f64), as strajnet compare reports them."""
    d = ours.astype(np.float64) - ref.astype(np.float64)
    norm = np.sqrt(np.sum(ref.astype(np.float64) ** 2))
    rel = np.sqrt(np.sum(d**2)) / max(norm, 1e-30)
    return float(rel), float(np.max(np.abs(d)))


def decode_proto(buf: bytes):
    """A protocol buffer message as {field number: [values]} (varints as ints, length-delimited
    fields as bytes); enough for the submission protos."""
    out, i = {}, 0

    def varint(i):
        v, shift = 0, 0
        while True:
            b = buf[i]
            i += 1
            v |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                return v, i

    while i < len(buf):
        key, i = varint(i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            v, i = varint(i)
        elif wire == 2:
            n, i = varint(i)
            v, i = buf[i : i + n], i + n
        else:
            raise ValueError(f"wire type {wire} not expected in a submission")
        out.setdefault(field, []).append(v)
    return out


def unpack_submission(raw: bytes):
    """A ChallengeSubmission shard: (header fields, {scenario id: (obs uint8 [8,256,256],
    occ uint8 [8,256,256], flow int8 [8,256,256,2])})."""
    m = decode_proto(raw)
    header = {
        "account_name": m[1][0].decode(),
        "unique_method_name": m[2][0].decode(),
        "authors": [a.decode() for a in m.get(3, [])],
        "affiliation": m.get(4, [b""])[0].decode(),
        "description": m.get(5, [b""])[0].decode(),
        "method_link": m.get(6, [b""])[0].decode(),
        "num_model_parameters": m[12][0].decode(),
        "flags": (m[8][0], m[9][0], m[10][0]),
    }
    scenes = {}
    for sp in m.get(7, []):
        s = decode_proto(sp)
        obs, occ, flow = [], [], []
        for wp in s[2]:
            w = decode_proto(wp)
            obs.append(np.frombuffer(zlib.decompress(w[1][0]), np.uint8).reshape(256, 256))
            occ.append(np.frombuffer(zlib.decompress(w[2][0]), np.uint8).reshape(256, 256))
            flow.append(np.frombuffer(zlib.decompress(w[3][0]), np.int8).reshape(256, 256, 2))
        scenes[s[1][0].decode()] = (np.stack(obs), np.stack(occ), np.stack(flow))
    return header, scenes


@pytest.fixture(scope="session")
def scenes():
    """The three golden records through read_scenes (paper preset)."""
    import strajnet

    return list(strajnet.read_scenes(RECORDS))


@pytest.fixture(scope="session")
def engine1():
    """The deterministic weights of seed 1 (golden cases 1 and 2), CPU."""
    import strajnet

    return strajnet.Engine(seed=1, backend="cpu")
