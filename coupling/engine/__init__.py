"""Layer 1: the LIGGGHTS engine -- the ctypes binding, the input templates, the granular bed built on it."""
