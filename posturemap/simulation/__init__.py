"""Forward simulation of the standing body: the closed-chain dynamics with muscles, passive joints and
shoulder forces (:mod:`.dynamics`), the :class:`~posturemap.simulation.simulator.Simulator` and its compiled
engine (:mod:`.compiled_step`, :mod:`.compiled_run`, :mod:`.run_record`), seed 002's upper-limb PD and walker
support (:mod:`.upper_limb`, :mod:`.walker`), the posture-shift protocol and its metrics (:mod:`.protocol`,
:mod:`.shift_phases`; one shift in memory: :func:`~posturemap.simulation.posture_shift.simulate_posture_shift`),
the Eq. 14 gain search (:mod:`.gain_search`) and the stance's static stability (:mod:`.stability`).  May
import the layers below it: infra to control.
"""
