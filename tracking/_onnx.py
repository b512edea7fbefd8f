"""onnxruntime sessions, created once per model and reused."""

from __future__ import annotations

import os
from pathlib import Path

import onnxruntime as ort

from physrig import AssetError


def session(path: Path, threads: int | None = None, spin: bool = True) -> ort.InferenceSession:
    """An inference session for ``path``: all graph optimizations, sequential execution,
    ``threads`` intra-op threads (default: the machine's cores, at most 4).

    ``ORT_ENABLE_ALL`` includes the NCHWc layout pass, which blocks the convolutions for
    the CPU's vector width; the converter writes PReLUs and channel pads as convolutions so
    that the whole network stays blocked (element-wise PReLUs would break the layout at
    every one, with a reorder each side).

    ``spin=False`` stops idle intra-op threads from spin-waiting between runs: right when
    other stages (rendering, encoding) share the cores, as in ``physrig animate``.
    """
    if not Path(path).is_file():
        raise AssetError(f"model {path} is missing; run `physrig assets` to build it")
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = threads or min(4, os.cpu_count() or 1)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    if not spin:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime's own error types (InvalidProtobuf, Fail, ...) share no base
        raise AssetError(f"the cached model {path} is damaged ({type(exc).__name__}); run `physrig assets --force` "
                         "to rebuild it") from None
