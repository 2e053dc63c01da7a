"""Stimulation controllers behind one interface (:class:`~posturemap.control.base.Controller`: an observation
in, one excitation 0-1 per muscle out): upper limbs alone, the baseline pattern, seed 002's posture follower
(:mod:`.base`) and the dynamic activation map of CoM position and velocity (:mod:`.dynamic_map`).  May import
the layers below it: infra, config, model, posture, muscles, stimulation.
"""
