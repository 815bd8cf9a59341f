"""The compiled part of the package; everything else is in pyproject.toml.

The controller's interior-point method, ``fmu_controller/sdp_ipm.c``, is a plain shared
library that ``fmu_controller/ipm.py`` loads with ctypes (no Python API, hence the stable
ABI tag). It is optional: without a C compiler the install goes on and the controller solves
with Clarabel alone (``tests/test_ipm.py`` then fails, so that CI cannot pass without it).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "fmu_controller._sdp_ipm",
            sources=["fmu_controller/sdp_ipm.c"],
            libraries=["m"],
            extra_compile_args=["-O3", "-std=c99", "-g0"],  # -g0: debug information was 2/3 of the file
            py_limited_api=True,
            optional=True,
        )
    ]
)
