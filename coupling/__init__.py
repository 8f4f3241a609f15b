"""bedload's coupling side: the only package that knows both the fluid (``cfd``) and the grains (LIGGGHTS).

Its sub-packages are layers; a module imports only from its own layer or the layers below
(``tests/test_architecture.py`` walks the import graph and keeps it so):

====  ===========  ==================================================================
 4    ``tools``    the user-facing commands: cli, bench, verify, doctor, report
 3    ``driver``   one run: schedules, the run driver, supply control, statistics,
                   output (HDF5), checkpoints, guards
 2    ``coupler``  the order of one coupling interval (DESIGN 5) and its collaborators
 1    ``engine``   the LIGGGHTS binding (ctypes), the input templates, the granular bed
 1    ``kernels``  pure numerical kernels: drag laws, dispersion, exchange, hand-over
 0    ``config``   typed, validated settings and the case that composes them
====  ===========  ==================================================================

``engine`` and ``kernels`` are one layer and do not import each other. ``cfd`` sits below
all of them and knows nothing of particles.
"""
