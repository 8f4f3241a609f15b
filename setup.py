"""The compiled loops of the exchange kernels (``coupling.kernels._native``), built when a C
compiler and the Python headers are there; without them bedload installs and runs on its numpy
kernels, which give the same results (``coupling.kernels.native``; README "Speed")."""

from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "coupling.kernels._native", ["coupling/kernels/_native.c"],
    # no fused multiply-add: the loops then give numpy's bits (coupling/kernels/_native.c)
    extra_compile_args=["-O2", "-ffp-contract=off"],
    optional=True,
)])
