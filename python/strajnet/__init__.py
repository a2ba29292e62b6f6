"""strajnet: STrajNet occupancy-flow inference, Waymo Open Motion scenes and Waymo's official
occupancy-flow metrics, with numpy in and out and no TensorFlow.

Dict keys are the tensor names of strajnet's safetensors files, so a file and a dict are
interchangeable (``strajnet.load`` reads a file as a dict, ``strajnet.save`` writes one)::

    import strajnet
    engine = strajnet.Engine()                        # deterministic weights; or weights="model.safetensors"
    for scene in strajnet.read_scenes("validation_tfexample.tfrecord-00000-of-00150"):
        out = engine.run(scene)                       # output.logits, output.observed_occupancy, ...
        print(scene["scenario_id"], strajnet.metrics(out, scene)["vehicles_observed_auc"])

Errors are Python exceptions: ``ValueError`` naming the tensor (missing, wrong dtype, shape or
values) or the option, ``OSError`` (``FileNotFoundError``, ...) for files that cannot be read or
are not what they claim to be, ``RuntimeError`` for a GPU failure or an internal error. The
heavy calls (``Engine.run``, ``metrics``, ``Aggregate.add``, scene building) release the GIL.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

# Mesa's Vulkan device-select layer probes for a Wayland display when adapters are listed and
# libwayland then prints an XDG_RUNTIME_DIR error on headless machines; the layer only reorders
# devices, which the engine ranks itself (the command-line tool does the same).
os.environ.setdefault("NODEVICE_SELECT", "1")

from . import _strajnet as _native  # noqa: E402

__version__: str = _native.__version__

__all__ = [
    "Engine",
    "frame_inputs",
    "read_frames",
    "Georef",
    "read_scenes",
    "waypoint_grids",
    "count_records",
    "metrics",
    "Aggregate",
    "SubmissionWriter",
    "write_submission",
    "pack_submission",
    "load",
    "save",
    "INPUT_NAMES",
    "TRUTH_NAMES",
    "OUTPUT_NAMES",
    "METRIC_NAMES",
    "FRAME_KEYS",
]

PathLike = Union[str, "os.PathLike[str]"]
Paths = Union[PathLike, Iterable[PathLike]]
Arrays = Mapping[str, Any]

#: The model inputs ``Engine.run`` reads (other keys of its dict are ignored).
INPUT_NAMES: Tuple[str, ...] = tuple(_native.INPUT_NAMES)
#: The vehicle ground truth ``metrics`` reads.
TRUTH_NAMES: Tuple[str, ...] = (
    "truth.observed_occupancy",
    "truth.occluded_occupancy",
    "truth.flow_origin_occupancy",
    "truth.flow",
)
#: What ``Engine.run`` returns.
OUTPUT_NAMES: Tuple[str, ...] = ("output.logits", "output.observed_occupancy", "output.occluded_occupancy", "output.flow")
#: The seven metrics, in the order of Waymo's ``OccupancyFlowMetrics`` proto.
METRIC_NAMES: Tuple[str, ...] = (
    "vehicles_observed_auc",
    "vehicles_occluded_auc",
    "vehicles_observed_iou",
    "vehicles_occluded_iou",
    "vehicles_flow_epe",
    "vehicles_flow_warped_occupancy_auc",
    "vehicles_flow_warped_occupancy_iou",
)


def _path(p: PathLike) -> str:
    return os.fsdecode(os.fspath(p))


def _paths(p: Paths) -> List[str]:
    if isinstance(p, (str, bytes, os.PathLike)):
        return [_path(p)]
    paths = [_path(x) for x in p]
    if not paths:
        raise ValueError("no TFRecord files given")
    return paths


def _shard(shard: Optional[Tuple[int, int]]) -> Optional[Tuple[int, int]]:
    if shard is None:
        return None
    k, n = shard
    if not (0 <= k < n):
        raise ValueError(f"shard {shard!r}: need (K, N) with 0 <= K < N")
    return (int(k), int(n))


def _limit(limit: Optional[int]) -> Optional[int]:
    if limit is not None and limit < 0:
        raise ValueError(f"limit {limit!r} is negative")
    return limit


def _mapping(d: Any, what: str) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise TypeError(f"{what} must be a dict of numpy arrays keyed by tensor name, not {type(d).__name__}")
    return d


class Engine:
    """The STrajNet model, loaded once, for many forward passes.

    Args:
        weights: a safetensors file (``.safetensors`` or ``.safetensors.gz``, F32/F16/BF16), a
            TensorFlow checkpoint of the authors' ``train.py`` (its prefix or ``.index`` file), or
            None for the deterministic weights of ``seed`` (a pipeline test: the scores mean
            nothing).
        preset: ``"paper"`` (256-cell input grid) or ``"challenge"`` (512); overrides the
            weights file's ``strajnet.preset`` metadata. Default: the file's, else paper.
        seed: seed of the deterministic weights (used only without ``weights``).
        backend: ``"cpu"``, ``"gpu"`` (a software adapter only where no hardware one exists) or
            ``"auto"`` (a hardware GPU if there is one, else the CPU).
        precision: ``"f32"``. (The f16 GPU mode is not available in this build: anything else
            raises ``ValueError``.)
        cpu_kernels: the CPU path's kernel set: ``"auto"`` (the best this CPU runs),
            ``"avx512"`` or ``"avx2"`` (the engine's own kernels on that instruction set;
            ``ValueError`` where the CPU lacks it) or ``"fallback"`` (the ``gemm`` crate).

    Calls from several threads are serialised; the GIL is released while the model runs.
    """

    def __init__(
        self,
        weights: Optional[PathLike] = None,
        preset: Optional[str] = None,
        seed: int = 1,
        backend: str = "auto",
        precision: str = "f32",
        cpu_kernels: str = "auto",
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, not {seed!r}")
        self._native = _native.Engine(
            None if weights is None else _path(weights), preset, int(seed), (backend, precision, cpu_kernels)
        )

    def run(self, inputs: Arrays) -> Dict[str, np.ndarray]:
        """One forward pass.

        Args:
            inputs: ``input.ogm`` ``[B,G,G,11,2]`` (uint8, bool or float32; channel 0 is read),
                ``input.map_image`` ``[B,256,256,3]``, ``input.vec_flow`` ``[B,G,G,2]``,
                ``input.actors`` ``[B,48,11,8]``, ``input.occl_actors`` ``[B,16,11,8]``
                (float32 or float16). B is the batch, G the preset's grid. Other keys (a scene's
                ``truth.*``, ``scenario_id``) are ignored, so a ``read_scenes`` dict is an input.

        Returns:
            ``output.logits`` float32 ``[B,256,256,32]`` (channel ``4k + c``: waypoint k, c = 0
            observed occupancy logit, 1 occluded, 2/3 flow dx/dy in cells),
            ``output.observed_occupancy`` and ``output.occluded_occupancy`` (sigmoid, float32
            ``[B,8,256,256]``) and ``output.flow`` (float32 ``[B,8,256,256,2]``).

        Raises:
            ValueError: a missing tensor, a wrong dtype or shape, a non-finite value, a grid
                that does not fit the preset (the message names the tensor).
        """
        return self._native.run(_mapping(inputs, "inputs"))

    @property
    def preset(self) -> str:
        """``"paper"`` or ``"challenge"``."""
        return self._native.preset

    @property
    def grid(self) -> int:
        """The input grid side G (256 for paper, 512 for challenge)."""
        return self._native.grid

    @property
    def device(self) -> str:
        """``"cpu"`` or a description of the GPU adapter."""
        return self._native.device

    @property
    def weights(self) -> str:
        """Where the weights came from."""
        return self._native.weights

    @property
    def parameters(self) -> int:
        """Trainable parameters of the loaded weights."""
        return self._native.parameters

    def __repr__(self) -> str:
        return repr(self._native)


#: The keys of a frame dict and the dtype each is read in (``frame_inputs``, ``Georef``);
#: ``agents/z``, ``agents/height`` and ``agents/id`` are optional. N agents, M map points, L lights.
FRAME_KEYS: Dict[str, Any] = {
    "agents/type": np.int64,  # [N] WOMD object type: 0 unset, 1 vehicle, 2 pedestrian, 3 cyclist, 4 other
    "agents/x": np.float64,  # [N,11] world x, metres; 10 past states and the current one, oldest first
    "agents/y": np.float64,  # [N,11]
    "agents/heading": np.float32,  # [N,11] radians, world frame
    "agents/length": np.float32,  # [N,11] metres
    "agents/width": np.float32,  # [N,11] metres
    "agents/vx": np.float32,  # [N,11] m/s, world frame
    "agents/vy": np.float32,  # [N,11]
    "agents/valid": np.bool_,  # [N,11] bool or 0/1 ints
    "agents/z": np.float64,  # [N,11] optional
    "agents/height": np.float32,  # [N,11] optional
    "agents/id": np.int64,  # [N] optional
    "map/xyz": np.float64,  # [M,3] road-graph points, polylines one after another
    "map/type": np.int64,  # [M] WOMD road-graph type (0..20)
    "map/id": np.int64,  # [M] the polyline a point belongs to
    "lights/x": np.float64,  # [L] traffic lights of the current step: stop point
    "lights/y": np.float64,  # [L]
    "lights/state": np.int64,  # [L] WOMD signal state (0..8)
}
_FRAME_OPTIONAL = ("agents/z", "agents/height", "agents/id")


def _frame(frame: Any) -> Dict[str, Any]:
    """A frame dict with every array in the dtype the native module reads (no copy where it
    already is), its keys checked; ``ValueError``s name the key."""
    d = _mapping(frame, "frame")
    out: Dict[str, Any] = {}
    for key, dtype in FRAME_KEYS.items():
        if key not in d:
            if key in _FRAME_OPTIONAL:
                continue
            raise ValueError(f"frame `{key}`: missing")
        try:
            a = np.asarray(d[key])
        except Exception as e:  # noqa: BLE001 - any failure to make an array names the key
            raise ValueError(f"frame `{key}`: is not an array ({e})") from None
        if dtype is np.bool_:
            if a.dtype.kind in "iu" and a.size and not np.isin(a, (0, 1)).all():
                raise ValueError(f"frame `{key}`: integer validity must be 0 or 1")
            ok = a.dtype.kind in "biu"
        elif dtype is np.int64:
            ok = a.dtype.kind in "iu"
        else:
            ok = a.dtype.kind in "fiu"
        if not ok or a.dtype.kind == "u" and a.dtype.itemsize == 8 and a.size and a.max() > np.iinfo(np.int64).max:
            raise ValueError(f"frame `{key}`: dtype {a.dtype} cannot be read as {np.dtype(dtype).name}")
        out[key] = np.ascontiguousarray(a, dtype=dtype)
    ego = d.get("ego")
    if ego is None:
        raise ValueError("frame `ego`: missing")
    if isinstance(ego, bool) or not isinstance(ego, (int, np.integer)) or ego < 0:
        raise ValueError(f"frame `ego`: must be a non-negative integer (an index into the agents), not {ego!r}")
    out["ego"] = int(ego)
    if "scenario_id" in d:
        out["scenario_id"] = str(d["scenario_id"])
    return out


def frame_inputs(frame: Arrays, preset: str = "paper") -> Dict[str, np.ndarray]:
    """The model inputs of a frame: the scene as a driving stack has it at one instant.

    Args:
        frame: a dict of numpy arrays with the keys of ``FRAME_KEYS``: ``agents/type`` int
            ``[N]``; ``agents/x``, ``agents/y``, ``agents/heading``, ``agents/length``,
            ``agents/width``, ``agents/vx``, ``agents/vy`` float ``[N,11]`` (10 past states and the
            current one, 10 Hz, oldest first, world frame); ``agents/valid`` bool or 0/1 int
            ``[N,11]``; ``ego`` an int (the self-driving car's index into the agents, valid at
            the current step); ``map/xyz`` float ``[M,3]``, ``map/type`` and ``map/id`` int ``[M]``
            (road-graph points, a polyline's points consecutive and in order); ``lights/x``,
            ``lights/y`` float ``[L]`` and ``lights/state`` int ``[L]`` (the current step's
            traffic lights). Optional: ``agents/z``, ``agents/height`` ``[N,11]``, ``agents/id``
            ``[N]``. Any number of agents, no padding; the values of invalid states are ignored.
        preset: ``"paper"`` (256-cell input grid) or ``"challenge"`` (512).

    Returns:
        ``input.ogm`` uint8 ``[1,G,G,11,2]``, ``input.map_image``, ``input.vec_flow``,
        ``input.actors``, ``input.occl_actors`` (float32): an ``Engine.run`` input, bit for bit
        what ``read_scenes`` gives for the record the frame came from.

    Raises:
        ValueError: naming the key: a missing or ragged array, NaN in a valid state, a type or
            state code out of range, an ego that is not valid at the current step.
    """
    return _native.frame_inputs(_frame(frame), preset)


def read_frames(path_or_paths: Paths, *, replay: bool = False) -> Iterator[Dict[str, Any]]:
    """Stream Waymo Open Motion records (``tf.Example`` or ``Scenario``, plain or gzip) as frame
    dicts: the current step and history only (the keys of ``FRAME_KEYS``, plus ``scenario_id``
    and ``step``, the recording step the frame is at). Agent rows keep the record's order
    without its padding rows; the map is the valid road-graph samples.

    With ``replay``, each record gives one frame per step that has 10 past steps (81 for a
    91-step record), each built from the states up to that step only, as a stack would have
    seen them (the map and the lights stay the recorded current step's). A frame whose ego is
    not valid at its step fails ``frame_inputs``.
    """
    return _native.read_frames(_paths(path_or_paths), bool(replay))


class Georef:
    """The grids of one frame in its world frame: world ``(x, y)`` to fractional cells and back,
    and the model's predictions at world points.

    The grids are in the ego's frame at the current step (the ego heading up the image, towards
    row 0; 3.2 cells per metre); cells are ``(row, col)`` with their centres at integers. The
    ``"output"`` grid is the 256-cell grid of the logits (ego at row 192, column 128), the
    ``"input"`` grid the preset's (challenge: 512 cells, ego at row 320, column 256). All in
    float64: world → cell → world returns a point to within nanometres.
    """

    def __init__(self, frame: Arrays, preset: str = "paper") -> None:
        self._native = _native.Georef(_frame(frame), preset)

    def world_to_cell(self, xy: Any, grid: str = "output") -> np.ndarray:
        """``[K,2]`` world points (x, y) to ``[K,2]`` fractional cells (row, col)."""
        return self._native.world_to_cell(np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2), grid)

    def cell_to_world(self, rc: Any, grid: str = "output") -> np.ndarray:
        """``[K,2]`` fractional cells (row, col) to ``[K,2]`` world points (x, y)."""
        return self._native.cell_to_world(np.ascontiguousarray(rc, dtype=np.float64).reshape(-1, 2), grid)

    def occupancy_at(self, outputs: Arrays, waypoint: int, xy: Any, item: int = 0) -> Dict[str, np.ndarray]:
        """The predicted vehicle occupancy of ``waypoint`` (0..7, ``waypoint + 1`` seconds
        ahead) at ``[K,2]`` world points: ``{"observed": [K], "occluded": [K]}`` probabilities
        (float32), bilinear between cell centres in the output grid, 0 outside it. ``outputs``
        as ``Engine.run`` returns them (its ``output.logits``); ``item``: the batch item."""
        points = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        return self._native.occupancy_at(_mapping(outputs, "outputs"), int(waypoint), points, int(item))

    def flow_at(self, outputs: Arrays, waypoint: int, xy: Any, item: int = 0) -> np.ndarray:
        """The predicted backward flow of ``waypoint`` at ``[K,2]`` world points as ``[K,2]``
        world-frame displacements in metres (where what is there came from, one second
        earlier), bilinear in the output grid, 0 outside it."""
        points = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        return self._native.flow_at(_mapping(outputs, "outputs"), int(waypoint), points, int(item))

    def __repr__(self) -> str:
        return "strajnet.Georef(...)"


def read_scenes(
    path_or_paths: Paths,
    preset: str = "paper",
    *,
    shard: Optional[Tuple[int, int]] = None,
    limit: Optional[int] = None,
) -> Iterator[Dict[str, Any]]:
    """Stream Waymo Open Motion TFRecords (``tf.Example`` or ``Scenario`` records, plain or gzip)
    as scene dicts.

    Each record becomes one dict (batch of one, the layout of a ``strajnet scene`` file):
    ``scenario_id`` (str); the model inputs ``input.ogm`` uint8 ``[1,G,G,11,2]``,
    ``input.map_image``, ``input.vec_flow``, ``input.actors``, ``input.occl_actors`` (float32);
    ``scene.map_rgb`` uint8 ``[1,256,256,3]``; and the vehicle truth on the 256 grid,
    ``truth.observed_occupancy``, ``truth.occluded_occupancy``, ``truth.flow_origin_occupancy``
    (uint8 0/1 ``[1,8,256,256]``) and ``truth.flow`` (float32 ``[1,8,256,256,2]``). A dict is
    both an ``Engine.run`` input and a ``metrics`` truth.

    Args:
        path_or_paths: one TFRecord file or several, read in order.
        preset: ``"paper"`` (G = 256) or ``"challenge"`` (G = 512).
        shard: ``(K, N)``: only records K, K+N, K+2N, ... counted across all files (the others
            are read and checked, not built), as ``strajnet eval --shard K/N``.
        limit: only the first ``limit`` records (counted across all files, before ``shard``).

    A background thread reads and builds a few records ahead, in parallel. A bad record (CRC,
    truncation: ``OSError``; a missing or malformed feature: ``ValueError``) raises when the
    iteration reaches it, after the records before it.
    """
    return _native.read_scenes(_paths(path_or_paths), preset, _shard(shard), _limit(limit))


def waypoint_grids(
    path_or_paths: Paths,
    agent_type: str = "vehicles",
    *,
    shard: Optional[Tuple[int, int]] = None,
    limit: Optional[int] = None,
) -> Iterator[Dict[str, Any]]:
    """Stream only the ground-truth waypoint grids of TFRecords, for users who bring their own
    model: what Waymo's ``occupancy_flow_grids.create_ground_truth_waypoint_grids`` gives for the
    challenge's 256-cell config, cell for cell, without building model inputs.

    Each record becomes ``{"scenario_id": str, "truth.observed_occupancy",
    "truth.occluded_occupancy", "truth.flow_origin_occupancy": uint8 [1,8,256,256],
    "truth.flow": float32 [1,8,256,256,2]}`` for ``agent_type`` (``"vehicles"``,
    ``"pedestrians"`` or ``"cyclists"``; the official metrics score vehicles). ``shard`` and
    ``limit`` as in ``read_scenes``.
    """
    return _native.waypoint_grids(_paths(path_or_paths), agent_type, _shard(shard), _limit(limit))


def count_records(path_or_paths: Paths) -> int:
    """The number of records of TFRecord files (every framing checksum is checked)."""
    return _native.count_records(_paths(path_or_paths))


def metrics(pred: Arrays, truth: Arrays) -> Dict[str, Any]:
    """Waymo's seven occupancy-flow metrics (vehicles), as ``strajnet metrics --json`` prints them.

    Args:
        pred: ``output.observed_occupancy``, ``output.occluded_occupancy`` (probabilities,
            ``[B,8,256,256]``) and ``output.flow`` (``[B,8,256,256,2]``, backward flow in cells),
            as ``Engine.run`` returns them; or ``output.logits`` ``[B,256,256,32]`` alone.
        truth: ``truth.observed_occupancy``, ``truth.occluded_occupancy``,
            ``truth.flow_origin_occupancy`` (0/1, uint8, bool or float32, ``[B,8,256,256]``) and
            ``truth.flow`` (``[B,8,256,256,2]``), as ``read_scenes`` yields them.

    Returns:
        The seven metrics keyed by Waymo's names (``vehicles_observed_auc``, ...; floats), the
        three ``num_waypoints_with_*`` counts, ``scenes`` and ``per_waypoint`` (a list of 8 per
        metric without the ``vehicles_`` prefix, None where no scene counted). Each scene is
        scored as Waymo's ``compute_occupancy_flow_metrics`` scores it; with B > 1 the values are
        the means over scenes (per waypoint: over the scenes where it counts).
    """
    return json.loads(_native.metrics_json(_mapping(pred, "pred"), _mapping(truth, "truth")))


class Aggregate:
    """Metric sums over any number of scenes, kept exactly (fixed point, 2^-64 units), so that
    adding scenes in any order and merging parts in any grouping give the same digits: the sums
    of ``strajnet eval --shard`` / ``--merge``. Picklable (its state is its JSON).
    """

    def __init__(self) -> None:
        self._native = _native.Aggregate()

    def add(self, pred: Arrays, truth: Arrays) -> "Aggregate":
        """Score every scene of a batch (arguments as for ``metrics``) and add them. Returns self."""
        self._native.add(_mapping(pred, "pred"), _mapping(truth, "truth"))
        return self

    def merge(self, other: "Aggregate") -> "Aggregate":
        """Add another aggregate's sums. Returns self."""
        if not isinstance(other, Aggregate):
            raise TypeError(f"can only merge an Aggregate, not {type(other).__name__}")
        self._native.merge(other._native)
        return self

    @property
    def scenes(self) -> int:
        """Scenes added."""
        return self._native.scenes

    def summary(self) -> Dict[str, Any]:
        """The means, as ``metrics`` returns them (and ``strajnet eval --json`` prints them)."""
        return json.loads(self._native.summary_json())

    def to_json(self) -> str:
        """The exact sums as JSON (the ``aggregate`` object of an ``eval --shard`` part file)."""
        return self._native.to_json()

    @classmethod
    def from_json(cls, text: str) -> "Aggregate":
        """Sums from ``to_json``'s text, or from a whole ``strajnet eval --shard`` part file."""
        agg = cls.__new__(cls)
        agg._native = _native.Aggregate.from_json(text)
        return agg

    def __reduce__(self):
        return (Aggregate.from_json, (self.to_json(),))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Aggregate) and self._native == other._native

    def __repr__(self) -> str:
        return f"strajnet.Aggregate(scenes={self.scenes})"


class SubmissionWriter:
    """One Waymo occupancy-flow challenge submission shard,
    ``DIRECTORY/occupancy_flow_submission.binproto-KKKKK-of-00150``, packed as ``strajnet submit``
    packs it (uint8 ``round(p*255)`` occupancies, int8 ``clip(round(flow))``, zlib), a batch at a
    time. ``num_model_parameters`` (e.g. ``"13.3M"``) is required by the server; without it the
    count of ``preset`` is used. Use as a context manager, or call ``finish()``.
    """

    def __init__(
        self,
        directory: PathLike,
        *,
        account_name: str,
        method_name: str,
        shard: int = 0,
        authors: Sequence[str] = (),
        affiliation: str = "",
        description: str = "",
        method_link: str = "",
        num_model_parameters: Optional[str] = None,
        preset: Optional[str] = None,
    ) -> None:
        if shard < 0:
            raise ValueError(f"shard {shard} is out of range (0..150)")
        self._native = _native.SubmissionWriter(
            _path(directory),
            account_name=account_name,
            method_name=method_name,
            shard=int(shard),
            authors=list(authors),
            affiliation=affiliation,
            description=description,
            method_link=method_link,
            num_model_parameters=num_model_parameters,
            preset=preset,
        )

    def add(self, scenario_ids: Union[str, Sequence[str]], pred: Arrays) -> None:
        """Pack the scenes of ``pred`` (as ``metrics`` takes it), in batch order, under
        ``scenario_ids`` (one per scene)."""
        ids = [scenario_ids] if isinstance(scenario_ids, str) else list(scenario_ids)
        self._native.add(ids, _mapping(pred, "pred"))

    def __len__(self) -> int:
        return len(self._native)

    def finish(self) -> str:
        """Complete the shard and move it into place; returns its path."""
        self._path = self._native.finish()
        return self._path

    def __enter__(self) -> "SubmissionWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None and getattr(self, "_path", None) is None:
            self.finish()


def write_submission(
    pred: Arrays,
    scenario_ids: Union[str, Sequence[str]],
    directory: PathLike,
    *,
    account_name: str,
    method_name: str,
    shard: int = 0,
    authors: Sequence[str] = (),
    affiliation: str = "",
    description: str = "",
    method_link: str = "",
    num_model_parameters: Optional[str] = None,
    preset: Optional[str] = None,
) -> str:
    """Write one submission shard from one batch of predictions, as ``strajnet submit`` does
    (see ``SubmissionWriter``); returns the shard's path."""
    with SubmissionWriter(
        directory,
        account_name=account_name,
        method_name=method_name,
        shard=shard,
        authors=authors,
        affiliation=affiliation,
        description=description,
        method_link=method_link,
        num_model_parameters=num_model_parameters,
        preset=preset,
    ) as w:
        w.add(scenario_ids, pred)
        return w.finish()


def pack_submission(directory: PathLike, output: PathLike) -> List[str]:
    """Pack a directory's shards into the gzip-compressed tar the challenge server accepts, as
    ``strajnet submit --pack`` does; returns the packed file names."""
    return _native.pack_submission(_path(directory), _path(output))


def load(path: PathLike, *, with_metadata: bool = False):
    """A safetensors file (plain or gzip) as a dict of numpy arrays in their stored dtypes; with
    ``with_metadata``, ``(tensors, metadata)`` (e.g. a scene file's ``scenario_ids``, a JSON list)."""
    tensors, meta = _native.load(_path(path))
    return (tensors, meta) if with_metadata else tensors


def save(path: PathLike, tensors: Arrays, metadata: Optional[Mapping[str, str]] = None) -> None:
    """Write the numpy arrays of a dict as a safetensors file (gzip-compressed when the name ends
    in ``.gz``). Values that are not arrays (a scene's ``scenario_id``) are not tensors and are
    left out."""
    items = [(k, v) for k, v in _mapping(tensors, "tensors").items() if isinstance(v, np.ndarray)]
    _native.save(_path(path), [k for k, _ in items], [v for _, v in items], None if metadata is None else dict(metadata))
