"""physrig's common ground: the version and the error hierarchy every stage shares.

The stage packages (``tracking``, ``rig``, ``render``, ``pipeline``) may all import
this package; it imports none of them.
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
    "VideoReadError",
    "VideoWriteError",
]
