"""niswarm.fmus: every niswarm model as an FMI 2.0 (default) or FMI 3.0 Co-Simulation FMU.

``build_fmu(model, out_dir, fmi=2)`` turns a :class:`~niswarm.models.ContinuousModel` (fixed-step
RK4 in C) or a :class:`~niswarm.models.LinearModel` (exact discretisation in C) into a
reproducible ``.fmu`` (``fmi=3``: the FMI 3.0 twin, the same C core); ``inspect_fmu(path)``
reads an FMI 2.0 or 3.0 FMU back; ``extract_fmu`` unpacks an
untrusted FMU safely.
"""

from niswarm.models import __version__

from ._archive import ArchiveLimits, UnsafeArchiveError, check_model_identifier, extract_fmu, read_member, safe_extract
from ._build import CFLAGS, BuiltFmu, FmuBuildError, binary_member, build_fmu, fmi_header_dir
from ._cache import CACHE_ENV, NO_CACHE_ENV, cache_dir, cache_key, compiler_command, compiler_identity, store_bytes
from ._catalogue import (
                       DEFAULT_SIGMA,
                       DEFAULT_TRANSFER_FUNCTION,
                       FmuRequest,
                       build_all,
                       controller_request,
                       default_requests,
                       plant_request,
)
from ._codegen import FMI_VERSIONS, CodegenOptions
from ._inspect import (
    FMI2_AND_3,
    FMI2_ONLY,
    FmuInfo,
    InvalidFmuError,
    PortInfo,
    format_fmu_info,
    inspect_fmu,
    load_model_description,
)

__all__ = [
    "__version__",
    "ArchiveLimits", "BuiltFmu", "CACHE_ENV", "CFLAGS", "CodegenOptions", "DEFAULT_SIGMA",
    "DEFAULT_TRANSFER_FUNCTION", "NO_CACHE_ENV", "cache_dir", "cache_key", "compiler_command",
    "compiler_identity", "store_bytes",
    "FmuBuildError", "FmuInfo", "FmuRequest", "PortInfo", "UnsafeArchiveError", "build_all",
    "build_fmu", "default_requests", "extract_fmu", "fmi_header_dir", "format_fmu_info",
    "inspect_fmu", "read_member", "safe_extract", "controller_request", "plant_request",
    "check_model_identifier", "InvalidFmuError", "load_model_description",
    "FMI_VERSIONS", "FMI2_ONLY", "FMI2_AND_3", "binary_member",
]
