"""Errors the trainer raises on purpose."""


class TrainingDiverged(RuntimeError):
    """Parameters, targets or the observation normaliser became non-finite; training stopped
    before anything non-finite could be checkpointed."""
