"""The error hierarchy (docs/design.md, "Data conventions").

Every error physrig raises on purpose is a :class:`PhysrigError`; each specific class
also inherits the matching built-in, so callers can catch either. Messages say what was
expected, what was found, and what to do.
"""


class PhysrigError(Exception):
    """Base class of every error physrig raises on purpose."""


class UsageError(PhysrigError, ValueError):
    """A flag or an option is out of its range or contradicts another; the message names it."""


class MeshFormatError(PhysrigError, ValueError):
    """A mesh file (OBJ, GLB, PC2) is malformed or holds no usable geometry."""


class RigFormatError(PhysrigError, ValueError):
    """A rig file is missing fields, corrupt, or its arrays disagree in shape."""


class UnknownExpressionError(PhysrigError, KeyError):
    """An expression (blendshape) name is not in the rig."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class OutputPathError(PhysrigError, OSError):
    """An output file cannot be written where the user asked."""


class VideoWriteError(PhysrigError, OSError):
    """Encoding or writing a video failed."""


class AssetError(PhysrigError, OSError):
    """A default asset could not be fetched, verified or built."""


class GLPlatformError(PhysrigError, RuntimeError):
    """No usable headless OpenGL platform (EGL or OSMesa) was found."""


class InputNotFoundError(PhysrigError, FileNotFoundError):
    """An input file the user named does not exist."""


class TetrahedralizationError(PhysrigError, ValueError):
    """A surface cannot be made into a valid tetrahedral mesh (open where it must be closed, non-manifold, self-intersecting, ...)."""


class SimulationError(PhysrigError, ArithmeticError):
    """A simulation step produced non-finite positions or could not proceed."""


class ModelConversionError(PhysrigError, ValueError):
    """A TFLite model holds something physrig's converter does not translate."""


class VideoReadError(PhysrigError, OSError):
    """A video (or image folder) cannot be opened or decoded."""


class NoFaceError(PhysrigError, ValueError):
    """No face was found where one was needed."""


class CorrespondenceError(PhysrigError, ValueError):
    """Point correspondences between two meshes cannot determine a warp."""
