"""Build the optional compiled solver kernels; all other metadata is in pyproject.toml.

The extension is ``optional``: without a C compiler the install still succeeds and the
solver runs its NumPy implementation (same maps, slower). The SHA-256 of the C source is
compiled in, so that a stale shared object (left over from an earlier build after a
failed rebuild) is detected and not used (``assistme_study.solver._fast``).
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "assistme_study/solver/_kernels.c"
DIGEST = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "assistme_study.solver._kernels",
            sources=[SOURCE],
            define_macros=[("AMK_SOURCE_SHA256", f'"{DIGEST}"')],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
