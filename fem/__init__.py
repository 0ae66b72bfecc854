"""Physics: blade geometry -> mesh -> preload -> real modes -> complex modes.

``fem`` depends on numpy, scipy and scikit-fem only (and the bottom layer ``chatter``).
"""
