"""The compiled loops of the exchange kernels (``coupling.kernels._native``) and of the 1DV fluid
step's k and eps (``cfd._native``), built when a C compiler and the Python headers are there;
without them bedload installs and runs on its numpy kernels, which give the same results
(``coupling.kernels.native``, ``cfd.native``; README "Speed")."""

from setuptools import Extension, setup

# no fused multiply-add: the loops then give numpy's bits (coupling/kernels/_native.c, cfd/_native.c)
FLAGS = ["-O2", "-ffp-contract=off"]

setup(ext_modules=[
    Extension("coupling.kernels._native", ["coupling/kernels/_native.c"], extra_compile_args=FLAGS, optional=True),
    Extension("cfd._native", ["cfd/_native.c"], extra_compile_args=FLAGS, optional=True),
])
