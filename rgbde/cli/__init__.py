"""The ``rgbde`` command line: a leaf that nothing in the core imports."""
