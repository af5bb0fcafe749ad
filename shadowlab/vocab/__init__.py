"""Layer 0, the vocabulary: errors, constants, transforms, technique parameters, sample patterns.

May import: nothing from shadowlab outside ``shadowlab.vocab`` (only NumPy and Numba).
"""
