"""The imperative shell around the core: the loop and its clocks, signals, replay, the files a run uses."""
