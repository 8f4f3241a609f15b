"""Layer 1: pure numerical kernels of the exchange (numpy, no engine): drag laws, turbulent
dispersion, interpolation and projection, the MPI hand-over of per-grain memory."""
