"""Load order of native libraries for processes that both render (EGL) and train (PyTorch).

Mesa's llvmpipe and Triton (pulled in by PyTorch's CUDA build) each bring their own LLVM.
Importing Triton after an EGL context has compiled shaders crashes the process with a
segmentation fault; importing it first is harmless. Any process that may do both, such
as the demo's single worker on every queue or the test runner, calls preload() before
it renders anything.
"""

import importlib.util


def preload() -> None:
    """Import Triton now, if it is installed, so that it loads before Mesa's LLVM."""
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401
