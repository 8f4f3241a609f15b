"""Layer 4: the user-facing commands -- the ``bedload`` command line, bench, verify, doctor, report."""
