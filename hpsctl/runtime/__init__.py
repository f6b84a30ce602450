"""The imperative shell around the core: the loop, signals, replay, simulation, and the files a run reads."""

__all__ = []
