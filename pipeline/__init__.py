"""Pipeline: the ``physrig`` command line and the commands it runs, each a typed config and a
``run_*`` function (everything the command line does, the Python API does), with the
assets, the landmark embedding, the stage cache and progress.

The names below are loaded on first use: ``python -m pipeline`` and the render process
(``python -m pipeline._present``) import only the modules they need.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "cache_home": "pipeline._assets",
    "default_rig_path": "pipeline._assets",
    "ensure_assets": "pipeline._assets",
    "status": "pipeline._assets",
    "apply_overrides": "pipeline._embed",
    "build_embedding": "pipeline._embed",
    "default_embedded_rig": "pipeline._embed",
    "ensure_embedding": "pipeline._embed",
    "EmbedConfig": "pipeline._embed",
    "run_embed": "pipeline._embed",
    "PreviewConfig": "pipeline._preview",
    "expression_schedule": "pipeline._preview",
    "head_turn": "pipeline._preview",
    "run_preview": "pipeline._preview",
    "TrackConfig": "pipeline._track",
    "run_track": "pipeline._track",
    "SolveConfig": "pipeline._solve",
    "run_solve": "pipeline._solve",
    "SynthConfig": "pipeline._synth",
    "run_synth": "pipeline._synth",
    "CloneConfig": "pipeline._clone",
    "run_clone": "pipeline._clone",
    "AnimateConfig": "pipeline._animate",
    "run_animate": "pipeline._animate",
    "BatchConfig": "pipeline._batch",
    "TakeSpec": "pipeline._batch",
    "collect_takes": "pipeline._batch",
    "run_batch": "pipeline._batch_pool",
    "run_take": "pipeline._batch",
    "JiggleConfig": "pipeline._jiggle",
    "run_jiggle": "pipeline._jiggle",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
