"""Infrastructure every layer may use: atomic and checksummed artifact files (:mod:`.artifacts`), the stage
cache rule (:mod:`.stage_cache`), per-process memo caches (:mod:`.memo`), executors (inline, local processes,
Dask: :mod:`.executors`), results-folder locks (:mod:`.locks`), console progress (:mod:`.progress`), CasADi
code generation to C (:mod:`.codegen`), single-threaded BLAS around small solves (:mod:`.blas`) and the
project's error base class :class:`~posturemap.infra.errors.PosturemapError` (:mod:`.errors`).  The lowest
layer: it imports no other posturemap package.
"""
