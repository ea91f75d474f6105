"""Adapters that show a run: pygame drawing, video export, the interactive viewer, matplotlib plots.

They read from :mod:`sandbox.core` and never step the world themselves except through
:meth:`~sandbox.core.experiment.Experiment.advance_to`.
"""
