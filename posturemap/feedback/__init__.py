"""Seed 000's CoM-acceleration feedback (Nataraj et al. 2012): the accelerations each channel induces
(:mod:`.induced`), the acceleration -> stimulation QP map and its network (:mod:`.accel_map`, :mod:`.ann`),
accelerometers and their regression to CoM acceleration (:mod:`.accelerometers`), the feedback controller
(:class:`~posturemap.feedback.controller.AccelerationFeedback`), the subject's set-up, calibration,
perturbations and protocols (:mod:`.setup`, :mod:`.calibration`, :mod:`.perturbations`, :mod:`.experiments`)
and the posture follower combined with the feedback (:mod:`.combined`).  May import the layers below it:
infra to simulation.
"""
