"""The stages of ``posturemap reproduce`` as functions of their inputs, each writing its artifacts under
one results folder and reusing them when its inputs are unchanged: the posture, statics and export stages
(:mod:`.stages`), seed 002's and seed 000's stages (:mod:`.seed002`, :mod:`.seed000`,
:mod:`.seed000_calibration`), the lower bound and the sensitivity (:mod:`.lower_bound`, :mod:`.ramp_solves`,
:mod:`.sensitivity`), study settings (:mod:`.settings`), folders and locks (:mod:`.folders`), the order of a
whole run (:mod:`.reproduce`), its report (:mod:`.report`, :mod:`.report_html`) and cost ledger
(:mod:`.compute_ledger`).  May import every layer below it (infra to export), not the studies or the CLI.
"""
