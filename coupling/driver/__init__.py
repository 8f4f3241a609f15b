"""Layer 3: one run of a case -- schedules, the run driver, the supply controller, particle
statistics, HDF5 output, checkpoints and the pre-run guards."""
