"""The standing body: the 14-DOF human generated as URDF from a subject's anthropometry (Winter's tables:
:mod:`.anthropometry`, :mod:`.urdf_builder`), any two-footed robot URDF (:func:`~posturemap.model.standing.load_robot`),
the :class:`~posturemap.model.standing.StandingModel` with its soles and stance, the closed chain of both feet
on the floor (:mod:`.closed_chain`), the sole's contact wrench cone (:mod:`.contact`), CasADi kinematics and
rigid-body dynamics (:mod:`.symbolic`, :mod:`.dynamics_sym`) and the meshcat viewer (:mod:`.viewer`).
May import :mod:`posturemap.infra` and :mod:`posturemap.config`.
"""
