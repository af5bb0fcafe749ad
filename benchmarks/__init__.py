"""Benchmarks of shadowlab against Mesa llvmpipe: ``python -m benchmarks`` (see README.md).

The harness lives in :mod:`shadowlab.peers.bench` so that ``shadowlab bench`` runs the same code.
"""
