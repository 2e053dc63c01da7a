"""Who is standing: the :class:`~posturemap.config.subject.Subject` (height, mass, sex, strength, stimulation
channels) read and range-checked from a subject TOML file (:func:`~posturemap.config.subject.load_subject`;
shipped subjects in ``posturemap/data/``).  May import :mod:`posturemap.infra` only.
"""
