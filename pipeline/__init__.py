"""Pipeline: the ``physrig`` command line, configuration, assets, progress and exports."""

from pipeline._assets import cache_home, default_rig_path, ensure_assets, status
from pipeline._embed import apply_overrides, build_embedding
from pipeline._preview import PreviewConfig, expression_schedule, head_turn, run_preview

__all__ = [
    "PreviewConfig",
    "apply_overrides",
    "build_embedding",
    "cache_home",
    "default_rig_path",
    "ensure_assets",
    "expression_schedule",
    "head_turn",
    "run_preview",
    "status",
]
