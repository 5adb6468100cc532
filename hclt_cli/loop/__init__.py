"""HCLT's closed loop: the quality measure, the switch between the reliable and the fast
detector, the feedforward and feedback corrections and the recovery search, conducted
frame by frame by :class:`~hclt_cli.loop.tracker.HCLTracker`. It is built on the detectors
and the parameters and knows nothing of sources, files or terminals, so that a run, an
evaluation and the library drive the same loop."""
