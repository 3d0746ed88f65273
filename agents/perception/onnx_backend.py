"""The detector's networks on ONNX Runtime: export, a cache keyed by the weights, sessions.

The torch networks (BatchNorm folded, ``centernet.fuse_batchnorm`` / ``refine.fuse_refiner``)
are exported once per weights file with ``torch.onnx.export`` (TorchScript exporter, opset
``OPSET``; the dense network with a dynamic batch and image size, the refiner with a dynamic
window count) into ``cache_dir()``, named by the SHA-256 of the weights file, so a retrained
file gets new graphs and an unchanged one is exported once per machine (about 5 s).
``mavsim train-detector`` fills the cache for the weights it writes. Nothing is written inside
the package; where the cache is not writable the graphs are built in memory.

Session options (``session_options``): one intra-op thread and one inter-op thread per session,
sequential execution, every graph optimisation (``ORT_ENABLE_ALL``: constant folding, Conv +
ReLU fusion, layout transforms), no spinning of idle threads (mavsim's ``OMP_WAIT_POLICY=
PASSIVE`` for ONNX Runtime), the CPU execution provider. The detector runs a batch as one part
per worker thread, each part through the same session on its own Python thread
(``InferenceSession.run`` is thread-safe and releases the GIL): on two cores that is what
torch's one-chunk-per-thread does, and each output depends only on its own image or window
(a distributed worker with one thread gives the in-process boxes bit for bit).
"""

from __future__ import annotations

import hashlib
import io
import os
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from transport.atomic import write_bytes_atomic
from transport.cache import CACHE_ENV as CACHE_ENV  # the cache folder's variable, re-exported
from transport.cache import cache_root

OPSET = 17
EXPORT_VERSION = 1  # bump when the exported graphs change for the same weights
PARTS = ("dense", "refiner", "dense_int8", "refiner_int8")  # int8: ``quantize.py``


def cache_dir() -> Path:
    """Where exported graphs go: the ``onnx`` folder of ``transport.cache.cache_root()``
    (``$MAVSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/mavsim``, else ``~/.cache/mavsim``)."""
    return cache_root() / "onnx"


def weights_digest(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a weights file (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def graph_path(weights: str | os.PathLike[str], part: str) -> Path:
    """The cache file of one part (``dense`` or ``refiner``) of a weights file."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    digest = weights_digest(weights)[:24]
    version = f"v{EXPORT_VERSION}"
    if part.endswith("_int8"):
        import onnxruntime

        from agents.perception.quantize import INT8_VERSION

        # the quantiser's version too: another ONNX Runtime may calibrate differently
        version += f"-q{INT8_VERSION}-ort{onnxruntime.__version__}"
    return cache_dir() / f"{Path(weights).stem}-{digest}-{part}-opset{OPSET}-{version}.onnx"


def export_dense(model) -> bytes:
    """The BatchNorm-folded dense network (eval mode) as ONNX bytes: ``images`` (B, 3, H, W)
    float32 in [0, 1], H and W multiples of 8 -> ``maps`` (B, 5, H / 4, W / 4)."""
    import torch

    x = torch.rand(2, 3, 64, 96)
    return _export(
        model,
        (x,),
        ["images"],
        ["maps"],
        {"images": {0: "batch", 2: "height", 3: "width"}, "maps": {0: "batch", 2: "h4", 3: "w4"}},
    )


class _RefinerGraph:
    """The refiner with a blur input always (ignored by a refiner without ``blur_input``)."""

    def __new__(cls, refiner):
        from torch import nn

        class Wrapped(nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.refiner = refiner

            def forward(self, crops, blur):
                if self.refiner.blur_input:
                    return self.refiner(crops, blur)
                return self.refiner(crops) + 0.0 * blur.reshape(-1, 1)

        return Wrapped().eval()


def export_refiner(refiner) -> bytes:
    """The fused box refiner (eval mode) as ONNX bytes: ``crops`` (n, 3, R, C) float32 and
    ``blur`` (n,) float32 (``refine.blur_feature``) -> ``out`` (n, 5)."""
    import torch

    from agents.perception.refine import CROP_COLS, CROP_ROWS

    crops, blur = torch.rand(16, 3, CROP_ROWS, CROP_COLS), torch.zeros(16)
    return _export(
        _RefinerGraph(refiner),
        (crops, blur),
        ["crops", "blur"],
        ["out"],
        {"crops": {0: "n"}, "blur": {0: "n"}, "out": {0: "n"}},
    )


def _export(module, args, inputs, outputs, axes) -> bytes:
    import torch

    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notes
        torch.onnx.export(
            module,
            args,
            buf,
            dynamo=False,
            opset_version=OPSET,
            input_names=inputs,
            output_names=outputs,
            dynamic_axes=axes,
            do_constant_folding=True,
        )
    return buf.getvalue()


def cached_graph(weights: str | os.PathLike[str], part: str, build) -> bytes:
    """The graph of ``part`` of ``weights`` from the cache, else ``build()`` (bytes) written
    there (atomically: concurrent processes may export the same graph); in memory where the
    cache cannot be written."""
    path = graph_path(weights, part)
    try:
        return path.read_bytes()
    except OSError:
        pass
    data = build()
    try:
        write_bytes_atomic(path, data)
    except OSError:
        pass
    return data


def session_options():
    """The detector's ``onnxruntime.SessionOptions`` (module docstring)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    so.log_severity_level = 3
    return so


class OrtNet:
    """One exported network in an ONNX Runtime session: ``net(*arrays)`` -> first output."""

    def __init__(self, graph: bytes) -> None:
        import onnxruntime as ort

        self.graph = graph
        self.session = ort.InferenceSession(
            graph, session_options(), providers=["CPUExecutionProvider"]
        )
        self.inputs = [i.name for i in self.session.get_inputs()]

    def __call__(self, *arrays: np.ndarray) -> np.ndarray:
        feed = {
            name: np.ascontiguousarray(a, np.float32)
            for name, a in zip(self.inputs, arrays, strict=True)
        }
        return self.session.run(None, feed)[0]


@lru_cache(maxsize=8)
def _net(weights: str, part: str, mtime_ns: int, size: int) -> OrtNet:
    from agents.perception.centernet import fuse_batchnorm, load_weights
    from agents.perception.refine import fuse_refiner

    def build() -> bytes:
        model, refiner = load_weights(weights)
        if part == "dense":
            return export_dense(fuse_batchnorm(model))
        if refiner is None:
            raise ValueError(f"{weights}: no box refiner in this weights file")
        return export_refiner(fuse_refiner(refiner))

    if part.endswith("_int8"):
        return OrtNet(cached_graph(weights, part, lambda: _int8_graph(weights, part)))
    return OrtNet(cached_graph(weights, part, build))


def _int8_graph(weights: str, part: str) -> bytes:
    """The int8 graph of ``part`` (``dense_int8`` or ``refiner_int8``), calibrated as
    ``quantize`` says (the refiner on the windows of this file's own float32 detector)."""
    from agents.perception import quantize

    images, blur = quantize.calibration_frames()
    if part == "dense_int8":
        fp32 = load_net(weights, "dense")
        return quantize.quantize(
            fp32.graph, quantize.dense_feeds(images), quantize.KEEP_FP32["dense"]
        )
    from agents.perception.centernet import TinyCenterNetDetector

    det = TinyCenterNetDetector(weights, precision="fp32", backend="onnx", refine=True)
    feeds = quantize.refiner_feeds(det, images, blur)
    return quantize.quantize(
        load_net(weights, "refiner").graph, feeds, quantize.KEEP_FP32["refiner"]
    )


def load_net(weights: str | os.PathLike[str], part: str) -> OrtNet:
    """The session of ``part`` of ``weights`` (one per file and part in a process: sessions
    are thread-safe and shared)."""
    p = Path(weights).resolve()
    st = p.stat()
    return _net(str(p), part, st.st_mtime_ns, st.st_size)
