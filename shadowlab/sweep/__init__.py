"""Sweeps and tuning at scale: thousands of renders on Dask, one table, resumable (docs/sweeps.md).

``sweep(SPEC, out=DIR)`` expands a SPEC (a TOML file of scenes, their variations and
technique parameter grids or random samples) into *cells*, one render of one technique
setting on one scene variation measured against the ray-traced reference, runs those not
yet in DIR's table on Dask distributed (a local cluster by default) and returns the table
as a pandas DataFrame; ``tune(SPEC, out=DIR, objective="acne + leak")`` then ranks each
technique's settings and writes summary.md with its plots.

Modules, in the order the data flows:

* :mod:`~shadowlab.sweep.spec`: the SPEC schema, read and checked;
* :mod:`~shadowlab.sweep.plan`: variations, cell / group / reference keys (digests), jobs;
* :mod:`~shadowlab.sweep.cells`: what a worker runs (a reference; a group of cells);
* :mod:`~shadowlab.sweep.execute`: in-process and Dask execution, progress, resumption;
* :mod:`~shadowlab.sweep.table`: the folder: results.parquet / .csv, part files, cache, lock;
* :mod:`~shadowlab.sweep.objective`: safe arithmetic objectives of table columns;
* :mod:`~shadowlab.sweep.tune`: best settings, summary.md and its figures.

A front end: it imports vocab, core, measure and shadowlab.warmup. pandas, pyarrow and
distributed (the ``sweep`` extra) are imported only when a sweep runs. Note that
``shadowlab.sweep`` as an attribute of the ``shadowlab`` package is the function
:func:`sweep`; import the modules by their full names (``from shadowlab.sweep import plan``).
"""
from __future__ import annotations

from .execute import sweep
from .spec import Spec, load_spec, spec_from_dict
from .tune import tune

__all__ = ["sweep", "tune", "load_spec", "spec_from_dict", "Spec"]
