"""Layer 0: typed settings, checked once at construction (``settings``), composed into a case (``case``)."""
