"""A tiny CenterNet-style pedestrian detector in torch: heatmap + box size + offset at stride 4."""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.perception.blur import estimate_blur_px
from agents.perception.detector import Detections, Detector, nms_xyxy
from agents.perception.layers import conv_bn_relu, fold_batchnorm, one_intra_op_thread
from agents.perception.refine import (
    REFINE_PASSES,
    BoxRefiner,
    candidate_threshold,
    fuse_refiner,
    refine_cascade,
)
from mavsim.sensors.camera import blur_kernel_px

STRIDE = 4
DEFAULT_WIDTHS = (12, 24, 48)
TOP_K = 128  # candidate cells per image (before NMS)
PEAK_WINDOW = 1  # heatmap peak picking window in cells (1: none, box NMS only)
# NMS IoU among the candidates that go to the refiner (the final NMS, after refining, is the
# detector's ``nms_iou``). A box overlapping a higher-scored one by IoU 0.5-0.8 often belongs
# to the pedestrian next to it, and refined it finds that pedestrian; suppressed before
# refining it never gets the chance. Validation seeds 100-111, clear, AP50 within 60 m:
# 0.856 at 0.5, 0.860 at 0.65, 0.865 at 0.8 (0.865 at 0.9); 5.5 -> 7.0 refined crops a frame.
CANDIDATE_NMS_IOU = 0.8
MAX_REFINE_PASSES = 4  # more passes than this are refused (a third already gave less than two)
OPERATING_THRESHOLD = 0.5  # chosen for F1 within 60 m on validation seeds 100-111 (not 0-11)
FUSIONS = ("concat", "add")
WEIGHTS_PATH = Path(__file__).resolve().parent / "weights" / "tiny_centernet.pt"
# the "fast" preset (`mavsim train-detector --preset fast`): a smaller network, no refiner
FAST_WEIGHTS_PATH = WEIGHTS_PATH.with_name("tiny_centernet_fast.pt")


class TinyCenterNet(nn.Module):
    """Two-scale backbone (strides 4 and 8), fused at stride 4, one 5-channel head.

    With ``context > 0`` a third, cheap stage at stride 16 (``context`` channels) widens the
    receptive field for near, tall pedestrians; it is upsampled and added into the stride-8
    features before the fusion.

    Output channels: 0 heatmap logit, 1-2 log box width/height (in stride cells), 3-4 centre
    offset within the cell. Input: float images in [0, 1], (B, 3, H, W), H and W multiples of 8.
    """

    def __init__(
        self,
        widths: tuple[int, int, int] = DEFAULT_WIDTHS,
        context: int = 0,
        fusion: str = "concat",
        inner: tuple[int, int, int, int] | None = None,
    ) -> None:
        super().__init__()
        if fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
        a, b, c = widths
        self.widths = tuple(widths)
        self.context = int(context)
        self.fusion = fusion
        # the channels inside the blocks, where they differ from the stage's width (a slimmed
        # network, ``slim.py``): stage 4's middle conv, stage 8's first two, the fusion conv
        self.inner = tuple(int(v) for v in (inner if inner is not None else (b, c, c, b)))
        if len(self.inner) != 4 or min(self.inner) < 1:
            raise ValueError(f"inner must be four positive channel counts, got {inner}")
        m4, m8a, m8b, fo = self.inner
        if fusion == "concat" and fo != b:
            raise ValueError("a slimmed fusion conv (inner[3] != widths[1]) needs fusion 'add'")
        self.stage4 = nn.Sequential(
            conv_bn_relu(3, a, 2), conv_bn_relu(a, m4, 2), conv_bn_relu(m4, b)
        )
        self.stage8 = nn.Sequential(
            conv_bn_relu(b, m8a, 2), conv_bn_relu(m8a, m8b), conv_bn_relu(m8b, c)
        )
        if self.context:
            self.stage16 = nn.Sequential(
                conv_bn_relu(c, self.context, 2), conv_bn_relu(self.context, self.context)
            )
            self.lateral16 = nn.Conv2d(self.context, c, 1)
        if fusion == "concat":
            self.fuse = conv_bn_relu(b + c, b)
        else:  # "add": FPN-style, the stride-8 features projected to b channels and added
            self.lateral8 = nn.Conv2d(c, b, 1)
            self.fuse = conv_bn_relu(b, fo)
        self.head = nn.Conv2d(fo, 5, 1)
        nn.init.constant_(self.head.bias, 0.0)
        with torch.no_grad():
            self.head.bias[0] = -2.19  # prior p = 0.1 for the heatmap (CenterNet)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f4 = self.stage4(x)
        f8 = self.stage8(f4)
        if self.context:
            if f8.shape[0] == 1 and not self.training:
                # one 12 x 20 map is small enough for oneDNN (AVX-512, fp32) to pick another
                # kernel, 2e-6 off the batched result: run it as a batch of two, so that boxes
                # do not depend on the batch size (distributed == in-process)
                f16 = self.stage16(f8.expand(2, -1, -1, -1))[:1]
            else:
                f16 = self.stage16(f8)
            f8 = f8 + F.interpolate(self.lateral16(f16), size=f8.shape[-2:], mode="nearest")
        if self.fusion == "concat":
            up = F.interpolate(f8, size=f4.shape[-2:], mode="nearest")
            return self.head(self.fuse(torch.cat([f4, up], 1)))
        up = F.interpolate(self.lateral8(f8), size=f4.shape[-2:], mode="nearest")
        return self.head(self.fuse(f4 + up))


def to_tensor(batch: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H', W') float in [0, 1], padded to multiples of 8."""
    _, h, w, _ = batch.shape
    x = torch.from_numpy(np.ascontiguousarray(batch)).permute(0, 3, 1, 2).float().div_(255.0)
    ph, pw = (-h) % 8, (-w) % 8
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph))
    return x.contiguous(memory_format=torch.channels_last)


def decode(
    out: torch.Tensor,
    score_threshold: float,
    nms_iou: float,
    height: int,
    width: int,
    peak_window: int = PEAK_WINDOW,
) -> list[Detections]:
    """Heatmap cells -> top-k boxes above the threshold -> box NMS, in input pixels.

    With ``peak_window`` 1 (the default) every cell is a candidate and box NMS alone removes
    duplicates; CenterNet's 3x3 peak picking (``peak_window=3``) also removes a pedestrian whose
    centre cell touches a higher-scoring neighbour's, which at stride 4 is most of a group of
    people 30-60 m away (AP50 within 60 m 0.63 instead of 0.72 on the validation seeds).
    Box geometry is computed for the whole batch at once; only thresholding and NMS run per image.
    """
    heat = torch.sigmoid(out[:, 0])
    if peak_window > 1:
        pad = peak_window // 2
        peaks = heat * (F.max_pool2d(heat[:, None], peak_window, 1, pad)[:, 0] == heat)
    else:
        peaks = heat
    b, hh, ww = peaks.shape
    k = min(TOP_K, hh * ww)
    scores, idx = peaks.reshape(b, -1).topk(k)
    maps = out[:, 1:5].reshape(b, 4, -1)
    picked = torch.gather(maps, 2, idx[:, None, :].expand(b, 4, k))  # (b, 4, k)
    lw, lh = picked[:, 0].clamp(-3, 6), picked[:, 1].clamp(-3, 6)
    cx = ((idx % ww).float() + picked[:, 2]) * STRIDE
    cy = ((idx // ww).float() + picked[:, 3]) * STRIDE
    bw, bh = torch.exp(lw) * STRIDE, torch.exp(lh) * STRIDE
    boxes = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 2).numpy()
    boxes[..., [0, 2]] = boxes[..., [0, 2]].clip(0, width - 1)
    boxes[..., [1, 3]] = boxes[..., [1, 3]].clip(0, height - 1)
    scores_np = scores.numpy().astype(np.float32)
    results = []
    for i in range(b):
        keep = scores_np[i] >= score_threshold
        if not keep.any():
            results.append(Detections.empty())
            continue
        bx, sc = boxes[i][keep].astype(np.float32), scores_np[i][keep]
        kept = nms_xyxy(bx, sc, nms_iou)
        results.append(Detections(bx[kept], sc[kept], np.zeros(kept.size, np.int64)))
    return results


class WeightsError(ValueError):
    """A weights file that is missing, truncated or does not fit the model."""


def load_model(path: str | os.PathLike[str] = WEIGHTS_PATH) -> TinyCenterNet:
    """Load the dense network saved by ``save_model`` safely (``torch.load(weights_only=True)``)."""
    return load_weights(path)[0]


def load_weights(
    path: str | os.PathLike[str] = WEIGHTS_PATH,
) -> tuple[TinyCenterNet, BoxRefiner | None]:
    """Load the dense network and, where the file has one, its box refiner (eval mode)."""
    p = Path(path)
    if not p.is_file():
        raise WeightsError(
            f"{p}: detector weights not found; run `mavsim train-detector --out {p}`"
        )
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated/corrupt files
        raise WeightsError(
            f"{p}: not a readable weights file ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(blob, dict) or "state_dict" not in blob or "widths" not in blob:
        raise WeightsError(
            f"{p}: not a mavsim TinyCenterNet weights file (missing state_dict/widths)"
        )
    fusion = str(blob.get("fusion", "concat"))
    if fusion not in FUSIONS:
        raise WeightsError(f"{p}: unknown fusion {fusion!r} (allowed: {', '.join(FUSIONS)})")
    inner = blob.get("inner")
    if inner is not None and not _channel_counts(inner, 4):
        raise WeightsError(f"{p}: 'inner' must be four channel counts in 1-1024, got {inner!r}")
    if not _channel_counts(blob["widths"], 3):
        raise WeightsError(
            f"{p}: 'widths' must be three channel counts in 1-1024, got {blob['widths']!r}"
        )
    context = blob.get("context", 0)
    if not (type(context) is int and 0 <= context <= 1024):
        raise WeightsError(f"{p}: 'context' must be a channel count in 0-1024, got {context!r}")
    try:
        model = TinyCenterNet(
            tuple(blob["widths"]),
            context,
            fusion,
            None if inner is None else tuple(inner),
        )
    except (TypeError, ValueError) as exc:
        raise WeightsError(f"{p}: {exc}") from None
    _load_state(
        model,
        blob["state_dict"],
        f"{p}: weights do not fit TinyCenterNet{model.widths} (context {model.context}, "
        f"inner {model.inner})",
    )
    refiner = None
    ref = blob.get("refiner")
    if ref is not None:
        if not isinstance(ref, dict) or "state_dict" not in ref or "width" not in ref:
            raise WeightsError(f"{p}: the refiner entry lacks state_dict/width")
        refiner = BoxRefiner(int(ref["width"]), bool(ref.get("blur_input", False)))
        _load_state(
            refiner,
            ref["state_dict"],
            f"{p}: refiner weights do not fit BoxRefiner({refiner.width}, blur_input="
            f"{refiner.blur_input})",
        )
        refiner.eval()
    return model.eval(), refiner


def _channel_counts(value: object, n: int) -> bool:
    """Whether a weights file's entry is ``n`` channel counts (plain ints, not bools) in 1-1024."""
    return (
        isinstance(value, list | tuple)
        and len(value) == n
        and all(type(v) is int and 0 < v <= 1024 for v in value)
    )


def _load_state(module: nn.Module, state: dict, what: str) -> None:
    """``load_state_dict`` with a shape mismatch as a ``WeightsError`` starting with ``what``."""
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "shape mismatch"
        raise WeightsError(f"{what}: {first}") from None


def save_model(
    model: TinyCenterNet, path: str | os.PathLike[str], refiner: BoxRefiner | None = None
) -> None:
    """Save widths and state dicts (tensors only, loadable with ``weights_only=True``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    blob: dict = {
        "widths": list(model.widths),
        "context": model.context,
        "fusion": model.fusion,
        "state_dict": model.state_dict(),
    }
    full = (model.widths[1], model.widths[2], model.widths[2], model.widths[1])
    if model.inner != full:
        blob["inner"] = list(model.inner)
    if refiner is not None:
        blob["refiner"] = {
            "width": refiner.width,
            "blur_input": refiner.blur_input,
            "state_dict": refiner.state_dict(),
        }
    torch.save(blob, p)


def fuse_batchnorm(model: TinyCenterNet) -> TinyCenterNet:
    """Fold every BatchNorm into its convolution for inference (same outputs, ~15 % faster)."""
    fused = copy.deepcopy(model).eval()
    blocks = [*fused.stage4, *fused.stage8, fused.fuse]
    if fused.context:
        blocks += [*fused.stage16]
    fold_batchnorm(blocks)
    return fused


PRECISIONS = ("auto", "fp32", "bf16", "int8")
# inference backends: "onnx" (ONNX Runtime, the default: agents/perception/onnx_backend.py, the
# glue in numpy: glue.py) and "torch" (the training framework's eager modules)
BACKENDS = ("onnx", "torch")


def bf16_supported() -> bool:
    """Whether this CPU runs bfloat16 convolutions natively (AMX or AVX-512 BF16).

    oneDNN also accepts plain AVX-512 (``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` is
    true there) but emulates bf16 with fp32 arithmetic: on such a CPU (a 2-core Xeon with
    AVX-512 and neither AMX nor AVX512_BF16) bf16 inference ran at 58 frames/s against 120 in
    fp32, and a training step took 1.4 s against 0.65 s.
    """
    try:
        native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
        return bool(native and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


class TinyCenterNetDetector(Detector):
    """The default detector: ``TinyCenterNet`` with the shipped weights, on the CPU.

    Args:
        weights: weights file (``save_model`` format). None: the class's ``default_weights``
            (``WEIGHTS_PATH``).
        score_threshold: operating threshold on scores.
        nms_iou: NMS IoU.
        threads: torch threads to set before each batch (None: leave as is).
        precision: ``"auto"`` (bf16 where the CPU runs it natively, else fp32), ``"fp32"``
            or ``"bf16"`` (bfloat16 autocast: about 2-3x faster on CPUs with AMX / AVX-512
            BF16, AP within 0.01 of fp32 on the held-out set; boxes differ slightly from fp32,
            so the same seed gives the same result on one kind of CPU). None: the class's
            ``default_precision`` (``"auto"``).
        split_batch: run a batch as one chunk per torch thread, each chunk on its own Python
            thread with one intra-op thread (faster than intra-op threading for this small
            network; the same boxes as for any batch size or thread count, a single image
            included, which runs on one intra-op thread). False: one call with the torch
            threads set (the boxes may then differ in the last bits).
        refine: run the weights file's box refiner (``agents.perception.refine``) on boxes
            shorter than 48 px. None: where the file has one; True: require it; False: off.
        refiner_weights: take the box refiner from this weights file instead of ``weights``
            (it reads windows cut around any network's boxes; ``refine`` then applies to it).
            None: the class's ``default_refiner_weights`` (None: ``weights``' own).
        refine_passes: passes of the refiner over each box (``refine.refine_cascade``: the
            second reads a window centred on the first's box); 1 is the single pass of
            earlier versions. None: ``refine.REFINE_PASSES`` (2).
        backend: ``"onnx"`` (ONNX Runtime: the networks exported once per weights file into
            a cache, ``onnx_backend``; the work between the calls in numpy for the whole batch,
            ``glue``; float32 on every CPU) or ``"torch"`` (eager torch, float32 or bf16). Both
            give the same boxes to float rounding. None: the class's ``default_backend``
            (``"onnx"``).
    """

    default_precision = "auto"
    default_backend = "onnx"
    default_weights: Path = WEIGHTS_PATH
    default_refiner_weights: Path | None = None

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        score_threshold: float = OPERATING_THRESHOLD,
        nms_iou: float = 0.5,
        threads: int | None = None,
        precision: str | None = None,
        split_batch: bool = True,
        refine: bool | None = None,
        refiner_weights: str | os.PathLike[str] | None = None,
        refine_passes: int | None = None,
        backend: str | None = None,
    ) -> None:
        super().__init__(score_threshold, nms_iou)
        precision = precision or self.default_precision
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        backend = backend or self.default_backend
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "onnx" and precision == "bf16":
            raise ValueError(
                "precision bf16 needs backend torch (the onnx backend runs fp32 or int8)"
            )
        if backend == "torch" and precision == "int8":
            raise ValueError(
                "precision int8 needs backend onnx (the torch backend runs fp32 or bf16)"
            )
        refine_passes = REFINE_PASSES if refine_passes is None else refine_passes
        if (
            isinstance(refine_passes, bool)
            or not isinstance(refine_passes, int)
            or not (1 <= refine_passes <= MAX_REFINE_PASSES)
        ):
            raise ValueError(
                f"refine_passes must be an integer from 1 to {MAX_REFINE_PASSES}, "
                f"got {refine_passes!r}"
            )
        self.refine_passes = refine_passes
        weights = self.default_weights if weights is None else weights
        model, refiner = load_weights(weights)
        if refiner_weights is None:
            refiner_weights = self.default_refiner_weights
        if refiner_weights is not None and refine is not False:
            refiner = load_weights(refiner_weights)[1]
            if refiner is None:
                raise WeightsError(
                    f"{refiner_weights}: no box refiner in this weights file (refiner_weights)"
                )
        if refine and refiner is None:
            raise WeightsError(f"{weights}: no box refiner in this weights file (refine=True)")
        self.backend = backend
        self.weights = Path(weights)
        self.refiner_weights = Path(refiner_weights) if refiner_weights is not None else None
        self.model = fuse_batchnorm(model).to(memory_format=torch.channels_last)
        self.refiner = (
            fuse_refiner(refiner) if refiner is not None and refine is not False else None
        )
        self.uses_blur = self.refiner is not None and self.refiner.blur_input
        self.threads = threads
        if precision == "auto":
            precision = "bf16" if bf16_supported() and backend == "torch" else "fp32"
        self.precision = precision
        self.split_batch = split_batch
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0
        self._ort_dense = self._ort_refiner = None
        if backend == "onnx":
            from agents.perception.onnx_backend import load_net

            q = "_int8" if precision == "int8" else ""
            self._ort_dense = load_net(self.weights, "dense" + q)
            if self.refiner is not None:
                self._ort_refiner = load_net(self.refiner_weights or self.weights, "refiner" + q)

    def _workers(self, workers: int) -> ThreadPoolExecutor | None:
        """A pool of at least ``workers`` threads (None for fewer than two)."""
        if workers < 2:
            return None
        if self._pool is None or self._pool_size < workers:
            if self._pool is not None:
                self._pool.shutdown(wait=False)
            self._pool = ThreadPoolExecutor(workers, thread_name_prefix="tinycenternet")
            self._pool_size = workers
        return self._pool

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        with (
            torch.inference_mode(),
            torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.precision == "bf16"),
        ):
            return self.model(x).float()

    def _kernel(self, batch: np.ndarray, blur_px: np.ndarray | None) -> np.ndarray | None:
        """Each frame's blur kernel length for a refiner that takes it: the camera's where
        given, else estimated from the pixels (None for a refiner without blur input)."""
        if self.refiner is None or not self.refiner.blur_input:
            return None
        if blur_px is None:
            return estimate_blur_px(batch)
        unknown = np.isnan(blur_px)
        kernel = blur_kernel_px(np.where(unknown, 0.0, blur_px))
        if unknown.any():
            kernel[unknown] = estimate_blur_px(batch[unknown])
        return kernel

    def _final(
        self, boxes: list[np.ndarray], scores: list[np.ndarray], nms_fn=nms_xyxy
    ) -> list[Detections]:
        """Refined boxes -> those at the threshold, through NMS again (``nms_fn``), per image."""
        results = []
        for b, s in zip(boxes, scores, strict=True):
            # decoded down to the candidate cut: drop what is still under the threshold (a
            # refined score that stayed low, or a tall box the refiner does not touch)
            keep = s >= self.score_threshold
            b, s = b[keep], s[keep]
            # NMS again: refined boxes of one pedestrian now overlap, rescored in a new order
            kept = nms_fn(b, s, self.nms_iou) if len(s) else np.zeros(0, np.int64)
            results.append(Detections(b[kept], s[kept], np.zeros(kept.size, np.int64)))
        return results

    def _detect_onnx_part(self, batch: np.ndarray, kernel: np.ndarray | None) -> list[Detections]:
        """The whole ONNX Runtime path for a part of a batch on this thread (one intra-op
        thread: each image's boxes do not depend on the part it is in)."""
        from agents.perception import glue

        n, h, w, _ = batch.shape
        assert self._ort_dense is not None
        out = self._ort_dense(glue.to_input(batch))
        if self.refiner is None or self._ort_refiner is None:
            return glue.decode(out, self.score_threshold, self.nms_iou, h, w)
        candidate_iou = max(self.nms_iou, CANDIDATE_NMS_IOU)
        dets = glue.decode(out, candidate_threshold(self.score_threshold), candidate_iou, h, w)
        boxes, scores = glue.refine_cascade(
            self._ort_refiner,
            batch,
            [d.boxes_xyxy_px for d in dets],
            [d.scores for d in dets],
            np.ones(n, np.float32) if kernel is None else kernel,
            self.refiner.blur_input,
            self.refine_passes,
            candidate_iou,
        )
        return self._final(boxes, scores, glue.nms)

    def _detect_onnx(self, batch: np.ndarray, kernel: np.ndarray | None) -> list[Detections]:
        """A batch as one part per thread (``threads``, else torch's thread count), each part
        through the whole path (``_detect_onnx_part``) on its own Python thread: ONNX Runtime
        and most of numpy's array work release the GIL."""
        n = batch.shape[0]
        workers = min(self.threads or torch.get_num_threads(), n) if self.split_batch else 1
        pool = self._workers(workers)
        if pool is None:
            return self._detect_onnx_part(batch, kernel)
        parts = np.array_split(np.arange(n), workers)
        outs = pool.map(
            lambda idx: self._detect_onnx_part(batch[idx], None if kernel is None else kernel[idx]),
            parts,
        )
        return [d for part in outs for d in part]

    def _detect(self, batch: np.ndarray, blur_px: np.ndarray | None = None) -> list[Detections]:
        if self.backend == "onnx":
            return self._detect_onnx(batch, self._kernel(batch, blur_px))
        if self.threads:
            torch.set_num_threads(self.threads)
        n, h, w, _ = batch.shape
        x = to_tensor(batch)
        workers = min(torch.get_num_threads(), n) if self.split_batch else 1
        if workers < 2 and self.split_batch:
            # one image (or one thread): on one intra-op thread too, as a chunk of a batch
            # runs. With two, oneDNN (AVX2, fp32) summed in another order and a single image's
            # scores came out a bit off its batched ones (distributed == in-process needs both)
            with one_intra_op_thread():
                out = self._forward(x)
        elif workers < 2:
            out = self._forward(x)
        else:
            # Data-parallel over the batch, one intra-op thread per chunk: this network's maps
            # are small and its elementwise ops memory-bound, so 2 intra-op threads ran a batch
            # of 11 only 1.2x faster than one; two 1-thread halves side by side ran 1.35x faster
            # than that (forward 215 -> 295 frames/s, detect 200-212 -> 248-260 on a 2-core
            # AVX-512 Xeon). Boxes are identical (outputs do not depend on the batch size or
            # the thread count). Decoding stays on this thread (in the workers it was no
            # faster: numpy NMS holds the GIL).
            pool = self._workers(workers)
            assert pool is not None
            with one_intra_op_thread():
                out = torch.cat(list(pool.map(self._forward, torch.tensor_split(x, workers))))
        if self.refiner is None:
            return decode(out, self.score_threshold, self.nms_iou, h, w)
        # refining can raise a score: decode down to the lowest score that can still reach the
        # threshold (the operating point is then the one `eval-detector` reports)
        # a looser NMS first: two pedestrians' candidates may overlap until they are refined
        candidate_iou = max(self.nms_iou, CANDIDATE_NMS_IOU)
        dets = decode(out, candidate_threshold(self.score_threshold), candidate_iou, h, w)
        kernel = self._kernel(batch, blur_px)
        boxes, scores = refine_cascade(
            self.refiner,
            x,
            [d.boxes_xyxy_px for d in dets],
            [d.scores for d in dets],
            h,
            w,
            self._workers(torch.get_num_threads()) if self.split_batch else None,
            kernel,
            self.refine_passes,
            candidate_iou,
        )
        return self._final(boxes, scores)


class TinyCenterNetTorchDetector(TinyCenterNetDetector):
    """``TinyCenterNetDetector`` on the torch backend (eager torch; bf16 where the CPU runs it
    natively): name it in a scene's ``agents.detector`` to run the networks as they train."""

    default_backend = "torch"


class TinyCenterNetFp32Detector(TinyCenterNetDetector):
    """``TinyCenterNetDetector`` in float32 on every CPU (name it in a scene's
    ``agents.detector`` for results that do not depend on the CPU's bfloat16 support)."""

    default_precision = "fp32"


class TinyCenterNetFastDetector(TinyCenterNetDetector):
    """``TinyCenterNetDetector`` with the "fast" preset's weights (``FAST_WEIGHTS_PATH``): a
    network a quarter the size and no box refiner, about 3-4x the frames/s for a lower AP
    (``agents/perception/weights/MODEL_CARD_FAST.md``). Name it in a scene's
    ``agents.detector`` where detection speed matters more than accuracy."""

    default_weights = FAST_WEIGHTS_PATH


class TinyCenterNetBalancedDetector(TinyCenterNetDetector):
    """The fast preset's dense network with the default's box refiner (both shipped weights
    files; nothing of its own to train): about 1.5x the default's frames/s for a few hundredths
    of AP within 60 m, about 0.2 more than the fast preset (docs/DETECTOR.md). Name it in a
    scene's ``agents.detector`` where both matter."""

    default_weights = FAST_WEIGHTS_PATH
    default_refiner_weights = WEIGHTS_PATH
