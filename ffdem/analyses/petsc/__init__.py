"""The PETSc back end of the analyses: the same drivers' solves over MPI ranks.

- :mod:`.replicated`: every rank holds the whole model; the blocks are
  partitioned and each rank assembles its own rows into a distributed BAIJ
  matrix (``method="petsc"`` on a model built whole).
- :mod:`.distributed`: each rank holds only its piece of the model and a halo
  (a model on :func:`ffdem.parallel.distributed_box_grid`); on such a model
  :mod:`.newton_distributed` runs Newton and :mod:`.explicit_distributed`
  dynamic relaxation.

Both take the model's DOF layout (:mod:`ffdem.kinds`) as the serial back end
does. petsc4py is imported only when a solve runs (docs/petsc.md).
"""
