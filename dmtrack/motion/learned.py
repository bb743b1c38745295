"""LearnedMotion: the MotionModel that runs a torch predictor (+ fusion) for all live tracks at once.

One call per frame: the tracker's (N, T, 8) history array, (N, 8) Kalman prior and, for a
horizon-conditioned net, frames since observation (N,) and missing mask (N, T) go through
dmtrack.motion.normalize (numpy), one forward pass of the network under torch.inference_mode()
(float32, no per-track tensors), and back to absolute pixels. `lengths` is not needed: younger
tracks are already padded in the array (dmtrack.motion.history), the same padding training sees.

Execution paths (`backend`), measured in bench/RESULTS_motion.md:
    "jit"    torch.jit.trace + freeze of the fused graph at construction (fastest measured on CPU)
    "onnx"   exported in memory and run by ONNX Runtime (optional dependency `onnxruntime`)
    "eager"  plain PyTorch
    "auto"   jit, falling back to eager (with a warning) if tracing fails
"""
from __future__ import annotations

import io
import logging
import time
import warnings

import numpy as np
import torch

from dmtrack.motion import history
from dmtrack.motion.base import MotionModel
from dmtrack.motion.net import FusedNet, MotionNet
from dmtrack.motion.normalize import denormalize, normalize

log = logging.getLogger(__name__)
BACKENDS = ("auto", "jit", "onnx", "eager")
_INPUTS = ("history", "cv", "kalman", "kalman_sigma", "missing", "since")


class LearnedMotion(MotionModel):
    """A learned predictor (lstm | mamba | deform) read in one fusion mode (none | average | gate).

    State layout in and out: [cx, cy, a, h, vx, vy, va, vh] — centre and height in pixels, aspect
    ratio w/h, velocities per frame. Returns (state (N, 8), sigma (N, 8)) float64, absolute.
    threads: torch's intra-op thread count for this process (1 is fastest for ~50 tracks here);
    None leaves it alone.
    """

    def __init__(self, net: MotionNet, fusion: str, backend: str = "auto", threads: int | None = 1) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
        self.net = net.eval()
        self.fusion = fusion
        self.history_length = net.cfg.history_length
        self.conditioned = net.cfg.conditioned
        self.name = f"{net.cfg.predictor}+{fusion}"
        if threads is not None:
            torch.set_num_threads(threads)
        self.fused = FusedNet(self.net, fusion).eval()
        t0 = time.perf_counter()
        self.backend, self._run = self._build(backend)
        self.startup_s = time.perf_counter() - t0

    # --- execution paths --------------------------------------------------------------------------
    def _example(self, n: int = 4):
        T = self.history_length
        p = next(self.net.parameters())
        z = lambda *s: torch.zeros(*s, dtype=p.dtype, device=p.device)  # noqa: E731
        return (z(n, T, 8), z(n, 8), z(n, 8), z(n, 8).add_(0.1), z(n, T), z(n).add_(1.0))

    def _build(self, backend: str):
        if backend in ("jit", "auto"):
            try:
                with torch.inference_mode(), warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    traced = torch.jit.freeze(torch.jit.trace(self.fused, self._example()).eval())
                    traced(*self._example(3))  # a different batch size must work
                return "jit", lambda *xs: traced(*xs)
            except Exception as exc:  # noqa: BLE001 - any tracing failure falls back
                if backend == "jit":
                    raise
                log.warning("torch.jit.trace failed (%s); using eager PyTorch", exc)
                return "eager", self.fused
        if backend == "onnx":
            return "onnx", self._onnx_runner()
        return "eager", self.fused

    def _onnx_runner(self):
        import onnxruntime as ort  # optional dependency

        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                self.fused, self._example(), buf, dynamo=False, opset_version=17,
                input_names=list(_INPUTS), output_names=["state", "sigma"],
                dynamic_axes={k: {0: "b"} for k in (*_INPUTS, "state", "sigma")},
            )
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(buf.getvalue(), so, providers=["CPUExecutionProvider"])
        used = {i.name for i in sess.get_inputs()}  # the exporter drops inputs a fusion does not read

        def run(*xs):
            out = sess.run(None, {k: x.numpy() for k, x in zip(_INPUTS, xs) if k in used})
            return torch.from_numpy(out[0]), torch.from_numpy(out[1])

        return run

    # --- MotionModel ------------------------------------------------------------------------------
    def predict(self, histories, lengths, kalman_state, kalman_sigma, since=None, missing=None):
        histories = np.asarray(histories)
        T = self.history_length
        if histories.ndim != 3 or histories.shape[1:] != (T, 8):
            raise ValueError(f"histories must be (N, {T}, 8), got {histories.shape}")
        n = len(histories)
        if n == 0:
            return np.zeros((0, 8)), np.zeros((0, 8))
        since = np.ones(n, np.float32) if since is None else np.asarray(since, np.float32)
        missing = history.missing_mask(since, T) if missing is None else np.asarray(missing, np.float32)
        if since.shape != (n,) or missing.shape != (n, T):
            raise ValueError(f"since must be ({n},) and missing ({n}, {T}), got {since.shape} and {missing.shape}")
        nz = normalize(histories, kalman_state, kalman_sigma)
        xs = tuple(torch.from_numpy(np.ascontiguousarray(a))
                   for a in (nz.history, nz.cv, nz.kalman, nz.kalman_sigma, missing, since))
        with torch.inference_mode():
            state_n, sigma_n = self._run(*xs)  # (N, 8) each, normalised
        return denormalize(state_n.numpy(), sigma_n.numpy(), nz.offset, nz.scale)
