"""physrig's common ground: the version, the error hierarchy and the helpers every stage shares.

Public modules: :mod:`physrig.io` (atomic output files, outputs checked against inputs),
:mod:`physrig.files` (reading what a user hands physrig, defensively), :mod:`physrig.paths` (the cache
directory and the assets in it), :mod:`physrig.usage` (a process's CPU time and peak
memory), :mod:`physrig.axes` (the camera axes' conventions). The stage packages
(``tracking``, ``rig``, ``render``, ``export``, ``pipeline``) may all import this package;
it imports none of them.
"""

from physrig._errors import (
    AssetError,
    CorrespondenceError,
    GLPlatformError,
    InputNotFoundError,
    MeshFormatError,
    ModelConversionError,
    NoFaceError,
    OutputPathError,
    PhysrigError,
    RigFormatError,
    SimulationError,
    TetrahedralizationError,
    UnknownExpressionError,
    UsageError,
    VideoReadError,
    VideoWriteError,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "PhysrigError",
    "AssetError",
    "CorrespondenceError",
    "GLPlatformError",
    "InputNotFoundError",
    "MeshFormatError",
    "ModelConversionError",
    "NoFaceError",
    "OutputPathError",
    "RigFormatError",
    "SimulationError",
    "TetrahedralizationError",
    "UnknownExpressionError",
    "UsageError",
    "VideoReadError",
    "VideoWriteError",
]
