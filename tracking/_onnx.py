"""onnxruntime sessions, created once per model and reused."""

from __future__ import annotations

import os
from pathlib import Path

import onnxruntime as ort

from physrig import AssetError


def session(path: Path, threads: int | None = None, spin: bool = True) -> ort.InferenceSession:
    """An inference session for ``path``: extended graph optimizations, sequential
    execution, ``threads`` intra-op threads (default: the machine's cores, at most 4).

    Not ``ORT_ENABLE_ALL``: its NCHWc layout pass blocks the convolutions but not the
    element-wise ops of the PReLUs (``Relu + alpha * Min``) between them, and the 2x69
    reorders it inserts cost more than it gains (landmark model, 2 cores: 8.4 ms with
    EXTENDED against 9.5 ms with ALL).

    ``spin=False`` stops idle intra-op threads from spin-waiting between runs: right when
    other stages (rendering, encoding) share the cores, as in ``physrig animate``.
    """
    if not Path(path).is_file():
        raise AssetError(f"model {path} is missing; run `physrig assets` to build it")
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = threads or min(4, os.cpu_count() or 1)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    if not spin:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
