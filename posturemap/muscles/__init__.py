"""Muscles and statics (seed 002, Eq. 4-6): Hill-type musculotendon units with gait2392's parameters and
paths (:mod:`.hill`, :mod:`.table`), the body's passive joint moments (:mod:`.passive`), static force sharing
as a QP (:class:`~posturemap.muscles.statics.StaticProblem`), statics over the posture grid and the CoM ->
activation map (:mod:`.activation_map`), and the comparisons with OpenSim (:mod:`.osim_export`,
:mod:`.gait2392_check`).  May import the layers below it: infra, config, model, posture.
"""
