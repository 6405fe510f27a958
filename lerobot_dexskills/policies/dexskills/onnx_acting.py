"""A module's inference through ONNX Runtime on the CPU, for acting one frame at a time.

At batch 1 a network's cost on a CPU is mostly dispatch, not arithmetic: the segmenter's path
(encoder, residual blocks, label decoder: 3.1 M weights, 40 operations) takes 0.46 ms as a
frozen TorchScript graph and 0.29-0.31 ms in ONNX Runtime, whose kernels are called with less
overhead (`benchmarks/bench_policy_latency.py`). The export runs in memory when the graph is
first needed and again whenever a weight changes (optimiser steps and `load_state_dict` update
weights in place, which bumps their version counters; a change through `.data` bumps none and
is not seen): about 70 ms, the first in a process about 1 s (the exporter's own start). Off the CPU the module itself runs: the graph is for the
batch-1 case, where a CPU is what runs it.
"""

from __future__ import annotations

import io
import logging
import tempfile
import warnings
from pathlib import Path

import onnxruntime as ort
import torch
from torch import nn


class OnnxActing:
    """`module(x)` for float32 inputs x [B, D] in eval mode, through ONNX Runtime on the CPU;
    with `int8=True`, its weights quantised to int8 (see `int8_graph`)."""

    def __init__(self, module: nn.Module) -> None:
        self.module = module
        self._weights = list(module.parameters())
        self._children = list(module.children())
        self._key: tuple | None = None
        self._session: ort.InferenceSession | None = None

    def __call__(self, x: torch.Tensor, int8: bool = False) -> torch.Tensor:
        if any(m.training for m in self._children):
            raise RuntimeError("OnnxActing is for inference: put the module in eval mode")
        if x.device.type != "cpu":
            with torch.no_grad():
                return self.module(x)
        threads = torch.get_num_threads()
        key = (x.dtype, threads, int8, *(w._version for w in self._weights))
        if key != self._key:
            self._session = self._build(x, threads, int8)
            self._key = key
        (y,) = self._session.run(None, {"x": x.contiguous().numpy()})
        return torch.from_numpy(y)

    def _build(self, x: torch.Tensor, threads: int, int8: bool) -> ort.InferenceSession:
        graph = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript-based exporter's deprecation notice
            # eval(): the exporter restores the wrapper's own mode, recursively, when it is done
            torch.onnx.export(self.module.eval(), (x[:1],), graph, input_names=["x"], output_names=["y"],
                              dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}}, dynamo=False)
        model = int8_graph(graph.getvalue()) if int8 else graph.getvalue()
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1  # as many as torch is allowed
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-waiting between frames
        return ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])


def int8_graph(model: bytes) -> bytes:
    """ONNX Runtime's dynamic quantisation of a graph: int8 weights per output channel, each
    layer's input quantised on the fly. A quarter of the bytes to read per frame, and integer
    kernels: the segmenter's path takes about a third of float32's time at batch 1."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)  # its advice to pre-process a graph for static quantisation
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "int8.onnx"
            quantize_dynamic(onnx.load_from_string(model), out, per_channel=True, weight_type=QuantType.QInt8)
            return out.read_bytes()
    finally:
        logging.disable(previous)
