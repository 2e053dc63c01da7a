"""Postures for CoM targets (seed 002, Eq. 1-3): the posture optimisation (:class:`~posturemap.posture.solver.PostureSolver`,
:func:`~posturemap.posture.solver.neutral_posture`), the grid of optimal postures by continuation or random
starts (:mod:`.grid`, :mod:`.continuation`, :mod:`.grid_points`; :func:`~posturemap.posture.in_memory.solve_grid`
without a results folder), bivariate polynomial maps (:mod:`.polymap`) and the CoM -> joint-angle map with
its checks (:mod:`.joint_map`).  May import :mod:`posturemap.infra`, :mod:`~posturemap.config` and
:mod:`~posturemap.model`.
"""
