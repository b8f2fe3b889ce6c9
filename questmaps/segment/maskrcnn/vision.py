"""torchvision, imported without importing ``torch._dynamo`` (import this before torchvision).

``torchvision.ops.roi_align`` imports ``is_compile_supported`` from ``torch._dynamo.utils`` at
module level, which pulls in the whole compiler stack (dynamo, sympy, triton, FSDP): about 1.5 s
of CPU and 150 MB of memory at every start of ``questmaps map``, for a function that eager CPU
inference never calls (roi_align asks it only when torchvision's compiled ops are missing, or
deterministic algorithms are on for a GPU). While torchvision is imported, that one module name
holds a stand-in whose ``is_compile_supported`` imports the real one on first call; the stand-in
is removed right after, so any later ``import torch._dynamo`` is the real one. Nothing changes
when torchvision or dynamo is already imported.
"""

from __future__ import annotations

import sys
import types

_NAME = "torch._dynamo.utils"


def _is_compile_supported(device_type):
    from torch._dynamo.utils import is_compile_supported

    return is_compile_supported(device_type)


def _import_torchvision() -> None:
    if "torchvision" in sys.modules or _NAME in sys.modules:
        return
    import torch  # noqa: F401  (torch first: the stand-in must not shadow its own imports)

    stand_in = types.ModuleType(_NAME, "stand-in while torchvision imports (questmaps)")
    stand_in.is_compile_supported = _is_compile_supported
    sys.modules[_NAME] = stand_in
    try:
        import torchvision.models.detection  # noqa: F401
        import torchvision.ops  # noqa: F401
    finally:
        if sys.modules.get(_NAME) is stand_in:
            del sys.modules[_NAME]


_import_torchvision()
